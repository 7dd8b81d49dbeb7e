"""Readers and writers on real files, round trips, and clear errors on bad input."""
import json

import numpy as np
import pytest

from conftest import FACEX_SAMPLE, ICT_NPZ, MPFB, needs_shared, tetra_character
from framework.errors import InputError
from framework.io import (load_character, load_shapes, read_gltf, read_obj, save_character_folder,
                          write_character_glb, write_glb, write_obj)


def _naive_obj_vertices(path):
    return np.array([l.split()[1:4] for l in open(path) if l.startswith("v ")], np.float32)


@needs_shared
def test_obj_keeps_order_quads_and_uvs(tmp_path):
    src = FACEX_SAMPLE / "generic_neutral_mesh.obj"
    m = read_obj(src)
    assert m.vertices.shape == (26719, 3) and m.polygons.shape == (26384, 4)
    np.testing.assert_array_equal(m.vertices, _naive_obj_vertices(src))
    assert m.texcoords.shape == (28911, 2) and m.face_texcoords.shape == m.polygons.shape
    assert m.mtllib == "ICTFaceModelMaterial.mtl"
    out = tmp_path / "n.obj"
    write_obj(out, m.vertices, m.polygons, m.texcoords, m.face_texcoords)
    back = read_obj(out)
    np.testing.assert_allclose(back.vertices, m.vertices, atol=1e-5)
    np.testing.assert_array_equal(back.polygons, m.polygons)
    np.testing.assert_array_equal(back.face_texcoords, m.face_texcoords)
    n_quads = int((m.polygons[:, 3] >= 0).sum())
    assert n_quads > 25000
    assert sum(1 for l in open(out) if l.startswith("f ") and len(l.split()) == 5) == n_quads


