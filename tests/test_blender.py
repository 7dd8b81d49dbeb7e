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


_MAKE_FBX_AND_BLEND = """
import sys, bpy, numpy as np
z = np.load(sys.argv[1])
bpy.ops.wm.read_factory_settings(use_empty=True)
def add(name, V, F, keys, scale=1.0, loc=(0.0, 0.0, 0.0)):
    me = bpy.data.meshes.new(name)
    me.from_pydata([(x, -w, y) for x, y, w in V], [], [list(f) for f in F])   # blendforge Y-up -> Z-up
    o = bpy.data.objects.new(name, me)
    o.scale, o.location = (scale,) * 3, loc
    bpy.context.scene.collection.objects.link(o)
    if keys:
        o.shape_key_add(name="Basis", from_mix=False)
        for k in keys:
            S = z["key_" + k]
            o.shape_key_add(name=k, from_mix=False).data.foreach_set("co", np.stack([S[:, 0], -S[:, 2], S[:, 1]], 1).ravel())
add("Body_Head", z["V"], z["F"], [n[4:] for n in z.files if n.startswith("key_")], 0.01, (0.0, 0.0, 1.5))
add("Eye_L", z["V"][:4], [[0, 1, 2], [0, 2, 3]], [])
bpy.ops.export_scene.fbx(filepath=sys.argv[2], object_types={"MESH"}, bake_anim=False)
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[3])
"""


def _fbx_and_blend(tmp_path, t):
    """The demo target as Blender objects (scaled 0.01 and lifted 1.5 along Blender's z), two of its rig
    controllers and an ARKit eyeBlink_L as shape keys, beside a 4-vertex eye, saved as .fbx and .blend."""
    rig = dict(list(t.rig.items())[:2])
    keys = {f"key_{n}": s for n, s in rig.items()}
    keys["key_eyeBlink_L"] = t.neutral + np.float32(0.25)
    np.savez(tmp_path / "in.npz", V=t.neutral, F=np.asarray(t.polygons), **keys)
    (tmp_path / "fbx").mkdir()
    fbx, blend = tmp_path / "fbx" / "hero.fbx", tmp_path / "hero.blend"
    _bpy(_MAKE_FBX_AND_BLEND, str(tmp_path / "in.npz"), str(fbx), str(blend))
    return fbx, blend, rig


def test_an_fbx_and_a_blend_read_in_their_vertex_order_with_their_shape_keys(tmp_path, demo, monkeypatch):
    from framework.errors import InputError
    from framework.io import load_character

    _bpy_python()
    _, t, _ = demo
    monkeypatch.setenv("BLENDFORGE_CACHE", str(tmp_path / "cache"))
    fbx, blend, rig = _fbx_and_blend(tmp_path, t)
    lift = np.array([0.0, 1.5, 0.0])                     # Blender's +z is blendforge's +y
    for path in (fbx, blend, fbx.parent):                # the folder holding one .fbx reads as it
        ch = load_character(path)
        assert ch.name == "hero" and ch.n_vertices == t.n_vertices
        np.testing.assert_allclose(ch.neutral, t.neutral * 0.01 + lift, atol=1e-5)   # world space, order kept
        assert sorted(ch.rig) == sorted(rig) and list(ch.blendshapes) == ["eyeBlinkLeft"]
        for n, s in rig.items():
            np.testing.assert_allclose(ch.rig[n], s * 0.01 + lift, atol=1e-5)
        np.testing.assert_allclose(ch.blendshapes["eyeBlinkLeft"] - ch.neutral, 0.0025, atol=1e-6)
        assert [m.name for m in ch.meshes] == ["Eye_L"] and len(ch.meshes[0].neutral) == 4
        assert len(ch.triangles) == len(t.triangles)
    # read once: a second read of the same file does not need Blender
    monkeypatch.setenv("BLENDFORGE_BLENDER_PYTHON", str(tmp_path / "no-such-python"))
    assert load_character(fbx).n_vertices == t.n_vertices
    other = tmp_path / "other.fbx"
    other.write_bytes(fbx.read_bytes() + b"\0")          # other bytes: Blender is asked, and cannot start
    with pytest.raises(InputError, match=r"other.fbx: could not start Blender's Python .*no-such-python"):
        load_character(other)


def test_an_fbx_blender_cannot_read_is_one_line_naming_it(tmp_path, monkeypatch):
    from framework.errors import InputError
    from framework.io import load_character

    _bpy_python()
    monkeypatch.setenv("BLENDFORGE_CACHE", str(tmp_path / "cache"))
    (tmp_path / "empty.fbx").write_bytes(b"")
    (tmp_path / "text.fbx").write_text("; FBX 7.4.0 project file\n")
    (tmp_path / "junk.blend").write_bytes(b"not a blend file")
    with pytest.raises(InputError, match=r"empty.fbx: the file is empty"):
        load_character(tmp_path / "empty.fbx")
    with pytest.raises(InputError, match=r"text.fbx: Blender could not read it: ASCII FBX files are not supported"):
        load_character(tmp_path / "text.fbx")
    with pytest.raises(InputError, match=r"junk.blend: Blender could not read it: File format is not supported"):
        load_character(tmp_path / "junk.blend")
    assert not list((tmp_path / "cache").rglob("*.glb"))   # nothing half-written is kept


