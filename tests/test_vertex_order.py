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
