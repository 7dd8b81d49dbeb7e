"""Run inside Blender's Python (bpy): open the .fbx or .blend a character was read from, add the
run's ARKit shapes to its mesh objects as shape keys, save it again as .fbx or .blend. Started by
:func:`framework.io.blender_file.write_with_shape_keys`.

    python-with-bpy add_shape_keys.py --input FILE.fbx|FILE.blend --shapes SHAPES.npz --output FILE.fbx|FILE.blend

SHAPES.npz holds ``index`` (JSON: a [mesh object, shape name] pair per array) and ``d0``, ``d1``,
...: the (V, 3) offsets of that object's vertices, in Blender's vertex order and in the frame
export_meshes.py wrote (world space, Y-up). Each becomes a shape key relative to the object's
reference key, turned back into the object's own space; a key of that name is replaced. Everything else in the file (armature, materials, other
shape keys, animation) is left as Blender read it. Prints ``blendforge-keys: {json}``.
"""
import argparse
import json
import sys
from pathlib import Path

import bpy
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from export_meshes import TO_YUP, load  # noqa: E402  (the export's reading, so the same objects and frame)


def add_keys(obj, shapes: dict) -> list:
    """Shape keys ``shapes`` {name: (V, 3) world Y-up offsets} on ``obj``; the names written."""
    me = obj.data
    n = len(me.vertices)
    L = np.array(obj.matrix_world, np.float64)[:3, :3]
    back = np.linalg.inv(TO_YUP @ L).T                 # row offsets -> the object's own space
    if me.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    ref = me.shape_keys.reference_key
    base = np.empty(n * 3, np.float64)
    ref.data.foreach_get("co", base)
    written = []
    for name, d in shapes.items():
        if d.shape != (n, 3):
            raise RuntimeError(f"{obj.name}: {name} has {len(d)} vertices, the mesh {n}")
        kb = me.shape_keys.key_blocks.get(name) or obj.shape_key_add(name=name, from_mix=False)
        kb.relative_key = ref
        kb.data.foreach_set("co", (base + (d @ back).ravel()).astype(np.float32))
        kb.value = 0.0
        written.append(name)
    me.update()
    return written


def save(path: str) -> None:
    if path.lower().endswith(".blend"):
        bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
        return
    # shape keys are written only where modifiers are not applied; leaf bones would grow the
    # skeleton at every round trip
    bpy.ops.export_scene.fbx(filepath=path, use_mesh_modifiers=False, add_leaf_bones=False)


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--input", required=True)
    ap.add_argument("--shapes", required=True)
    ap.add_argument("--output", required=True)
    a = ap.parse_args(argv)
    try:
        load(a.input)
    except Exception as e:                         # the file was read before: say so, in one line
        raise RuntimeError(f"Blender could not read it again: {e}") from None
    z = np.load(a.shapes)
    per = {}
    for i, (obj_name, shape) in enumerate(json.loads(str(z["index"]))):
        per.setdefault(obj_name, {})[shape] = z[f"d{i}"].astype(np.float64)
    objs = {o.name: o for o in bpy.context.scene.objects if o.type == "MESH"}
    missing = sorted(set(per) - set(objs))
    if missing:
        raise RuntimeError(f"no mesh object {', '.join(missing)} in it")
    written = {name: add_keys(objs[name], shapes) for name, shapes in per.items()}
    save(a.output)
    print("blendforge-keys: " + json.dumps({"objects": {k: len(v) for k, v in written.items()}}))


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(argv)
