"""Vertex order and count, kept through the whole command: an OBJ of triangles, quads and n-gons
with UV seams, and a GLB of two primitives whose morph targets are sparse, each through
``python run.py`` and back out as OBJ and GLB, checked against the input."""
from __future__ import annotations

import base64

import numpy as np
import pytest

from framework.io import read_gltf, read_obj, write_obj
from test_pipeline import run_cli


def merge_polygons(F: np.ndarray, every: int = 3) -> list[list[int]]:
    """Triangles -> a mix: every ``every``-th triangle swallows a neighbour across an edge (a quad),
    and some quads swallow one more (pentagons); orientation kept."""
    edge_face = {}
    for f, (a, b, c) in enumerate(F.tolist()):
        for e in ((a, b), (b, c), (c, a)):
            edge_face[e] = f
    polys = {f: list(t) for f, t in enumerate(F.tolist())}
    used = set()
    for f in range(0, len(F), every):
        if f in used:
            continue
        for grow in range(2 if f % 2 else 1):
            P = polys[f]
            for i in range(len(P)):
                a, b = P[i], P[(i + 1) % len(P)]
                g = edge_face.get((b, a))
                if g is None or g in used or g == f or len(polys.get(g, [])) != 3:
                    continue
                y = next(v for v in polys[g] if v not in (a, b))
                if y in P:
                    continue
                P.insert(i + 1, y)
                used.update({f, g})
                del polys[g]
                break
    return [p for p in polys.values()]


@pytest.mark.slow
def test_obj_with_quads_ngons_and_uv_seams_keeps_its_order(demo, tmp_path):
    _, t, _ = demo
    polys = merge_polygons(t.polygons)
    sizes = np.bincount([len(p) for p in polys])
    assert sizes[3] and sizes[4] and sizes[5]  # triangles, quads and pentagons
    K = max(len(p) for p in polys)
    P = np.full((len(polys), K), -1, np.int32)
    for i, p in enumerate(polys):
        P[i, :len(p)] = p
    # UVs with a seam down the middle: faces on the right get UVs of their own
    uv = (t.neutral[:, :2] - t.neutral[:, :2].min(0)) / np.ptp(t.neutral[:, :2], 0)
    right = t.neutral[np.where(P >= 0, P, 0), 0].mean(1) > np.median(t.neutral[:, 0])
    T = np.concatenate([uv, uv[np.unique(P[right][P[right] >= 0])] * 0.5 + 0.5]).astype(np.float32)
    remap = np.arange(len(uv))
    remap[np.unique(P[right][P[right] >= 0])] = len(uv) + np.arange(len(np.unique(P[right][P[right] >= 0])))
    FT = np.where(P >= 0, np.where(right[:, None], remap[np.where(P >= 0, P, 0)], np.where(P >= 0, P, 0)), -1)
    d = tmp_path / "hero"
    d.mkdir()
    write_obj(d / "neutral.obj", t.neutral, P, T, FT)
    (d / "landmarks.json").write_text(__import__("json").dumps([int(x) for x in t.landmarks]))
    out = tmp_path / "out"
    run_cli(f"target.path={d}", f"output_dir={out}", "backend=wrap", "tracking=none")
    src = read_obj(d / "neutral.obj")
    assert len(src.texcoords) > len(src.vertices)       # a real seam: more UVs than vertices
    for f in sorted((out / "blendshapes").glob("*.obj"))[:5]:
        o = read_obj(f)
        assert o.vertices.shape == src.vertices.shape
        np.testing.assert_array_equal(o.polygons, src.polygons)
        np.testing.assert_array_equal(o.face_texcoords, src.face_texcoords)
        np.testing.assert_allclose(o.texcoords, src.texcoords, atol=1e-6)
    g = read_gltf(out / "hero.glb")
    np.testing.assert_allclose(g.vertices, src.vertices, atol=1e-5)   # no vertex split at the seam
    jaw = read_obj(out / "blendshapes" / "jawOpen.obj").vertices
    np.testing.assert_allclose(g.vertices + g.target_deltas[g.target_names.index("jawOpen")], jaw, atol=1e-4)