def test_obj_mixed_polygons_and_negative_indices(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nf 1 2 3 4\nf -4 -1 -3\n")
    m = read_obj(p)
    np.testing.assert_array_equal(m.polygons, [[0, 1, 2, 3], [1, 4, 2, -1]])


@pytest.mark.parametrize("vlines", [
    "v 1 2 3\r\nv 4.5 -6e-3 .7\r\nv 1E+2 -0 +1.\r\n",            # CRLF, exponents, signs
    "v\t1\t2\t3\nv 1  2   3  \nv 1 2 3 # a comment\n",              # tabs, runs of spaces, a comment
    "v 1 2 3 1\nv 4 5 6 1\nv 7 8 9 1\n",                            # a w coordinate
    "v 1 2 3 0.5 0.5 0.5\nv 4 5 6 1 1 1\nv 7 8 9 0 0 0\n",          # vertex colours
    "v 1 2\nv 1 2 3 4\nv 1 2 3\n",                                  # ragged: an error either way
    "v 1 2 x\nv 1 2 3\nv 1 2 3\n",
    "v inf 0 0\nv 1 2 3\nv 1 2 3\n",
    "v 1 2 3\nvt 0 0\nv 4 5 6\n# between\nv 7 8 9\n",               # vertex lines in three blocks
])
def test_a_shape_files_vertices_read_as_the_whole_file_reads_them(tmp_path, vlines):
    """Shape files are read for their vertices alone, in one C-level parse; what it gives (or the
    error it raises) is the whole-file reader's, bit for bit."""
    p = tmp_path / "s.obj"
    p.write_bytes(("mtllib a.mtl\n" + vlines + "vn 0 0 1\nf 1 2 3\nmtllib b.mtl\n").encode())
    try:
        whole = read_obj(p)
    except InputError as e:
        with pytest.raises(InputError, match=str(e).split(": ", 1)[1][:30]):
            read_obj(p, vertices_only=True)
        return
    alone = read_obj(p, vertices_only=True)
    assert alone.vertices.dtype == np.float32 and alone.mtllib == whole.mtllib == "b.mtl"
    np.testing.assert_array_equal(alone.vertices.view(np.uint32), whole.vertices.view(np.uint32))
    p.write_bytes(vlines.encode().rstrip(b"\n"))             # the last vertex line ends the file
    np.testing.assert_array_equal(read_obj(p, vertices_only=True).vertices, whole.vertices)


def test_obj_writes_each_polygons_corners_wherever_the_padding_sits():
    """Mixed polygon sizes, one pad (-1) inside a row: every corner that is not a pad is written, in
    order, with its UV, as a line-at-a-time writer did."""
    from framework.io.obj import format_obj

    V, T = np.zeros((5, 3)), np.zeros((5, 2))
    P = np.array([[0, -1, 1, 2], [0, 1, 2, 3], [4, 3, 2, -1]])
    text = format_obj(V, P, T, P, groups=[("a", 0), ("b", 2)]).splitlines()[5 + 5:]
    assert text == ["o a", "f 1/1 2/2 3/3", "f 1/1 2/2 3/3 4/4", "o b", "f 5/5 4/4 3/3"]


def test_shapes_of_one_topology_write_as_one_file_at_a_time_would(tmp_path):
    """write_objs formats the faces, UVs and objects once for all the shapes: every file is the
    bytes write_obj writes (mixed polygons with a pad inside a row, UVs, two objects, headers)."""
    from framework.io import write_objs

    rng = np.random.default_rng(3)
    P = np.array([[0, 1, 2, 3], [0, -1, 2, 4], [4, 3, 2, -1]])
    T, FT = rng.random((6, 2)), np.array([[0, 1, 2, 3], [0, -1, 2, 5], [5, 3, 2, -1]])
    shapes = {n: rng.normal(size=(5, 3)) for n in ("jawOpen", "eyeBlinkLeft", "x")}
    (tmp_path / "one").mkdir()
    (tmp_path / "all").mkdir()
    for n, V in shapes.items():
        write_obj(tmp_path / "one" / f"{n}.obj", V, P, T, FT, header=f"shape {n}\nsecond line", groups=[("a", 0), ("b", 2)])
    write_objs({tmp_path / "all" / f"{n}.obj": (V, f"shape {n}\nsecond line") for n, V in shapes.items()},
               P, T, FT, [("a", 0), ("b", 2)])
    for n in shapes:
        assert (tmp_path / "all" / f"{n}.obj").read_bytes() == (tmp_path / "one" / f"{n}.obj").read_bytes()
    assert not list((tmp_path / "all").glob("*.tmp"))


@pytest.mark.parametrize("text,message", [
    ("", "no vertices"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "face 0 references vertex 9 but the file has 3 vertices"),
    ("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 x 3\n", "cannot parse face"),
])
def test_obj_errors_name_the_file_and_problem(tmp_path, text, message):
    p = tmp_path / "bad.obj"
    p.write_text(text)
    with pytest.raises(InputError, match=message) as e:
        read_obj(p)
    assert str(p) in str(e.value)


def test_glb_roundtrip_positions_names_and_animation(tmp_path):
    ch = tetra_character()
    rng = np.random.default_rng(0)
    targets = {"jawOpen": rng.normal(size=(6, 3)).astype(np.float32),
               "eyeBlinkLeft": rng.normal(size=(6, 3)).astype(np.float32)}
    W = rng.random((5, 2)).astype(np.float32)
    write_glb(tmp_path / "a.glb", ch.neutral, ch.triangles, targets, weights=W, fps=25)
    g = read_gltf(tmp_path / "a.glb")
    np.testing.assert_array_equal(g.vertices, ch.neutral)
    assert g.target_names == ["jawOpen", "eyeBlinkLeft"]
    np.testing.assert_array_equal(g.target_deltas, np.stack(list(targets.values())))
    np.testing.assert_array_equal(g.triangles, ch.triangles)
    np.testing.assert_allclose(g.weights, W)
    np.testing.assert_allclose(g.weights_times, np.arange(5) / 25, atol=1e-7)
    back = load_character(tmp_path / "a.glb")
    assert list(back.blendshapes) == ["eyeBlinkLeft", "jawOpen"]
    np.testing.assert_allclose(back.blendshapes["jawOpen"], ch.neutral + targets["jawOpen"], atol=1e-6)
    assert back.animation.shape == (5, 6, 3)


@pytest.mark.parametrize("n_vertices", [3000, 70000])
def test_morph_targets_are_stored_without_loss_and_only_as_large_as_they_move(tmp_path, n_vertices):
    """A target that moves nothing has no data, one that moves a few vertices is sparse (16-bit ids
    up to 65,536 vertices, 32-bit past that), the others dense; all read back bit for bit."""
    import pygltflib

    rng = np.random.default_rng(1)
    V = rng.normal(size=(n_vertices, 3)).astype(np.float32)
    T = np.arange(3 * (n_vertices // 3), dtype=np.int32).reshape(-1, 3)
    few = np.zeros_like(V)
    ids = np.sort(rng.choice(n_vertices, 40, replace=False))
    few[ids] = rng.normal(size=(40, 3))
    few[ids[0], 1:] = 0.0                   # a vertex that moves along x alone still moves
    half = np.zeros_like(V)
    half[: 7 * n_vertices // 8] = 0.01      # 7/8 moving: dense is smaller than ids and values
    targets = {"still": np.zeros_like(V), "few": few, "half": half, "all": rng.normal(size=V.shape).astype(np.float32)}
    write_glb(tmp_path / "a.glb", V, T, targets)
    g = read_gltf(tmp_path / "a.glb")
    assert g.target_names == list(targets)
    np.testing.assert_array_equal(g.target_deltas, np.stack(list(targets.values())))
    gl = pygltflib.GLTF2.load_binary(str(tmp_path / "a.glb"))
    acc = [gl.accessors[t["POSITION"] if isinstance(t, dict) else t.POSITION] for t in gl.meshes[0].primitives[0].targets]
    assert acc[0].bufferView is None and acc[0].sparse is None and acc[0].min == acc[0].max == [0, 0, 0]
    assert acc[1].bufferView is None and acc[1].sparse.count == 40
    assert acc[1].sparse.indices.componentType == (5123 if n_vertices <= 65536 else 5125)
    np.testing.assert_allclose(acc[1].min, few.min(0))
    assert acc[2].sparse is None and acc[3].sparse is None and acc[2].bufferView is not None
    # the whole file: the neutral, the indices and two dense targets, the sparse one's 40 rows, no more
    dense = 12 * n_vertices
    assert (tmp_path / "a.glb").stat().st_size < dense * 3 + 12 * len(T) + 40 * 16 + 4096


def test_the_vertices_a_shape_moves_are_those_with_any_offset_other_than_zero():
    """One rule for every sparse writer (glTF, USD, PMX): a row moves if any component is not zero;
    -0.0 is zero; flat (3V,) offsets are read as rows."""
    from framework.io.morphs import moving_vertices

    d = np.zeros((6, 3), np.float32)
    d[1, 2] = 1e-30                          # a tiny z alone still moves
    d[3] = -0.0
    d[4] = [0.5, -0.5, 0.0]
    np.testing.assert_array_equal(moving_vertices(d), [1, 4])
    np.testing.assert_array_equal(moving_vertices(d.ravel()), [1, 4])
    assert moving_vertices(np.zeros((5, 3))).size == 0


def test_usd_blend_shapes_keep_only_the_points_they_move_and_usdskel_applies_them_so(tmp_path):
    """A shape that moves few points is written with its pointIndices (one that moves none with one
    zero offset: a reader testing the list's length would take an empty one as not given); UsdSkel's
    own blend-shape evaluation and our reader give back the offsets as written, and a dense shape
    stays dense."""
    from pxr import Usd, UsdSkel, Vt

    from framework.io.usd import read_usd_blendshapes, write_usd

    rng = np.random.default_rng(2)
    V = rng.normal(size=(60, 3)).astype(np.float32)
    P = np.arange(60).reshape(-1, 3)
    few = np.zeros_like(V)
    few[[4, 9, 33]] = rng.normal(size=(3, 3))
    shapes = {"jawOpen": rng.normal(size=V.shape).astype(np.float32), "eyeBlinkLeft": few,
              "cheekPuff": np.zeros_like(V)}
    write_usd(tmp_path / "t.usda", V, P, shapes)
    stage = Usd.Stage.Open(str(tmp_path / "t.usda"))
    ids = {n: UsdSkel.BlendShape(stage.GetPrimAtPath(f"/Root/Head/{n}")).GetPointIndicesAttr().Get() for n in shapes}
    assert ids["jawOpen"] is None and list(ids["eyeBlinkLeft"]) == [4, 9, 33] and list(ids["cheekPuff"]) == [0]
    _, back = read_usd_blendshapes(tmp_path / "t.usda")
    for n in shapes:
        np.testing.assert_array_equal(back[n], shapes[n])
    q = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(stage.GetPrimAtPath("/Root/Head")))
    w = np.array([0.25, 1.0, 0.7], np.float32)
    points = Vt.Vec3fArray.FromNumpy(V)
    sub, bs, ss = q.ComputeSubShapeWeights(Vt.FloatArray.FromNumpy(w))
    assert q.ComputeDeformedPoints(sub, bs, ss, q.ComputeBlendShapePointIndices(), q.ComputeSubShapePointOffsets(), points)
    np.testing.assert_allclose(np.array(points), V + sum(k * shapes[n] for k, n in zip(w, shapes)), atol=1e-6)


def _gltf_by_hand(tmp_path, sparse=True, node_translation=(0, 0, 0), prim_extras=False, two_prims=False):
    """A .gltf written without blendforge's writer: sparse target, node transform, 2 primitives."""
    import base64

    import pygltflib as g

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32)
    idx = np.array([0, 1, 2, 1, 3, 2], np.uint16)
    sp_idx = np.array([3], np.uint16)
    sp_val = np.array([[0, 0, 0.5]], np.float32)
    dense = np.zeros((4, 3), np.float32)
    dense[3] = [0, 0, 0.5]
    blobs = [V.tobytes(), idx.tobytes() + b"\0\0", sp_idx.tobytes() + b"\0\0", sp_val.tobytes(), dense.tobytes()]
    offs = np.cumsum([0] + [len(b) for b in blobs])
    data = b"".join(blobs)
    views = [g.BufferView(buffer=0, byteOffset=int(offs[i]), byteLength=len(blobs[i])) for i in range(5)]
    acc = [g.Accessor(bufferView=0, componentType=g.FLOAT, count=4, type=g.VEC3, min=[0, 0, 0], max=[1, 1, 0]),
           g.Accessor(bufferView=1, componentType=g.UNSIGNED_SHORT, count=6, type=g.SCALAR)]
    if sparse:
        acc.append(g.Accessor(componentType=g.FLOAT, count=4, type=g.VEC3, sparse=g.Sparse(
            count=1, indices=g.AccessorSparseIndices(bufferView=2, componentType=g.UNSIGNED_SHORT),
            values=g.AccessorSparseValues(bufferView=3))))
    else:
        acc.append(g.Accessor(bufferView=4, componentType=g.FLOAT, count=4, type=g.VEC3))
    extras = {"targetNames": ["eyeBlink_L"]}
    prim = g.Primitive(attributes=g.Attributes(POSITION=0), indices=1, targets=[{"POSITION": 2}],
                       extras=extras if prim_extras else {})
    prims = [prim, prim] if two_prims else [prim]
    mesh = g.Mesh(primitives=prims, extras={} if prim_extras else extras)
    gl = g.GLTF2(scene=0, scenes=[g.Scene(nodes=[0])],
                 nodes=[g.Node(children=[1], translation=list(node_translation)), g.Node(mesh=0)],
                 meshes=[mesh], accessors=acc, bufferViews=views,
                 buffers=[g.Buffer(byteLength=len(data),
                                   uri="data:application/octet-stream;base64," + base64.b64encode(data).decode())])
    p = tmp_path / "hand.gltf"
    gl.save(str(p))
    return p


@pytest.mark.parametrize("sparse", [True, False])
@pytest.mark.parametrize("prim_extras", [True, False])
def test_gltf_sparse_transform_names(tmp_path, sparse, prim_extras):
    p = _gltf_by_hand(tmp_path, sparse=sparse, node_translation=(0, 2, 0), prim_extras=prim_extras)
    ch = load_character(p)
    np.testing.assert_allclose(ch.neutral[:, 1], [2, 2, 3, 3])  # parent node's translation applied
    assert list(ch.blendshapes) == ["eyeBlinkLeft"]
    np.testing.assert_allclose(ch.blendshapes["eyeBlinkLeft"] - ch.neutral, [[0, 0, 0]] * 3 + [[0, 0, 0.5]])


def test_gltf_several_primitives_concatenate(tmp_path):
    g = read_gltf(_gltf_by_hand(tmp_path, two_prims=True))
    assert g.vertices.shape == (8, 3) and g.triangles.max() == 7
    assert g.target_deltas.shape == (1, 8, 3)


@pytest.mark.parametrize("content,message", [(b"", "empty"), (b"glTF\x02\x00\x00\x00garbage", "not a readable glTF")])
def test_gltf_errors(tmp_path, content, message):
    p = tmp_path / "bad.glb"
    p.write_bytes(content)
    with pytest.raises(InputError, match=message):
        load_character(p)


def test_character_folder_roundtrip_and_aliases(tmp_path):
    ch = tetra_character()
    ch.blendshapes = {"jawOpen": ch.neutral + 0.1, "eyeBlinkLeft": ch.neutral * 1.1}
    ch.rig = {"lid_L": ch.neutral * 0.9}
    ch.animation = np.stack([ch.neutral, ch.neutral + 0.2]).astype(np.float32)
    ch.landmarks = np.array([0, 1, 2, 3, 4, 5] + [-1] * 62, np.int32)
    save_character_folder(ch, tmp_path / "c")
    (tmp_path / "c" / "blendshapes" / "eyeBlinkLeft.obj").rename(tmp_path / "c" / "blendshapes" / "eyeBlink_L.obj")
    back = load_character(tmp_path / "c")
    assert sorted(back.blendshapes) == ["eyeBlinkLeft", "jawOpen"] and list(back.rig) == ["lid_L"]
    np.testing.assert_allclose(back.blendshapes["eyeBlinkLeft"], ch.neutral * 1.1, atol=1e-6)
    np.testing.assert_array_equal(back.landmarks, ch.landmarks)
    assert back.animation.shape == (2, 6, 3)


def _folder(tmp_path):
    ch = tetra_character()
    save_character_folder(ch, tmp_path / "c")
    return tmp_path / "c", ch


def test_folder_errors(tmp_path):
    d, ch = _folder(tmp_path)
    (d / "blendshapes").mkdir()
    write_obj(d / "blendshapes" / "jawOpen.obj", ch.neutral[:5], ch.polygons[:1])
    with pytest.raises(InputError, match="jawOpen.obj: has 5 vertices but the neutral has 6"):
        load_character(d)
    write_obj(d / "blendshapes" / "jawOpen.obj", ch.neutral, ch.polygons)
    write_obj(d / "blendshapes" / "JawOpen.obj", ch.neutral, ch.polygons)
    with pytest.raises(InputError, match="blendshapes: blendshapes .JawOpen. and .jawOpen. both mean .jawOpen."):
        load_character(d)
    (d / "blendshapes" / "JawOpen.obj").unlink()
    (d / "landmarks.json").write_text(json.dumps({"scheme": "multipie68", "vertices": [99] * 68}))
    with pytest.raises(InputError, match=r"landmarks.json: landmark 0 is vertex 99, but the mesh has 6 vertices"):
        load_character(d)
    (d / "landmarks.json").unlink()
    np.savez(d / "animation.npz", frames=np.zeros((2, 5, 3), np.float32))
    with pytest.raises(InputError, match=r"frames must be \(N, 6, 3\)"):
        load_character(d)
    with pytest.raises(InputError, match="is not a character folder"):
        load_character(tmp_path)
    with pytest.raises(InputError, match="no such file"):
        load_character(tmp_path / "missing")


def test_unknown_names_become_rig_with_warning_and_degenerate_faces_warn(tmp_path):
    d, ch = _folder(tmp_path)
    (d / "blendshapes").mkdir()
    write_obj(d / "blendshapes" / "smirk.obj", ch.neutral * 1.2, ch.polygons)
    with pytest.warns(UserWarning, match="not ARKit"):
        back = load_character(d)
    assert "smirk" in back.rig and not back.blendshapes
    V = np.vstack([ch.neutral, ch.neutral[:1]])
    P = np.vstack([ch.polygons, [[0, 6, 1]]])
    write_obj(d / "neutral.obj", V, P)
    import shutil
    shutil.rmtree(d / "blendshapes")
    with pytest.warns(UserWarning, match="degenerate"):
        load_character(d)


@needs_shared
def test_facekit_folder_and_npz_agree():
    fx = load_character(FACEX_SAMPLE)
    assert sorted(fx.blendshapes) == ["eyeBlinkLeft", "jawOpen", "mouthSmileLeft"]
    npz = load_character(ICT_NPZ)
    assert len(npz.blendshapes) == 51 and "browInnerUp" in npz.blendshapes and npz.units == "cm"
    for n in fx.blendshapes:
        np.testing.assert_allclose(fx.blendshapes[n], npz.blendshapes[n], atol=2e-5)
    np.testing.assert_array_equal(fx.landmarks, npz.landmarks)
    np.testing.assert_array_equal(fx.triangles, np.load(ICT_NPZ)["triangles"])  # fan split in order


@needs_shared
def test_mpfb_npz_with_sibling_landmarks():
    ch = load_character(MPFB)
    assert ch.n_vertices == 4409 and len(ch.blendshapes) == 51 and ch.landmarks.shape == (68,)


def test_glb_of_character_and_load_shapes(tmp_path, demo):
    s, t, gt = demo
    write_character_glb(tmp_path / "t.glb", t, gt)
    back = load_character(tmp_path / "t.glb")
    np.testing.assert_array_equal(back.neutral, t.neutral)
    assert list(back.blendshapes) == list(gt)
    for n in gt:
        np.testing.assert_allclose(back.blendshapes[n], gt[n], atol=1e-5)
    (tmp_path / "gt").mkdir()
    write_obj(tmp_path / "gt" / "jawOpen.obj", gt["jawOpen"], t.polygons)
    shapes = load_shapes(tmp_path / "gt", t)
    np.testing.assert_allclose(shapes["jawOpen"], gt["jawOpen"], atol=1e-5)


def test_a_character_creator_glbs_numbered_arkit_morphs_are_its_shapes_and_its_own_are_rig(tmp_path):
    """A CC4 export carries its ARKit morphs numbered (A14_Eye_Blink_Left) beside its own (Eye_Blink_L,
    V_Open): read back, the numbered ones are the blendshapes under their ARKit names, the others
    the rig, offsets as written."""
    ch = tetra_character()
    rng = np.random.default_rng(0)
    names = ["A14_Eye_Blink_Left", "Eye_Blink_L", "A25_Jaw_Open", "V_Open", "A38_Mouth_Smile_Left", "Mouth_Smile_L"]
    shapes = {n: ch.neutral + rng.normal(size=ch.neutral.shape).astype(np.float32) * 0.01 for n in names}
    write_character_glb(tmp_path / "cc4.glb", ch.replace(blendshapes={}), shapes)
    with pytest.warns(UserWarning, match="spells more exactly"):
        got = load_character(tmp_path / "cc4.glb")
    assert list(got.blendshapes) == ["eyeBlinkLeft", "jawOpen", "mouthSmileLeft"]
    assert sorted(got.rig) == ["Eye_Blink_L", "Mouth_Smile_L", "V_Open"]
    np.testing.assert_allclose(got.blendshapes["eyeBlinkLeft"], shapes["A14_Eye_Blink_Left"], atol=1e-6)
    np.testing.assert_allclose(got.rig["Eye_Blink_L"], shapes["Eye_Blink_L"], atol=1e-6)


@pytest.mark.parametrize("extension, says", [
    ("KHR_draco_mesh_compression", "compressed \\(KHR_draco_mesh_compression\\).*Compression off; or pip install DracoPy"),
    ("EXT_meshopt_compression", "compressed \\(EXT_meshopt_compression\\).*without mesh compression$")])
def test_a_glb_that_requires_mesh_compression_is_refused_with_what_to_do(tmp_path, monkeypatch, extension, says):
    """A file that requires a compression extension has no plain copy of its vertices: read as they
    lie, its accessors would give zeros or compressed bytes as positions. One that only uses it
    keeps the plain data beside (the extension's fallback) and reads as without it."""
    import pygltflib

    ch = tetra_character()
    write_character_glb(tmp_path / "plain.glb", ch, {})
    g = pygltflib.GLTF2.load_binary(str(tmp_path / "plain.glb"))
    g.extensionsUsed = [extension]
    g.save_binary(str(tmp_path / "used.glb"))
    np.testing.assert_array_equal(load_character(tmp_path / "used.glb").neutral, ch.neutral)
    g.extensionsRequired = [extension]
    g.save_binary(str(tmp_path / "required.glb"))
    monkeypatch.setattr("framework.io.gltf._dracopy", lambda: None)     # Draco: where DracoPy is missing
    with pytest.raises(InputError, match=says):
        load_character(tmp_path / "required.glb")


def _draco_glb(path, ch, shapes, garbage: bool = False):
    """``ch`` as a GLB whose primitive requires KHR_draco_mesh_compression: positions and triangles in
    a Draco stream (sequential, order kept, 20-bit positions), its accessors without data, its morph
    targets plain; ``garbage``: the stream's bytes are not Draco."""
    import DracoPy
    import pygltflib

    write_character_glb(path, ch, shapes)
    g = pygltflib.GLTF2.load_binary(str(path))
    prim = g.meshes[0].primitives[0]
    stream = b"not a draco stream at all" if garbage else \
        DracoPy.encode(ch.neutral, ch.triangles, quantization_bits=20, preserve_order=True)
    blob = bytearray(g.binary_blob())
    blob += b"\0" * (-len(blob) % 4)
    g.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(stream)))
    blob += stream
    blob += b"\0" * (-len(blob) % 4)
    g.buffers[0].byteLength = len(blob)
    g.set_binary_blob(bytes(blob))
    for a in (prim.attributes.POSITION, prim.indices):
        g.accessors[a].bufferView, g.accessors[a].byteOffset = None, None       # no plain copy
    prim.extensions = {"KHR_draco_mesh_compression": {"bufferView": len(g.bufferViews) - 1,
                                                      "attributes": {"POSITION": 0}}}
    g.extensionsUsed = g.extensionsRequired = ["KHR_draco_mesh_compression"]
    g.save_binary(str(path))


