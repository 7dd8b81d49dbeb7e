"""``blendforge`` command: the tools that work on a finished run folder.

    blendforge view OUT_DIR [--port 8765]               # preview page on 127.0.0.1
    blendforge retarget OUT_DIR take.csv [--out x.glb]  # Live Link Face CSV -> animated GLB + GIF

The main job itself is ``python run.py ...`` (Hydra).
"""
from __future__ import annotations

import sys


def main(argv=None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"view": "framework.viewer", "retarget": "framework.retarget"}
    if not argv or argv[0] not in commands:
        print(__doc__.strip())
        raise SystemExit(0 if argv and argv[0] in ("-h", "--help") else 2)
    import importlib

    importlib.import_module(commands[argv[0]]).main(argv[1:])


if __name__ == "__main__":
    main()
