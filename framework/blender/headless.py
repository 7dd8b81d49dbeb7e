"""Run inside Blender's Python (bpy): build the mesh of a character folder, run the add-on's
operator to the end, save the .blend. Started by ``blendforge blender`` (framework/blender/__init__.py).

    python-with-bpy headless.py --character DIR --output FILE.blend --python P --run-py R [-- overrides]
"""
import argparse
import importlib.util
import json
import os
import sys
from pathlib import Path

import bpy


def load_addon():
    spec = importlib.util.spec_from_file_location("blendforge_addon", Path(__file__).with_name("blendforge_addon.py"))
    mod = importlib.util.module_from_spec(spec)
    sys.modules["blendforge_addon"] = mod
    spec.loader.exec_module(mod)
    mod.register()
    return mod


def build_object(addon, folder: Path, name: str):
    """The character folder as a mesh object: its polygons, the vertex order kept, every shape
    (blendshapes/ and rig/) a shape key, its landmarks as the add-on's editable empties."""
    V, F = addon.read_obj(folder / "neutral.obj")
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([addon.from_yup(*v) for v in V], [], F)
    mesh.validate(clean_customdata=False)
    if len(mesh.vertices) != len(V):
        raise RuntimeError(f"Blender kept {len(mesh.vertices)} of {len(V)} vertices")
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    shapes = sorted((folder / "blendshapes").glob("*.obj")) + sorted((folder / "rig").glob("*.obj"))
    if shapes:
        obj.shape_key_add(name="Basis", from_mix=False)
    for f in shapes:
        S, _ = addon.read_obj(f)
        kb = obj.shape_key_add(name=f.stem, from_mix=False)
        kb.data.foreach_set("co", [c for v in S for c in addon.from_yup(*v)])
    addon.show_landmarks(obj, folder / "landmarks.json")
    return obj


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--character", required=True)
    ap.add_argument("--output", required=True)
    ap.add_argument("--name", default="head")
    ap.add_argument("--python", required=True)
    ap.add_argument("--run-py", required=True)
    ap.add_argument("--work", default=None)
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args(argv)
    os.environ["BLENDFORGE_PYTHON"], os.environ["BLENDFORGE_RUN_PY"] = a.python, a.run_py
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon = load_addon()
    obj = build_object(addon, Path(a.character), a.name)
    props = bpy.context.scene.blendforge
    rest = []
    for o in a.overrides:
        k, _, v = o.partition("=")
        if k == "backend":
            props.backend = v
        elif k == "source.path":
            props.source_path = v
        else:
            rest.append(o)
    res = addon.run_blocking(obj, props, rest, Path(a.work) if a.work else None)
    bpy.ops.wm.save_as_mainfile(filepath=str(Path(a.output).resolve()))
    print("blendforge-blender: " + json.dumps({"blend": a.output, "object": obj.name, "shapes": len(res["shapes"]),
                                               "landmarks_shown": res["landmarks_shown"], "run_dir": res["run_dir"]}))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