def test_a_draco_compressed_glb_is_decoded_in_its_vertex_order(tmp_path, demo):
    """KHR_draco_mesh_compression (required, no plain copy) is decoded by DracoPy: positions within
    the stream's quantization, the triangles and vertex order kept, the morph targets (plain, as the
    extension keeps them) on the decoded vertices; a stream that is not Draco is one line."""
    _, t, _ = demo
    shapes = dict(list(t.rig.items())[:3])
    _draco_glb(tmp_path / "draco.glb", t, shapes)
    with pytest.warns(UserWarning):
        got = load_character(tmp_path / "draco.glb")
    step = float(np.ptp(t.neutral, 0).max()) / 2 ** 20
    assert got.n_vertices == t.n_vertices and np.abs(got.neutral - t.neutral).max() < 2 * step
    np.testing.assert_array_equal(got.triangles, t.triangles)
    for n, s in shapes.items():
        np.testing.assert_allclose(got.rig[n] - got.neutral, s - t.neutral, atol=1e-6)
    _draco_glb(tmp_path / "bad.glb", t, shapes, garbage=True)
    with pytest.raises(InputError, match="bad.glb: primitive 0: its Draco-compressed data cannot be decoded"):
        load_character(tmp_path / "bad.glb")


def test_a_neutral_at_one_point_or_on_a_line_is_refused():
    """A head needs a surface: positions that all read as zeros (an accessor without data) or lie on
    one line are an input error, not a crash inside landmark detection."""
    from framework.character import Character

    ch = tetra_character()
    with pytest.raises(InputError, match="all 6 vertices of the neutral lie at one point"):
        Character(name="p", neutral=np.zeros_like(ch.neutral), polygons=ch.polygons).validate()
    line = np.outer(np.arange(6), [1.0, 2.0, 0.5]).astype(np.float32)
    with pytest.raises(InputError, match="no face of the neutral has any area"):
        Character(name="l", neutral=line, polygons=ch.polygons).validate()
    Character(name="ok", neutral=ch.neutral, polygons=ch.polygons).validate()  # a real surface passes


