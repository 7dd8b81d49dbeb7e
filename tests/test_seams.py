"""Coincident copies along seams (as glTF exports split vertices) welded for the work (framework.seams)."""
import json

import numpy as np

from framework import seams
from framework.io import load_character, read_obj, save_character_folder, write_obj
from test_pipeline import run_cli


def split_along_cuts(ch, truth=None):
    """``ch`` with its surface cut into four pieces (left/right of the middle, above/below the
    eyes): every vertex a piece shares with an earlier one gets a copy of its own, appended, as
    an exporter does at a UV seam. Returns (split character, truth on it, original vertex of each)."""
    V, P = ch.neutral, ch.polygons
    cent = np.array([V[p[p >= 0]].mean(0) for p in P])
    piece = (cent[:, 0] > np.median(V[:, 0])).astype(int) + 2 * (cent[:, 1] > np.percentile(V[:, 1], 60)).astype(int)
    owner, copies, extra = {}, {}, []
    Q = P.copy()
    for f, p in enumerate(P):
        for k, i in enumerate(p):
            if i < 0 or owner.setdefault(int(i), piece[f]) == piece[f]:
                continue
            if (int(i), piece[f]) not in copies:
                copies[(int(i), piece[f])] = len(V) + len(extra)
                extra.append(int(i))
            Q[f, k] = copies[(int(i), piece[f])]
    idx = np.concatenate([np.arange(len(V)), extra]).astype(np.int64)
    out = ch.replace(neutral=ch.neutral[idx], polygons=Q, rig={k: x[idx] for k, x in ch.rig.items()},
                     blendshapes={k: x[idx] for k, x in ch.blendshapes.items()},
                     animation=None if ch.animation is None else ch.animation[:, idx])
    return out, {k: x[idx] for k, x in (truth or {}).items()}, idx


def test_copies_are_found_welded_and_given_back(demo):
    """The copies of a cut demo target are found, exactly; welding gives back the uncut mesh (same
    vertices, same triangles); a shape on the welded vertices comes back with each copy its
    vertex's; copies that part in a shape (lips touching at rest) stay apart, and so do a bare
    head's copies at its openings; an uncut mesh is left as it is."""
    _, t, gt = demo
    cut, _, idx = split_along_cuts(t)
    assert cut.n_vertices > t.n_vertices + 50
    welded, w = seams.weld(cut)
    assert w.copies == cut.n_vertices - t.n_vertices
    np.testing.assert_array_equal(w.first, np.arange(t.n_vertices))          # the uncut vertices, in order
    np.testing.assert_array_equal(w.index, idx)
    np.testing.assert_array_equal(welded.neutral, t.neutral)
    np.testing.assert_array_equal(welded.polygons, t.polygons)
    np.testing.assert_array_equal(welded.landmarks, t.landmarks)
    assert sorted(welded.rig) == sorted(t.rig)
    back = seams.unweld({"jawOpen": gt["jawOpen"]}, w)["jawOpen"]
    np.testing.assert_array_equal(back, gt["jawOpen"][idx])
    # one pair of copies moved apart in one rig shape: that pair is not welded, the others are
    name = next(iter(cut.rig))
    moved = dict(cut.rig)
    moved[name] = moved[name].copy()
    moved[name][t.n_vertices] += 0.01 * t.diagonal
    w2 = seams.find_weld(cut.replace(rig=moved))
    assert w2.copies == w.copies - 1 and w2.index[t.n_vertices] != w2.index[idx[t.n_vertices]]
    assert seams.find_weld(t) is None and seams.weld(t)[0] is t
    # a bare head (no shape says which copies move together): the copies on the lips' and lids'
    # lines of its landmarks stay apart (a closed mouth may be two touching surfaces), the rest weld
    wb = seams.find_weld(cut.replace(rig={}))
    copy_ids = np.arange(t.n_vertices, cut.n_vertices)
    apart = wb.index[copy_ids] != wb.index[idx[copy_ids]]
    near = seams.near_openings(cut.neutral[copy_ids], cut.neutral, cut.landmarks)
    assert 0 < apart.sum() < len(copy_ids) / 4
    np.testing.assert_array_equal(apart, near)
    assert wb.kept_apart >= apart.sum() and w.kept_apart == 0


