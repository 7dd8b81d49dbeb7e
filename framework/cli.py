"""``blendforge`` command: the tools around the main job.

    blendforge batch DIR --output OUT [overrides]       # every character in DIR, one sweep of run.py
    blendforge blender TARGET --output F.blend [overrides]  # the Blender add-on's job, headless
    blendforge blender-addon --zip FILE.zip             # the add-on, to install in Blender
    blendforge view OUT_DIR [--port 8765]               # preview page on 127.0.0.1
    blendforge retarget OUT_DIR take.csv [--out x.glb]  # Live Link Face CSV -> animated GLB + GIF
    blendforge cache [--clear [KIND ...]]               # what the cache folder keeps; delete entries

The main job itself is ``python run.py ...`` (Hydra). An input error ends a command with one line
on stderr (``blendforge: error: FILE: problem``) and exit status 2; ``--debug`` (or
HYDRA_FULL_ERROR=1) shows the traceback.
"""
from __future__ import annotations

import os
import sys

COMMANDS = {"batch": "framework.batch", "view": "framework.viewer", "retarget": "framework.retarget",
            "blender": "framework.blender:main", "blender-addon": "framework.blender:main_addon",
            "cache": "framework.cache:main"}


def main(argv=None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("HYDRA_FULL_ERROR") == "1"
    argv = [a for a in argv if a != "--debug"]
    if not argv or argv[0] not in COMMANDS:
        print(__doc__.strip())
        raise SystemExit(0 if argv and argv[0] in ("-h", "--help") else 2)
    import importlib

    from .errors import BlendforgeError

    module, _, func = COMMANDS[argv[0]].partition(":")
    try:
        status = getattr(importlib.import_module(module), func or "main")(argv[1:])
    except BlendforgeError as e:
        if debug:
            raise
        print(f"blendforge: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        print("blendforge: interrupted", file=sys.stderr)
        raise SystemExit(130) from None
    raise SystemExit(status or 0)


if __name__ == "__main__":
    main()