def test_normalized_signed_morph_offsets_read_as_gltf_says(tmp_path):
    """KHR_mesh_quantization stores offsets as normalized integers: c / 127 for a byte, and the
    most negative byte, -128, is -1 (glTF clamps it), not -1.008."""
    import base64

    import pygltflib as g

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    D = np.array([[0, 0, 127, 0], [0, -128, 0, 0], [64, 0, 0, 0]], np.int8)  # VEC3 padded to 4 bytes
    data = V.tobytes() + D.tobytes()
    gl = g.GLTF2(scene=0, scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0)],
                 meshes=[g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=0), targets=[{"POSITION": 1}])],
                                extras={"targetNames": ["jawOpen"]})],
                 accessors=[g.Accessor(bufferView=0, componentType=g.FLOAT, count=3, type=g.VEC3),
                            g.Accessor(bufferView=1, componentType=g.BYTE, normalized=True, count=3, type=g.VEC3)],
                 bufferViews=[g.BufferView(buffer=0, byteOffset=0, byteLength=36),
                              g.BufferView(buffer=0, byteOffset=36, byteLength=12, byteStride=4)],
                 buffers=[g.Buffer(byteLength=len(data),
                                   uri="data:application/octet-stream;base64," + base64.b64encode(data).decode())],
                 extensionsUsed=["KHR_mesh_quantization"], extensionsRequired=["KHR_mesh_quantization"])
    gl.save(str(tmp_path / "q.gltf"))
    got = read_gltf(tmp_path / "q.gltf").target_deltas[0]
    np.testing.assert_allclose(got, [[0, 0, 1], [0, -1, 0], [64 / 127, 0, 0]], atol=1e-7)


