"""Run inside Blender's Python (bpy): open a .blend or import an .fbx, write its meshes as a GLB
that keeps each mesh's vertex order. Started by :func:`framework.io.blender_file.read_blender_character`.

    python-with-bpy export_meshes.py --input FILE.fbx|FILE.blend --output FILE.glb

Blender's own glTF exporter splits vertices at UV seams and sharp edges, which would change the
character's vertex order (its identity); this writes the mesh data as it is instead: every mesh
object, its vertices in Blender's order (an FBX's control points, in the file's order) in world
space, turned from Blender's Z-up to glTF's Y-up (x, z, -y), its polygons as triangles, and its
shape keys (each relative to its own reference key) as morph targets named as the keys are. The
objects' names are the meshes' names. Only bpy, numpy and the standard library are used.
Prints one line ``blendforge-export: {json}`` (meshes, vertices, shape keys) at the end.
"""
import argparse
import json
import struct
import sys

import bpy
import numpy as np


#: Blender's Z-up world to glTF's Y-up: (x, y, z) -> (x, z, -y)
TO_YUP = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float64)


def load(path: str) -> None:
    if path.lower().endswith(".blend"):
        bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
        return
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=path)


def mesh_arrays(obj):
    """(V, 3) world positions (Y-up), (T, 3) triangles, [(name, (V, 3) world offsets)]."""
    me = obj.data
    n = len(me.vertices)
    co = np.empty(n * 3, np.float64)
    me.vertices.foreach_get("co", co)
    M = np.array(obj.matrix_world, np.float64)
    L, t = M[:3, :3], M[:3, 3]

    def world(points):
        return points.reshape(-1, 3) @ (TO_YUP @ L).T + TO_YUP @ t

    me.calc_loop_triangles()
    tri = np.empty(len(me.loop_triangles) * 3, np.int64)
    me.loop_triangles.foreach_get("vertices", tri)
    tri = tri.reshape(-1, 3)
    if np.linalg.det(L) < 0:                       # a mirrored object: keep its triangles facing out
        tri = tri[:, ::-1]
    targets = []
    keys = me.shape_keys
    if keys is not None and len(keys.key_blocks) > 1:
        base = {}
        for kb in keys.key_blocks:
            a = np.empty(n * 3, np.float64)
            kb.data.foreach_get("co", a)
            base[kb.name] = a
        ref = keys.reference_key.name
        for kb in keys.key_blocks:
            if kb.name == ref:
                continue
            rel = kb.relative_key.name if kb.relative_key is not None else ref
            d = (base[kb.name] - base[rel]).reshape(-1, 3) @ (TO_YUP @ L).T
            targets.append((kb.name, d))
        co = base[ref]
    return world(co), tri, targets


def write_glb(path: str, meshes) -> None:
    """meshes: [(name, V, T, [(target name, offsets)])] -> a GLB, one node and one primitive each."""
    blob = bytearray()
    views, accessors, gmeshes, nodes = [], [], [], []

    def add(arr, ctype, atype, target, minmax=False):
        while len(blob) % 4:
            blob.append(0)
        raw = np.ascontiguousarray(arr).tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw), "target": target})
        blob.extend(raw)
        acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": int(len(arr)), "type": atype}
        if minmax:
            acc["min"] = [float(x) for x in arr.min(0)]
            acc["max"] = [float(x) for x in arr.max(0)]
        accessors.append(acc)
        return len(accessors) - 1

    for name, V, T, targets in meshes:
        prim = {"attributes": {"POSITION": add(V.astype(np.float32), 5126, "VEC3", 34962, True)},
                "indices": add(T.astype(np.uint32).ravel(), 5125, "SCALAR", 34963), "mode": 4}
        if targets:
            prim["targets"] = [{"POSITION": add(d.astype(np.float32), 5126, "VEC3", 34962, True)}
                               for _, d in targets]
        mesh = {"name": name, "primitives": [prim]}
        if targets:
            mesh["extras"] = {"targetNames": [t for t, _ in targets]}
            mesh["weights"] = [0.0] * len(targets)
        gmeshes.append(mesh)
        nodes.append({"name": name, "mesh": len(gmeshes) - 1})
    while len(blob) % 4:
        blob.append(0)
    doc = {"asset": {"version": "2.0", "generator": "blendforge export_meshes.py (Blender "
                                                    f"{bpy.app.version_string})"},
           "scene": 0, "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes, "meshes": gmeshes,
           "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    with open(path, "wb") as f:
        f.write(struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(blob)))
        f.write(struct.pack("<II", len(js), 0x4E4F534A) + js)
        f.write(struct.pack("<II", len(blob), 0x004E4942) + bytes(blob))


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--input", required=True)
    ap.add_argument("--output", required=True)
    a = ap.parse_args(argv)
    try:
        load(a.input)
    except Exception as e:                         # Blender's importers raise many kinds on a bad file
        lines = [l.strip() for l in str(e).splitlines() if l.strip()] or [type(e).__name__]
        raise RuntimeError(f"Blender could not read it: {lines[-1].removeprefix('Error: ')}") from None
    meshes, seen = [], set()
    objs = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    for obj in sorted(objs, key=lambda o: o.name):
        if obj.data in seen or not len(obj.data.vertices):
            continue
        seen.add(obj.data)
        V, T, targets = mesh_arrays(obj)
        if len(T):
            meshes.append((obj.name, V, T, targets))
    if not meshes:
        raise RuntimeError("it holds no mesh with faces")
    write_glb(a.output, meshes)
    print("blendforge-export: " + json.dumps({"meshes": [m[0] for m in meshes],
                                               "vertices": [int(len(m[1])) for m in meshes],
                                               "shape_keys": [len(m[3]) for m in meshes]}))


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(argv)