def test_shape_keys_written_back_into_an_fbx_and_a_blend_read_as_given(tmp_path, demo, monkeypatch):
    """write_with_shape_keys: the file read back has the new keys (world offsets turned into each
    object's own space: the head is scaled 0.01 and lifted), a replaced controller, the others as
    they were, on the head and on a part; a mesh object the file lacks is one line."""
    from framework.errors import BlendforgeError
    from framework.io import load_character
    from framework.io.blender_file import write_with_shape_keys

    _bpy_python()
    _, t, _ = demo
    monkeypatch.setenv("BLENDFORGE_CACHE", str(tmp_path / "cache"))
    fbx, blend, rig = _fbx_and_blend(tmp_path, t)
    first, second = list(rig)
    ch = load_character(fbx)
    rng = np.random.default_rng(0)
    d, e = rng.normal(size=ch.neutral.shape) * 1e-3, rng.normal(size=(4, 3)) * 1e-3
    for src in (fbx, blend):
        out = tmp_path / f"back{src.suffix}"
        r = write_with_shape_keys(src, out, {"Body_Head": {"jawOpen": d, first: 2 * d}, "Eye_L": {"eyeLookInLeft": e}})
        assert r == {"objects": {"Body_Head": 2, "Eye_L": 1}}
        b = load_character(out)
        assert b.n_vertices == ch.n_vertices and sorted(b.blendshapes) == ["eyeBlinkLeft", "jawOpen"]
        np.testing.assert_allclose(b.neutral, ch.neutral, atol=1e-6)
        np.testing.assert_allclose(b.blendshapes["jawOpen"] - b.neutral, d, atol=1e-6)
        np.testing.assert_allclose(b.rig[first] - b.neutral, 2 * d, atol=1e-6)     # replaced, not added
        np.testing.assert_allclose(b.rig[second], ch.rig[second], atol=1e-6)        # the others as they were
        np.testing.assert_allclose(b.blendshapes["eyeBlinkLeft"], ch.blendshapes["eyeBlinkLeft"], atol=1e-6)
        eye = b.meshes[0]
        assert eye.name == "Eye_L" and list(eye.blendshapes) == ["eyeLookInLeft"]
        np.testing.assert_allclose(eye.blendshapes["eyeLookInLeft"] - eye.neutral, e, atol=1e-6)
    with pytest.raises(BlendforgeError, match=r"hero.fbx: Blender could not add the shape keys: no mesh object Nose in it"):
        write_with_shape_keys(fbx, tmp_path / "x.fbx", {"Nose": {"jawOpen": e}})


def test_a_run_whose_blender_file_cannot_be_written_says_why_and_keeps_its_other_outputs(tmp_path, demo, monkeypatch):
    """No Blender at write time (the read came from the cache): a warning and the reason in
    arkit_mapping.json, the OBJs and the GLB written as ever."""
    from framework.run_folder import write_outputs

    _, t, _ = demo
    src = tmp_path / "hero.fbx"
    src.write_bytes(b"Kaydara FBX Binary  \0")
    target = t.replace(name="hero", file_mesh={**t.file_mesh, "name": "Body_Head", "blender_file": str(src)})
    monkeypatch.setenv("BLENDFORGE_BLENDER_PYTHON", str(tmp_path / "no-such-python"))
    shapes = {"jawOpen": t.neutral + 0.001}
    (tmp_path / "run").mkdir()
    with pytest.warns(UserWarning, match=r"hero.fbx not written: could not start Blender's Python"):
        write_outputs(tmp_path / "run", target, shapes)
    mapping = json.loads((tmp_path / "run" / "arkit_mapping.json").read_text())
    assert mapping["blender_file"].startswith("not written: could not start Blender's Python")
    assert (tmp_path / "run" / "hero.glb").exists() and (tmp_path / "run" / "blendshapes" / "jawOpen.obj").exists()
    assert not (tmp_path / "run" / "hero.fbx").exists()


def test_which_shapes_go_back_into_the_blender_file(tmp_path, demo, monkeypatch):
    """A key named exactly as a shape is sent (replaced: a rerun updates it); a shape the file has
    under another spelling (eyeBlink_L) is not (the artist's stays, alone); the others are added."""
    import framework.io.blender_file as bf
    from framework.run_folder import _blender_file

    _, t, _ = demo
    src = tmp_path / "hero.blend"
    src.write_bytes(b"BLENDER")
    sent = {}
    monkeypatch.setattr(bf, "write_with_shape_keys", lambda s, o, edits: sent.update(edits) or {})
    target = t.replace(name="hero", blendshapes={"jawOpen": t.neutral, "eyeBlinkLeft": t.neutral},
                       file_mesh={**t.file_mesh, "name": "Head", "blender_file": str(src),
                                  "target_names": ["jawOpen", "eyeBlink_L", "ctrl_00"]})
    d = np.zeros_like(t.neutral)
    said = _blender_file(tmp_path, target, {"jawOpen": d, "eyeBlinkLeft": d, "mouthClose": d}, {})
    assert sorted(sent) == ["Head"] and sorted(sent["Head"]) == ["jawOpen", "mouthClose"]
    assert said.startswith("hero.blend: hero.blend with a shape key per shape") and "eyeBlinkLeft, left" in said