def test_a_gltfs_percent_encoded_buffer_uri_names_the_file_with_a_space(tmp_path):
    """glTF URIs are percent-encoded: ``my%20head.bin`` for ``my head.bin`` (Blender's exporter writes
    its texture paths so). The file is found (it was "missing" before); a file literally named
    ``my%20head.bin`` wins."""
    import pygltflib

    ch = tetra_character()
    write_character_glb(tmp_path / "t.glb", ch, {})
    g = pygltflib.GLTF2.load_binary(str(tmp_path / "t.glb"))
    folder = tmp_path / "a folder"
    folder.mkdir()
    (folder / "my head.bin").write_bytes(g.binary_blob())
    g.buffers[0].uri = "my%20head.bin"
    g.save_json(str(folder / "my head.gltf"))
    np.testing.assert_array_equal(load_character(folder / "my head.gltf").neutral, ch.neutral)
    (folder / "my%20head.bin").write_bytes(b"\0" * len(g.binary_blob()))  # named literally: read instead
    with pytest.raises(InputError, match="lie at one point"):                # (its zeros, not the head)
        load_character(folder / "my head.gltf")
    (folder / "my head.bin").unlink()
    (folder / "my%20head.bin").unlink()
    with pytest.raises(InputError, match="buffer 0 refers to 'my%20head.bin', which is missing"):
        load_character(folder / "my head.gltf")