def test_a_target_cut_along_seams_gets_the_uncut_targets_shapes_from_the_command_line(tmp_path, demo):
    """The demo target cut into four pieces (its copies appended) as a folder: the run says it
    welds them; its shapes are the uncut run's, every copy its vertex's (to 1e-5 of the motion),
    so the scores match. Without the weld the pieces were registered and solved apart:
    deformation transfer 0.513 per-shape mean, cosine 0.718 (welded 0.275 / 0.973, uncut 0.274 /
    0.973)."""
    s, t, gt = demo
    cut, cut_truth, idx = split_along_cuts(t, gt)
    runs = {}
    for name, ch, truth in (("uncut", t, gt), ("cut", cut, cut_truth)):
        save_character_folder(ch, tmp_path / name / "target")
        (tmp_path / name / "truth").mkdir()
        for n, x in truth.items():
            write_obj(tmp_path / name / "truth" / f"{n}.obj", x, ch.polygons)
        out = tmp_path / name / "out"
        p = run_cli(f"target.path={tmp_path / name / 'target'}", f"target.groundtruth={tmp_path / name / 'truth'}",
                    f"output_dir={out}", "backend=deformation_transfer", "tracking=none")
        runs[name] = (p.stdout, out, json.loads((out / "metrics.json").read_text()))
    (log, out, m), (log0, out0, m0) = runs["cut"], runs["uncut"]
    assert f"{cut.n_vertices - t.n_vertices} vertices are coincident copies (seams) of others, welded" in log
    assert "coincident copies" not in log0
    for n in ("jawOpen", "eyeBlinkLeft", "mouthSmileRight"):
        a = read_obj(out / "blendshapes" / f"{n}.obj", vertices_only=True).vertices
        b = read_obj(out0 / "blendshapes" / f"{n}.obj", vertices_only=True).vertices
        assert a.shape == (cut.n_vertices, 3)
        np.testing.assert_allclose(a, b[idx], atol=1e-5 * np.abs(b - t.neutral).max())
    assert abs(m["summary"]["all"]["cos_mean"] - m0["summary"]["all"]["cos_mean"]) < 2e-3
    assert abs(m["summary"]["all"]["rel_mean"] - m0["summary"]["all"]["rel_mean"]) < 0.01


def test_a_cut_glb_head_is_written_back_with_its_copies(tmp_path, demo):
    """The cut demo target as a GLB (its rig as morph targets, landmarks beside it), as a VRoid or
    Ready Player Me export comes: the written GLB has the cut mesh's vertices, in order, each copy
    moving as its vertex, and its shapes are the folder run's."""
    from framework.io.gltf import write_glb

    _, t, _ = demo
    cut, _, idx = split_along_cuts(t)
    folder = tmp_path / "avatar"
    folder.mkdir()
    write_glb(folder / "avatar.glb", cut.neutral, cut.triangles, name="Head",
              targets={k: x - cut.neutral for k, x in cut.rig.items()})
    (folder / "landmarks.json").write_text(json.dumps({"scheme": "multipie68", "vertices": cut.landmarks.tolist()}))
    out = tmp_path / "out"
    p = run_cli(f"target.path={folder / 'avatar.glb'}", f"output_dir={out}", "backend=deformation_transfer",
                "tracking=none")
    assert "vertices are coincident copies (seams) of others, welded" in p.stdout
    glb = load_character(out / "avatar.glb")
    np.testing.assert_allclose(glb.neutral, cut.neutral, atol=1e-6)
    first = np.unique(idx, return_index=True)[1]
    for n in ("jawOpen", "eyeBlinkLeft"):
        d = glb.blendshapes[n] - glb.neutral
        assert np.abs(d).max() > 1e-3 * t.diagonal
        np.testing.assert_allclose(d, d[first][idx], atol=1e-6 * t.diagonal)
        obj = read_obj(out / "blendshapes" / f"{n}.obj", vertices_only=True).vertices
        np.testing.assert_allclose(obj, glb.blendshapes[n], atol=1e-5 * t.diagonal)


def test_a_cut_turned_avatar_without_landmarks_gets_the_uncut_avatars_shapes(tmp_path, demo):
    """All at once, as a VRoid export comes: the cut demo target as the face mesh of a GLB facing
    -Z with eyes, teeth, lashes and hair, no landmarks.json. The detector sees the welded face (a
    cut one shades each piece on its own and its landmarks moved), the head is turned, welded,
    its parts moved: every shape of the head and of its parts is the uncut avatar's, each copy
    its vertex's (the teeth's jaw fit counts each place of the chin once)."""
    from framework import orientation as O
    from framework.io.gltf import write_glb
    from test_parts import head_parts

    _, t, _ = demo
    cut, _, idx = split_along_cuts(t)
    R = np.array([[-1.0, 0, 0], [0, 1, 0], [0, 0, -1]])
    extra = head_parts(t)
    runs = {}
    for name, ch in (("cut", cut), ("uncut", t)):
        folder = tmp_path / name
        folder.mkdir()
        write_glb(folder / "avatar.glb", O.turn_points(ch.neutral, R), ch.triangles, name="Face",
                  targets={k: O.turn_points(x, R) - O.turn_points(ch.neutral, R) for k, x in ch.rig.items()},
                  meshes=[(n, O.turn_points(V, R), F, {}) for n, V, F in extra])
        p = run_cli(f"target.path={folder / 'avatar.glb'}", f"output_dir={folder / 'out'}",
                    "backend=deformation_transfer", "tracking=none")
        assert "faces -Z with Y up" in p.stdout and "detecting its 68 landmarks" in p.stdout
        runs[name] = load_character(folder / "out" / "avatar.glb")
    a, b = runs["cut"], runs["uncut"]
    scale = max(float(np.abs(x - b.neutral).max()) for x in b.blendshapes.values())
    for n in ("jawOpen", "eyeBlinkLeft", "eyeLookInLeft"):
        np.testing.assert_allclose(a.blendshapes[n], b.blendshapes[n][idx], atol=1e-5 * scale)
    assert [m.name for m in a.meshes] == [m.name for m in b.meshes] and len(a.meshes) == 6
    for ma, mb in zip(a.meshes, b.meshes):
        assert sorted(ma.blendshapes) == sorted(mb.blendshapes)
        for n in ma.blendshapes:
            np.testing.assert_allclose(ma.blendshapes[n], mb.blendshapes[n], atol=1e-5 * scale)