def _two_primitive_glb(path, t, rig):
    """The demo target as primitive 0 and a 3-vertex card as primitive 1; rig targets sparse."""
    import pygltflib as g

    card = t.neutral[:3] + [0, 0, 0.5]
    parts = [(t.neutral, t.triangles), (card.astype(np.float32), np.array([[0, 1, 2]]))]
    blobs, views, acc, prims = [], [], [], []

    def add(arr, **kw):
        b = np.ascontiguousarray(arr).tobytes()
        b += b"\0" * (-len(b) % 4)
        views.append(g.BufferView(buffer=0, byteOffset=sum(len(x) for x in blobs), byteLength=len(b)))
        blobs.append(b)
        return len(views) - 1

    names = list(rig)
    for k, (V, F) in enumerate(parts):
        acc.append(g.Accessor(bufferView=add(V.astype(np.float32)), componentType=g.FLOAT, count=len(V),
                              type=g.VEC3, min=V.min(0).tolist(), max=V.max(0).tolist()))
        pos = len(acc) - 1
        acc.append(g.Accessor(bufferView=add(F.astype(np.uint32).ravel()), componentType=g.UNSIGNED_INT,
                              count=F.size, type=g.SCALAR))
        ind = len(acc) - 1
        targets = []
        for n in names:
            D = (rig[n] - t.neutral) if k == 0 else np.zeros((3, 3), np.float32)
            nz = np.nonzero(np.abs(D).max(1) > 0)[0].astype(np.uint32)
            if len(nz):
                sp = g.Sparse(count=len(nz), indices=g.AccessorSparseIndices(bufferView=add(nz), componentType=g.UNSIGNED_INT),
                              values=g.AccessorSparseValues(bufferView=add(D[nz].astype(np.float32))))
                acc.append(g.Accessor(componentType=g.FLOAT, count=len(V), type=g.VEC3, sparse=sp))
            else:
                acc.append(g.Accessor(componentType=g.FLOAT, count=len(V), type=g.VEC3))
            targets.append({"POSITION": len(acc) - 1})
        prims.append(g.Primitive(attributes=g.Attributes(POSITION=pos), indices=ind, targets=targets))
    data = b"".join(blobs)
    gl = g.GLTF2(scene=0, scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0)],
                 meshes=[g.Mesh(primitives=prims, extras={"targetNames": names})], accessors=acc, bufferViews=views,
                 buffers=[g.Buffer(byteLength=len(data), uri="data:application/octet-stream;base64,"
                                   + base64.b64encode(data).decode())])
    gl.save(str(path))


@pytest.mark.slow
def test_glb_with_two_primitives_and_sparse_targets_keeps_its_order(demo, tmp_path):
    _, t, _ = demo
    rig = dict(list(t.rig.items())[:6])
    p = tmp_path / "hero.gltf"
    _two_primitive_glb(p, t, rig)
    src = read_gltf(p)
    assert src.vertices.shape == (t.n_vertices + 3, 3)
    (tmp_path / "landmarks.json").write_text(__import__("json").dumps([int(x) for x in t.landmarks]))
    out = tmp_path / "out"
    run_cli(f"target.path={p}", f"output_dir={out}", "backend=wrap", "tracking=none")
    o = read_gltf(out / "hero.glb")
    np.testing.assert_allclose(o.vertices, src.vertices, atol=1e-6)   # both primitives, in order
    np.testing.assert_array_equal(o.triangles, src.triangles)
    jaw = read_obj(out / "blendshapes" / "jawOpen.obj")
    assert jaw.vertices.shape == src.vertices.shape


@pytest.mark.slow
def test_a_one_mesh_glb_targets_glb_is_the_input_with_the_shapes_added(demo, tmp_path):
    """A GLB avatar of one mesh (nothing else to move): <target>.glb is the input file, its material,
    node (name, translation) and own targets kept, with the 51 ARKit targets after them, each
    equal to its OBJ; it used to be a new GLB of the bare head."""
    import json

    import pygltflib as g

    from framework.io import load_character
    from framework.io.gltf import write_glb

    _, t, _ = demo
    rig = dict(list(t.rig.items())[:3])
    p = tmp_path / "hero.glb"
    write_glb(p, t.neutral, t.triangles, {n: s - t.neutral for n, s in rig.items()}, name="hero")
    gl = g.GLTF2.load_binary(str(p))
    gl.materials = [g.Material(name="Skin", pbrMetallicRoughness=g.PbrMetallicRoughness(baseColorFactor=[0.9, 0.7, 0.6, 1]))]
    gl.meshes[0].primitives[0].material = 0
    gl.nodes[0].name, gl.nodes[0].translation = "Body", [0.0, 1.5, 0.0]
    gl.save_binary(str(p))
    (tmp_path / "landmarks.json").write_text(json.dumps([int(x) for x in t.landmarks]))
    out = tmp_path / "out"
    run_cli(f"target.path={p}", f"output_dir={out}", "backend=deformation_transfer", "tracking=none")
    o = g.GLTF2.load_binary(str(out / "hero.glb"))
    assert [m.name for m in o.materials] == ["Skin"] and o.meshes[0].primitives[0].material == 0
    assert o.nodes[0].name == "Body" and o.nodes[0].translation == [0.0, 1.5, 0.0]
    names = o.meshes[0].extras["targetNames"]
    files = sorted((out / "blendshapes").glob("*.obj"))
    assert names[:3] == list(rig) and sorted(names[3:]) == sorted(f.stem for f in files) and len(files) == 51
    back = load_character(out / "hero.glb")
    np.testing.assert_allclose(back.neutral, t.neutral + [0, 1.5, 0], atol=1e-6 * t.diagonal)
    for n, s in rig.items():
        np.testing.assert_allclose(back.rig[n], s + [0, 1.5, 0], atol=1e-6 * t.diagonal)
    for f in files:
        np.testing.assert_allclose(back.blendshapes[f.stem], read_obj(f, vertices_only=True).vertices, atol=1e-6 * t.diagonal)
    mapping = json.loads((out / "arkit_mapping.json").read_text())
    assert "glb_morph_target" not in mapping["shapes"][0] and "come first" in mapping["glb_morph_targets"]


