"""``blendforge batch DIR --output OUT [overrides]``: every character in a folder, one sweep.

The characters are DIR's character folders (``neutral.obj``, an ICT ``FaceXModel`` folder, or a
folder with one character file) and its character files (.glb/.gltf/.vrm/.npz/.pmx, and .fbx/.blend
read through Blender). They run as one Hydra multirun of ``run.py`` (``-m target.path=A,B,...
output_dir=OUT``), so everything a multirun does holds: ``OUT/<character>/`` per character,
``OUT/sweep_summary.md`` with one row each (a character that fails says why there; the others
finish), ``hydra/launcher=joblib`` or ``hydra/launcher=ray`` to run them side by side, any other
override as for ``run.py``.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from .errors import InputError
from .io.character_io import CHARACTER_FILES, folder_file



def find_characters(folder) -> list[Path]:
    """The characters in ``folder`` (sorted by name), or an InputError when there are none."""
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise InputError(folder, "no such folder (blendforge batch takes a folder of characters)")
    found = []
    for p in sorted(folder.iterdir()):
        if p.name.startswith("."):
            continue
        if p.is_file() and p.suffix.lower() in CHARACTER_FILES:
            found.append(p)
        elif p.is_dir() and ((p / "neutral.obj").exists() or (p / "generic_neutral_mesh.obj").exists()
                             or folder_file(p) is not None):
            found.append(p)
    if not found:
        raise InputError(folder, "holds no characters: expected character folders (neutral.obj ...) "
                                 "or .glb/.gltf/.vrm/.npz/.pmx/.fbx/.blend files")
    return found


def hydra_quote(value: str) -> str:
    """A value for a Hydra override that survives commas, spaces, quotes and '=' in paths."""
    return "'" + str(value).replace("\\", "\\\\").replace("'", "\\'") + "'"


def batch_command(characters: list[Path], output: Path, overrides: list[str]) -> list[str]:
    run_py = Path(__file__).resolve().parent.parent / "run.py"
    if not run_py.exists():
        raise InputError(run_py, "blendforge batch runs the checkout's run.py, which is not there "
                                 "(install blendforge from its source folder: pip install -e .)")
    targets = ",".join(hydra_quote(str(c.resolve())) for c in characters)
    return [sys.executable, str(run_py), "-m", f"target.path={targets}",
            f"output_dir={hydra_quote(str(Path(output).expanduser().resolve()))}", *overrides]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="blendforge batch", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", help="a folder of character folders and .glb/.gltf/.vrm/.npz/.pmx/.fbx/.blend files")
    ap.add_argument("--output", "-o", required=True, help="where the run folders and sweep_summary.md go")
    ap.add_argument("overrides", nargs="*", help="as for run.py: backend=wrap tracking=none hydra/launcher=joblib ...")
    a = ap.parse_intermixed_args(argv)
    chars = find_characters(a.folder)
    from .pipeline import compose_config  # a misspelt backend or setting: one line now, not N jobs' errors

    compose_config([o for o in a.overrides if "," not in o], hydra_config=True)  # a comma may be a sweep
    print(f"blendforge batch: {len(chars)} characters in {a.folder}: "
          f"{', '.join(c.name for c in chars[:8])}{' ...' if len(chars) > 8 else ''}", flush=True)
    return subprocess.call(batch_command(chars, Path(a.output), a.overrides))
