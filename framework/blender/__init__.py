"""Blender: the add-on (``blendforge_addon.py``), its installable zip, and the headless command.

    blendforge blender-addon --zip FILE.zip                       # the add-on, bound to this installation
    blendforge blender TARGET --output FILE.blend [overrides]     # the add-on's operator, headless

The headless command runs Blender's Python: ``$BLENDFORGE_BLENDER_PYTHON`` (a Python with the
``bpy`` module), else ``.venv-blender/bin/python`` beside run.py (``.ci/setup`` makes it: bpy
5.0.1 wants numpy<2, so it cannot share ``.venv``), else a ``blender`` executable on PATH
(``blender -b --python ...``).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from ..errors import BlendforgeError, InputError

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
ADDON_MODULE = "blendforge_arkit"


def run_py() -> Path:
    p = REPO / "run.py"
    if not p.exists():
        raise BlendforgeError(f"{p}: not found; the Blender add-on runs the checkout's run.py "
                              f"(install blendforge from its source folder: pip install -e .)")
    return p


def build_addon_zip(path) -> Path:
    """The installable add-on: ``blendforge_arkit/__init__.py`` and the address of this installation
    (its Python and run.py), so that the add-on finds blendforge from inside Blender."""
    path = Path(path).expanduser()
    path.parent.mkdir(parents=True, exist_ok=True)
    install = {"python": sys.executable, "run_py": str(run_py())}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(HERE / "blendforge_addon.py", f"{ADDON_MODULE}/__init__.py")
        z.writestr(f"{ADDON_MODULE}/blendforge_install.json", json.dumps(install, indent=1))
    return path


def blender_command() -> list[str]:
    """How to run a script with bpy here (see the module docstring)."""
    env = os.environ.get("BLENDFORGE_BLENDER_PYTHON")
    if env:
        return [env]
    local = REPO / ".venv-blender" / "bin" / "python"
    if local.exists():
        return [str(local)]
    exe = shutil.which("blender")
    if exe:
        return [exe, "-b", "--factory-startup", "--python-exit-code", "1", "--python"]
    raise BlendforgeError("no Blender found: run bash .ci/setup (it makes .venv-blender with the bpy module), "
                          "set BLENDFORGE_BLENDER_PYTHON to a Python that has bpy, or put blender on PATH")


class ScriptFailed(BlendforgeError):
    """A script run with bpy failed; ``why`` is its RuntimeError's message, else its last line."""

    def __init__(self, why: str, raised: bool):
        self.why, self.raised = why, raised
        super().__init__(why)


def run_script(script: Path, args: list[str], marker: str, timeout: float | None = None) -> dict:
    """Run ``script`` with bpy (:func:`blender_command`) and return the JSON it prints after
    ``marker: ``. Raises :class:`ScriptFailed` (``raised``: the script raised a RuntimeError, whose
    message says why) when it fails or prints no such line; BlendforgeError when no Blender is
    found; OSError when it cannot start; subprocess.TimeoutExpired past ``timeout``."""
    cmd = blender_command()
    full = cmd + [str(script)] + (["--"] if cmd[-1] == "--python" else []) + list(args)
    p = subprocess.run(full, capture_output=True, text=True, timeout=timeout)
    line = next((l for l in p.stdout.splitlines() if l.startswith(marker + ": ")), None)
    if p.returncode != 0 or line is None:
        err = [l for l in (p.stderr + p.stdout).splitlines() if l.strip()]
        why = next((l.split("RuntimeError: ", 1)[1] for l in reversed(err) if "RuntimeError: " in l), None)
        raise ScriptFailed(why or (err[-1] if err else f"exit status {p.returncode}"), why is not None)
    return json.loads(line.split(": ", 1)[1])


def run_headless(target, output, overrides: list[str]) -> dict:
    """Load ``target`` (any character blendforge reads), build it in Blender, run the add-on's
    operator with ``overrides``, save ``output`` (.blend). Returns the run's summary."""
    from ..io import load_character, save_character_folder

    ch = load_character(target)  # an unusable input fails here, in one line, before Blender starts
    output = Path(output).expanduser().resolve()
    if output.suffix.lower() != ".blend":
        raise InputError(output, "--output must be a .blend file")
    work = Path(tempfile.mkdtemp(prefix="blendforge-blender-"))
    try:
        folder = save_character_folder(ch, work / "character")
        args = ["--character", str(folder), "--output", str(output), "--name", ch.name,
                "--python", sys.executable, "--run-py", str(run_py()), "--work", str(work / "job"), *overrides]
        try:
            return run_script(HERE / "headless.py", args, "blendforge-blender")
        except ScriptFailed as e:
            raise BlendforgeError(f"{target}: the Blender job failed: {e.why}") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main_addon(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="blendforge blender-addon", description="Build the Blender add-on's zip.")
    ap.add_argument("--zip", required=True, help="the .zip to write (install it in Blender: Edit > Preferences > "
                                                 "Add-ons > Install from Disk)")
    a = ap.parse_args(argv)
    p = build_addon_zip(a.zip)
    print(f"{p}: the blendforge add-on for Blender 4.2+ (module {ADDON_MODULE}), bound to {sys.executable}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="blendforge blender", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("target", help="a mesh file or character folder (.obj, .glb, .npz, folder)")
    ap.add_argument("--output", "-o", required=True, help="the .blend to save")
    ap.add_argument("overrides", nargs="*", help="as for run.py: backend=wrap source.path=... landmarks=...")
    a = ap.parse_intermixed_args(argv)
    res = run_headless(a.target, a.output, a.overrides)
    print(f"{res['blend']}: object '{res['object']}' with {res['shapes']} ARKit shape keys"
          f"{', ' + str(res['landmarks_shown']) + ' landmark empties' if res['landmarks_shown'] else ''}")
    return 0