@pytest.mark.slow
@pytest.mark.parametrize("version", ["0.x", "1.0"])
def test_a_vrm_target_gets_its_vrm_back_with_a_perfect_sync_expression_per_shape(demo, tmp_path, version):
    """A .vrm target: <target>.vrm (and .glb, the same file) has an expression per ARKit shape,
    named as perfect sync names them (EyeBlinkLeft), binding the shape's own morph target; the
    file's expressions, one of them already a perfect sync one, stay as they were."""
    import json

    import pygltflib as g

    from framework.arkit import ARKIT_NAMES
    from framework.io.gltf import write_glb

    _, t, _ = demo
    rig = dict(list(t.rig.items())[:2])
    p = tmp_path / "hero.vrm"
    write_glb(p, t.neutral, t.triangles, {n: s - t.neutral for n, s in rig.items()}, name="Face")
    gl = g.GLTF2.load_binary(str(p))
    if version == "0.x":
        own = [{"name": "Blink", "presetName": "blink", "binds": [{"mesh": 0, "index": 0, "weight": 100}]},
               {"name": "mouthSmileLeft", "presetName": "unknown", "binds": [{"mesh": 0, "index": 1, "weight": 50}]}]
        gl.extensions = {"VRM": {"specVersion": "0.0", "blendShapeMaster": {"blendShapeGroups": own}}}
    else:
        own = {"preset": {"blink": {"morphTargetBinds": [{"node": 0, "index": 0, "weight": 1.0}]}},
               "custom": {"MouthSmileLeft": {"morphTargetBinds": [{"node": 0, "index": 1, "weight": 0.5}]}}}
        gl.extensions = {"VRMC_vrm": {"specVersion": "1.0", "expressions": own}}
    gl.extensionsUsed = list(gl.extensions)
    gl.save_binary(str(p))
    (tmp_path / "landmarks.json").write_text(json.dumps([int(x) for x in t.landmarks]))
    out = tmp_path / "out"
    run_cli(f"target.path={p}", f"output_dir={out}", "backend=deformation_transfer", "tracking=none")
    assert (out / "hero.vrm").read_bytes() == (out / "hero.glb").read_bytes()
    o = g.GLTF2.load_binary(str(out / "hero.vrm"))
    names = o.meshes[0].extras["targetNames"]
    made = [n for n in ARKIT_NAMES if (out / "blendshapes" / f"{n}.obj").exists()]
    want = [n[0].upper() + n[1:] for n in made if n != "mouthSmileLeft"]
    if version == "0.x":
        groups = o.extensions["VRM"]["blendShapeMaster"]["blendShapeGroups"]
        assert groups[:2] == own and [gr["name"] for gr in groups[2:]] == want
        clip = {gr["name"]: gr for gr in groups}["JawOpen"]
        assert clip["binds"] == [{"mesh": 0, "index": names.index("jawOpen"), "weight": 100}] and not clip["isBinary"]
    else:
        ex = o.extensions["VRMC_vrm"]["expressions"]
        assert ex["preset"] == own["preset"] and ex["custom"]["MouthSmileLeft"] == own["custom"]["MouthSmileLeft"]
        assert sorted(ex["custom"]) == sorted(want + ["MouthSmileLeft"])
        assert ex["custom"]["JawOpen"]["morphTargetBinds"] == [{"node": 0, "index": names.index("jawOpen"), "weight": 1.0}]
    mapping = json.loads((out / "arkit_mapping.json").read_text())
    assert mapping["vrm_expressions"] == want and mapping["vrm"].startswith("hero.vrm: ")
