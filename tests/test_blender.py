"""The Blender add-on with Blender as a Python module (bpy 5.0.1 in .venv-blender, made by
.ci/setup): the zip installs and registers its operator; the headless command saves a .blend whose
shape keys, read back from the file, equal the CLI's OBJs."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO
from framework.arkit import ARKIT_NAMES
from framework.io import read_obj, save_character_folder


def _bpy_python():
    from framework.blender import blender_command
    from framework.errors import BlendforgeError

    try:
        cmd = blender_command()
    except BlendforgeError as e:
        pytest.skip(str(e))
    if len(cmd) != 1:
        pytest.skip("these tests drive a Python with bpy (.venv-blender), not the blender executable")
    return cmd[0]


def _bpy(code: str, *args) -> str:
    p = subprocess.run([_bpy_python(), "-c", code, *args], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout


def test_the_addon_zip_installs_and_registers(tmp_path):
    from framework.blender import ADDON_MODULE, build_addon_zip

    z = build_addon_zip(tmp_path / "blendforge_arkit.zip")
    out = _bpy("""
import sys, bpy, addon_utils
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_install(filepath=sys.argv[1], overwrite=True)
bpy.ops.preferences.addon_enable(module=sys.argv[2])
import json, importlib
mod = importlib.import_module(sys.argv[2])
print("OP", hasattr(bpy.types, "BLENDFORGE_OT_generate"), mod.bl_info["name"], json.dumps(mod._installation()))
""", str(z), ADDON_MODULE)
    line = next(l for l in out.splitlines() if l.startswith("OP "))
    assert line.startswith("OP True blendforge ARKit blendshapes")
    inst = json.loads(line[line.index("{"):])
    assert inst["python"] == sys.executable and inst["run_py"] == str(REPO / "run.py")


@pytest.mark.slow
def test_headless_blend_has_the_clis_shape_keys(tmp_path, demo):
    _, t, _ = demo
    target = save_character_folder(t, tmp_path / "hero")   # its rig becomes Blender shape keys
    blend = tmp_path / "hero.blend"
    p = subprocess.run([sys.executable, "-m", "framework.cli", "blender", str(target), "--output", str(blend),
                        "backend=rig_regions"], cwd=REPO, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    assert blend.exists() and "ARKit shape keys" in p.stdout
    # what the add-on hands its job: the head as Blender holds it (float32), written by its own export
    sent = tmp_path / "sent"
    _bpy("""
import sys, bpy
from pathlib import Path
sys.path.insert(0, sys.argv[3])
import headless
bpy.ops.wm.read_factory_settings(use_empty=True)
addon = headless.load_addon()
addon.export_character(headless.build_object(addon, Path(sys.argv[1]), "hero"), Path(sys.argv[2]))
""", str(target), str(sent), str(REPO / "framework" / "blender"))
    runs = {}
    for name, folder in (("sent", sent), ("cli", target)):
        runs[name] = tmp_path / f"run_{name}"
        p = subprocess.run([sys.executable, str(REPO / "run.py"), f"target.path={folder}", f"output_dir={runs[name]}",
                            "backend=rig_regions", "tracking=none"], cwd=REPO, capture_output=True, text=True,
                           timeout=900)
        assert p.returncode == 0, p.stderr[-3000:]
    dump = tmp_path / "keys.npz"
    _bpy("""
import sys, bpy, numpy as np
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
o = bpy.data.objects["hero"]
keys = {}
for kb in o.data.shape_keys.key_blocks:
    a = np.empty(len(kb.data) * 3, np.float32); kb.data.foreach_get("co", a); a = a.reshape(-1, 3)
    keys[kb.name] = np.stack([a[:, 0], a[:, 2], -a[:, 1]], 1)   # Blender Z-up -> blendforge Y-up
np.savez(sys.argv[2], **keys)
""", str(blend), str(dump))
    keys = dict(np.load(dump))
    made = [n for n in keys if n in ARKIT_NAMES]
    assert len(made) >= 51
    assert set(t.rig) <= set(keys)                         # the artist's own keys are still there
    np.testing.assert_array_equal(keys["Basis"], read_obj(target / "neutral.obj").vertices)  # order and values kept
    worst = {}
    for name, run in runs.items():
        files = sorted((run / "blendshapes").glob("*.obj"))
        assert len(files) == len(made)
        worst[name] = max(float(np.abs(keys[f.stem] - read_obj(f, vertices_only=True).vertices).max()) for f in files)
    assert worst["sent"] < 1e-5, worst             # the shape keys are the job's shapes, exactly
    # and the command line's on the head as given, up to what Blender's float32 copy of it (1e-7 of its
    # coordinates) moves rig_regions' choices by: measured 7e-5 of the diagonal
    assert worst["cli"] < 1e-3 * t.diagonal, worst
