"""How far an expression moves (framework.reach): a face's width unit, and a performance's broken frames left out."""
import numpy as np
import pytest

from framework.benchmark import run_scored, with_performance
from framework.errors import InputError
from framework.reach import MOST, REACH, face_unit, for_run, reach_of


def test_the_face_unit_is_the_eye_corners_distance_else_half_the_width():
    V = np.zeros((5, 3))
    V[1], V[2], V[4] = (3.0, 4.0, 0.0), (-1.0, 0.0, 0.0), (5.0, 0.0, 0.0)
    lmk = -np.ones(68, int)
    assert face_unit(V, None) == pytest.approx(3.0)              # x from -1 to 5
    assert face_unit(V, lmk) == pytest.approx(3.0)               # corners unknown
    lmk[36], lmk[45] = 0, 1
    assert face_unit(V, lmk) == pytest.approx(5.0)


def test_reach_of_is_each_frames_largest_vertex_motion_in_face_units():
    N = np.zeros((4, 3))
    F = np.zeros((300, 4, 3))
    F[7, 2] = (0.0, 3.0, 4.0)
    F[299, 0, 0] = -1.0
    r = reach_of(N, F, 2.0, chunk=128)
    assert r.shape == (300,) and r[7] == pytest.approx(2.5) and r[299] == pytest.approx(0.5)
    assert np.count_nonzero(r) == 2


def _glitched(t, frames):
    """The frames with frame 3 at the origin (a vertex cache's broken frame) and one vertex of
    frame 10 thrown 50 head sizes away."""
    F = frames.copy()
    F[3] = 0.0
    F[10, 100] += 50.0 * t.diagonal
    return F


def test_broken_frames_are_left_out_and_the_others_kept_as_they_are(demo, demo_vroid_performance):
    _, t, _ = demo
    _, frames = demo_vroid_performance
    assert reach_of(t.neutral, frames, face_unit(t.neutral, t.landmarks)).max() < REACH  # the rig's own
    said = []
    ch, rep = for_run({}, t.replace(animation=_glitched(t, frames)), say=said.append)
    assert rep["left_out"] == [3, 10] and rep["frames"] == 120 and rep["max_reach"] > 50
    np.testing.assert_array_equal(ch.animation, np.delete(frames, [3, 10], axis=0))
    assert len(said) == 1 and "2 of its animation's 120 frames (frame 3, 10)" in said[0]
    # a clean performance, and glitches=keep, leave the frames as they are
    same, none = for_run({}, t.replace(animation=frames), say=said.append)
    assert none is None and (same.animation is frames or np.array_equal(same.animation, frames))
    kept, none = for_run({"glitches": "keep"}, t.replace(animation=_glitched(t, frames)), say=said.append)
    assert none is None and len(kept.animation) == 120 and len(said) == 1


def test_many_frames_beyond_the_reach_are_no_glitches_and_are_kept(demo, demo_vroid_performance):
    """More than MOST of the frames that far are motion this tool does not read (another unit, a
    body that moves): all are kept, and the run asks whether the animation is this mesh's."""
    _, t, _ = demo
    _, frames = demo_vroid_performance
    F = frames.copy()
    n = int(MOST * len(F)) + 1
    F[:n] *= 100.0                                              # centimetres on a head in metres
    said = []
    ch, rep = for_run({}, t.replace(animation=F), say=said.append)
    assert rep["beyond_reach"] == n and rep["left_out"] == [] and len(ch.animation) == 120
    assert "too many to be broken frames, so all are kept" in said[0]


def test_a_bad_glitches_setting_is_refused(demo):
    with pytest.raises(InputError, match="'drop' or 'keep'"):
        for_run({"glitches": "skip"}, demo[1])


def test_the_cli_leaves_a_performances_broken_frames_out(demo_vroid_performance, tmp_path):
    """run.py on a target whose performance has two broken frames says so, writes metrics.json's
    glitches, and scores as the performance without them (to 0.002 per shape); with glitches=keep
    the backend reads them (rig_regions takes them as frames out of scale)."""
    case, frames = demo_vroid_performance
    from framework.io import load_character

    t = load_character(case / "target")
    scores = {}
    for name, anim, extra in (("clean", frames, []), ("broken", _glitched(t, frames), []),
                              ("kept", _glitched(t, frames), ["glitches=keep"])):
        tgt = with_performance(case, tmp_path / name, anim)
        m, p = run_scored(case, tgt, tmp_path / f"run_{name}", "backend=rig_regions", *extra)
        assert p.returncode == 0 and m is not None, p.stderr[-2000:]
        scores[name], rep = m["summary"]["all"]["rel_mean"], m["report"]
        assert ("broken frames, left out of the work" in p.stdout) == (name == "broken")
        assert ("glitches" in m) == (name == "broken")
        assert rep.get("rig/out_of_scale") == (["frame 3", "frame 10"] if name == "kept" else None), rep
    assert scores["broken"] == pytest.approx(scores["clean"], abs=0.002), scores


def test_odd_inputs_writes_the_variants_it_says(demo, tmp_path):
    """examples/odd_inputs.py's targets: the largest controller scaled 3, 10 and 100 x (the others
    as they are), a 1,200-frame performance with frame 5 at the origin or one of its vertices
    thrown 100 head sizes along each axis, and 120 dense frames; each broken performance also with
    glitches=keep."""
    from framework.benchmark import write_case
    from framework.io import load_character
    from framework.rigs import realistic_rig, style_shapes
    from test_rig_regions import _example

    s, t, gt = demo
    styled = style_shapes(t.neutral, gt, seed=3)
    rigged, _ = realistic_rig(t, styled, "vroid", seed=0, jitter=0.0)
    case = write_case(tmp_path / "case", s, rigged.replace(animation=None), styled, {})
    tgt = load_character(case / "target")
    rows = list(_example("odd_inputs").variants(case, tmp_path / "odd", tgt))
    labels = [r[0] for r in rows]
    assert len(rows) == 11 and labels[0] == "rig as made" and rows[0][2] == case / "target"
    big = labels[1].split(" x ")[0]
    D = {k: v - tgt.neutral for k, v in tgt.rig.items()}
    assert big == max(D, key=lambda k: np.linalg.norm(D[k], axis=1).max())
    for (label, c, tdir, extra), f in zip(rows[1:4], (3, 10, 100)):
        x = load_character(tdir)
        np.testing.assert_allclose(x.rig[big] - x.neutral, f * D[big], atol=1e-4 * f)
        other = next(k for k in D if k != big)
        np.testing.assert_allclose(x.rig[other], tgt.rig[other], atol=1e-6)
    perf = {label: load_character(tdir) for label, _, tdir, extra in rows[4:9] if not extra}
    clean, origin, thrown = (perf[k].animation for k in perf)
    assert clean.shape[0] == 1200 and not perf[next(iter(perf))].rig
    assert np.all(origin[5] == 0) and np.array_equal(np.delete(origin, 5, 0), np.delete(clean, 5, 0))
    moved = np.abs(thrown[5] - clean[5])
    assert np.count_nonzero(moved.max(1)) == 1
    np.testing.assert_allclose(moved.max(0), 100 * tgt.diagonal, rtol=1e-4)      # each axis
    assert [r[3] for r in rows[4:9]] == [[], [], ["glitches=keep"], [], ["glitches=keep"]]
    dense = load_character(rows[9][2]).animation
    assert dense.shape[0] == 120 and rows[10][3] == ["backend.recover_controllers=false"]