@pytest.mark.parametrize("mode, indices, triangles", [
    (5, [0, 1, 2, 3], [[0, 1, 2], [1, 3, 2]]),                        # a strip: every other one turned
    (5, [0, 1, 2, 2, 2, 3], [[0, 1, 2]]),                             # its joins (zero area) dropped
    (6, [0, 1, 3, 2], [[1, 3, 0], [3, 2, 0]]),                        # a fan around vertex 0
])
def test_triangle_strips_and_fans_read_as_glTF_defines_them(tmp_path, mode, indices, triangles):
    """glTF's TRIANGLE_STRIP (5) and TRIANGLE_FAN (6) are triangle lists as the spec defines them,
    each triangle facing the same way (+z on this square); a primitive of lines (1) is still refused."""
    import base64

    import pygltflib as g

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32)
    I = np.array(indices, np.uint16)
    data = V.tobytes() + I.tobytes() + b"\0" * (len(I) % 2 * 2)

    def write(mode):
        gl = g.GLTF2(scene=0, scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0)],
                     meshes=[g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=0), indices=1, mode=mode)])],
                     accessors=[g.Accessor(bufferView=0, componentType=g.FLOAT, count=4, type=g.VEC3),
                                g.Accessor(bufferView=1, componentType=g.UNSIGNED_SHORT, count=len(I), type=g.SCALAR)],
                     bufferViews=[g.BufferView(buffer=0, byteOffset=0, byteLength=48),
                                  g.BufferView(buffer=0, byteOffset=48, byteLength=2 * len(I))],
                     buffers=[g.Buffer(byteLength=len(data),
                                       uri="data:application/octet-stream;base64," + base64.b64encode(data).decode())])
        gl.save(str(tmp_path / f"m{mode}.gltf"))
        return tmp_path / f"m{mode}.gltf"

    T = read_gltf(write(mode)).triangles
    np.testing.assert_array_equal(T, triangles)
    n = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    assert (n[:, 2] > 0).all() and not n[:, :2].any()
    with pytest.raises(InputError, match="mode 1; only triangles"):
        read_gltf(write(1))