@pytest.mark.slow
def test_the_cli_makes_the_shapes_of_an_fbx_head(tmp_path, demo):
    """``run.py target.path=hero.fbx``: the 51 shapes in the FBX's vertex order, its eye a part, hero.glb."""
    import os

    import pygltflib

    _, t, _ = demo
    fbx, _, rig = _fbx_and_blend(tmp_path, t)
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, str(REPO / "run.py"), f"target.path={fbx}", f"output_dir={out}",
                        "backend=deformation_transfer", "tracking=none"], cwd=REPO, capture_output=True, text=True,
                       timeout=900, env={**os.environ, "BLENDFORGE_CACHE": str(tmp_path / "cache")})
    assert p.returncode == 0, p.stderr[-3000:]
    assert "-> hero (2867 vertices)" in p.stdout
    files = sorted((out / "blendshapes").glob("*.obj"))
    assert len(files) == 51
    moved = read_obj(out / "blendshapes" / "jawOpen.obj", vertices_only=True).vertices
    assert moved.shape == t.neutral.shape and np.abs(moved - (t.neutral * 0.01 + [0, 1.5, 0])).max() > 1e-4
    g = pygltflib.GLTF2.load_binary(str(out / "hero.glb"))
    names = g.meshes[0].extras["targetNames"]    # the file's own three first; eyeBlinkLeft in eyeBlink_L's place
    assert names[:3] == sorted(rig) + ["eyeBlink_L"]
    assert sorted(names[3:]) == sorted(f.stem for f in files if f.stem != "eyeBlinkLeft")
    assert g.accessors[g.meshes[0].primitives[0].attributes.POSITION].count == t.n_vertices
    # hero.fbx: the input with the 50 shapes it lacked as shape keys, equal to the OBJs; its own
    # eyeBlink_L (which deformation_transfer makes anew in the OBJ) and its controllers as they were
    from framework.io import load_character

    mapping = json.loads((out / "arkit_mapping.json").read_text())
    assert mapping["blender_file"].startswith("hero.fbx: hero.fbx with a shape key per shape") \
        and "under other names, eyeBlinkLeft, left as they were" in mapping["blender_file"]
    back = load_character(out / "hero.fbx")
    assert back.n_vertices == t.n_vertices and len(back.blendshapes) == 51 and sorted(back.rig) == sorted(rig)
    for f in files:
        if f.stem == "eyeBlinkLeft":
            continue
        np.testing.assert_allclose(back.blendshapes[f.stem], read_obj(f, vertices_only=True).vertices, atol=1e-5)
    np.testing.assert_allclose(back.blendshapes["eyeBlinkLeft"] - back.neutral, 0.0025, atol=1e-6)
    for n, s in rig.items():
        np.testing.assert_allclose(back.rig[n], s * 0.01 + [0, 1.5, 0], atol=1e-5)


def test_blenders_gltf_importer_reads_our_empty_sparse_and_dense_morph_targets(tmp_path, demo):
    """The GLB writer stores a target that moves nothing without data and one that moves a few
    vertices as a sparse accessor: Blender's own glTF importer gives each the shape key it means."""
    from framework.io.gltf import write_glb

    _, t, gt = demo
    V = t.neutral
    few = np.zeros_like(V)
    few[:30] = gt["jawOpen"][:30] - V[:30] + 0.01
    targets = {"jawOpen": gt["jawOpen"] - V, "still": np.zeros_like(V), "few": few}
    write_glb(tmp_path / "t.glb", V, t.triangles, targets)
    np.save(tmp_path / "want.npy", np.stack(list(targets.values())))
    out = _bpy("""
import sys, bpy, numpy as np
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=sys.argv[1])
o = [o for o in bpy.data.objects if o.type == "MESH"][0]
keys = o.data.shape_keys.key_blocks
n = len(o.data.vertices)
def co(k):
    a = np.zeros(3 * n); k.data.foreach_get("co", a); return a.reshape(n, 3)
want = np.load(sys.argv[2])
want = np.stack([want[..., 0], -want[..., 2], want[..., 1]], -1)   # glTF's Y up is Blender's Z up
print("KEYS", [k.name for k in keys][1:], n)
for k, w in zip(keys[1:], want):
    print("ERR", k.name, float(np.abs(co(k) - co(keys[0]) - w).max()), float(np.abs(w).max()))
""", str(tmp_path / "t.glb"), str(tmp_path / "want.npy"))
    assert f"KEYS ['jawOpen', 'still', 'few'] {len(V)}" in out
    errs = {ln.split()[1]: (float(ln.split()[2]), float(ln.split()[3])) for ln in out.splitlines() if ln.startswith("ERR")}
    assert errs["still"] == (0.0, 0.0)
    for name in ("jawOpen", "few"):
        assert errs[name][1] > 0.01 and errs[name][0] < 1e-5 * errs[name][1] + 1e-6, errs