def test_a_folder_of_one_character_file_names_it_fbx_and_blend_after_the_files_blendforge_reads(tmp_path):
    """``folder_file``: one .glb/.gltf/.vrm/.npz, else one .fbx/.blend (case aside); the batch finds the same."""
    from framework.batch import find_characters
    from framework.io.character_io import folder_file

    def folder(name, *files):
        d = tmp_path / "chars" / name
        d.mkdir(parents=True)
        for f in files:
            (d / f).write_bytes(b"x")
        return d

    assert folder_file(folder("fbx", "Hero.FBX", "notes.txt")).name == "Hero.FBX"
    assert folder_file(folder("exported", "hero.blend", "hero.glb", "hero.blend1")).name == "hero.glb"
    assert folder_file(folder("two_fbx", "a.fbx", "b.fbx")) is None
    assert folder_file(folder("two_glb", "a.glb", "b.vrm", "a.blend")) is None    # no guess between GLBs
    assert folder_file(folder("none", "readme.md", ".hidden.glb")) is None
    (tmp_path / "chars" / "loose.blend").write_bytes(b"x")
    assert [p.name for p in find_characters(tmp_path / "chars")] == ["exported", "fbx", "loose.blend"]


def test_vrm_expressions_bind_a_shape_on_every_mesh_it_moves():
    """A shape written to the face and to the teeth: its VRM 0.x clip binds both meshes; a VRM 1.0
    expression binds every node that shows each mesh; a plain glTF gets none."""
    import pygltflib as g

    from framework.io.gltf import add_vrm_expressions

    placed = {0: {"jawOpen": 5, "eyeBlinkLeft": 6}, 2: {"jawOpen": 3}}
    v0 = g.GLTF2(extensions={"VRM": {"specVersion": "0.0"}})
    assert add_vrm_expressions(v0, placed) == ["EyeBlinkLeft", "JawOpen"]        # in ARKit's order
    groups = {gr["name"]: gr for gr in v0.extensions["VRM"]["blendShapeMaster"]["blendShapeGroups"]}
    assert groups["JawOpen"]["binds"] == [{"mesh": 0, "index": 5, "weight": 100}, {"mesh": 2, "index": 3, "weight": 100}]
    assert groups["EyeBlinkLeft"]["binds"] == [{"mesh": 0, "index": 6, "weight": 100}]
    v1 = g.GLTF2(nodes=[g.Node(mesh=0), g.Node(mesh=2), g.Node(mesh=2), g.Node()],
                 extensions={"VRMC_vrm": {"specVersion": "1.0", "expressions": {"preset": {"eyeblinkleft": {}}}}})
    assert add_vrm_expressions(v1, placed) == ["JawOpen"]                          # the file's own kept
    binds = v1.extensions["VRMC_vrm"]["expressions"]["custom"]["JawOpen"]["morphTargetBinds"]
    assert binds == [{"node": 0, "index": 5, "weight": 1.0}, {"node": 1, "index": 3, "weight": 1.0},
                     {"node": 2, "index": 3, "weight": 1.0}]
    still = g.GLTF2(extensions={"VRM": {}})                   # written, moving no mesh: a clip binding nothing
    assert add_vrm_expressions(still, {}, ["cheekPuff"]) == ["CheekPuff"]
    assert still.extensions["VRM"]["blendShapeMaster"]["blendShapeGroups"][0]["binds"] == []
    plain = g.GLTF2()
    assert add_vrm_expressions(plain, placed) == [] and not plain.extensions
