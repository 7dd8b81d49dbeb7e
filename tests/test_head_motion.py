"""An animation's head motion (framework.head_motion): taken out of the frames, expression kept."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from framework.benchmark import run_scored, with_performance
from framework.errors import InputError
from framework.head_motion import for_run, head_motion, rigid_to


def _performance(t, truth, n: int = 40, seed: int = 0) -> np.ndarray:
    """n frames of the target mixing two or three of its true shapes (no head motion)."""
    rng = np.random.default_rng(seed)
    names = sorted(truth)
    D = np.stack([truth[k] - t.neutral for k in names])
    W = np.zeros((n, len(D)))
    for f in range(n):
        W[f, rng.choice(len(D), 3, replace=False)] = rng.uniform(0.2, 1.0, 3)
    return (t.neutral[None] + np.einsum("fk,kvc->fvc", W, D)).astype(np.float32)


def _moved(frames, neutral, degrees, shift, seed: int = 1):
    """The frames turned (up to ``degrees`` about each axis) and shifted (``shift`` of the
    diagonal) about the head's base, frame by frame; the first frame is left where it is."""
    rng = np.random.default_rng(seed)
    diag = float(np.linalg.norm(neutral.max(0) - neutral.min(0)))
    pivot = np.array([neutral[:, 0].mean(), neutral[:, 1].min(), neutral[:, 2].mean()])
    R = Rotation.from_euler("xyz", rng.uniform(-degrees, degrees, (len(frames), 3)), degrees=True).as_matrix()
    t = rng.uniform(-shift, shift, (len(frames), 3)) * diag
    R[0], t[0] = np.eye(3), 0.0
    return (np.einsum("fab,fvb->fva", R, frames.astype(np.float64) - pivot) + pivot + t[:, None]).astype(np.float32), R


def test_rigid_to_is_the_exact_kabsch_fit():
    """A known rotation and shift of random points comes back to 1e-12; a reflection is never
    taken for a rotation."""
    rng = np.random.default_rng(0)
    Y = rng.normal(size=(50, 3))
    Rt = Rotation.random(4, random_state=1).as_matrix()
    X = np.einsum("fba,sb->fsa", Rt, Y - 0.3)                             # X = Rt^T (Y - 0.3)
    R, t = rigid_to(X, Y, np.ones((4, 50)))
    np.testing.assert_allclose(np.einsum("fab,fsb->fsa", R, X) + t[:, None], np.broadcast_to(Y, X.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    R2, _ = rigid_to(-X, Y, np.ones((4, 50)))                             # a mirror image: still a rotation
    np.testing.assert_allclose(np.linalg.det(R2), 1.0)


def test_head_motion_comes_out_and_the_expression_stays(demo):
    """Frames of the demo target's expressions, turned up to 6 degrees about each axis and shifted by
    up to 2% of its size, come back to the frames as made to 1e-4 of its size (the face moving much
    of the mesh in every frame); the report gives the largest turn; the frame that was not moved
    is left as it was, bit for bit."""
    _, t, truth = demo
    frames = _performance(t, truth)
    moved, R = _moved(frames, t.neutral, 6.0, 0.02)
    said = []
    back, rep = for_run({}, t.replace(animation=moved), say=said.append)
    diag = float(np.linalg.norm(t.neutral.max(0) - t.neutral.min(0)))
    assert np.abs(back.animation - frames).max() < 1e-4 * diag
    np.testing.assert_array_equal(back.animation[0], moved[0])
    turn = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert rep["max_degrees"] == pytest.approx(turn.max(), abs=0.05)
    assert rep["frames_moved"] == len(frames) - 1 and rep["frames"] == len(frames)
    assert "moves the whole head in 39 of 40 frames" in said[0] and "head_motion=keep" in said[0]


def test_an_animation_without_head_motion_is_left_as_it_is(demo):
    """Expressions alone, however big (the frames above, and every shape at weight 1 at once),
    are no head motion: the character comes back as it was, nothing said; so does keep, and a
    word the setting does not take is an input error naming the ones it does."""
    _, t, truth = demo
    frames = _performance(t, truth)
    every = (t.neutral + sum(truth[k] - t.neutral for k in truth))[None].astype(np.float32)
    for anim in (frames, every):
        ch = t.replace(animation=anim)
        said = []
        back, rep = for_run({}, ch, say=said.append)
        assert back is ch and rep is None and not said
    moved, _ = _moved(frames, t.neutral, 6.0, 0.02)
    ch = t.replace(animation=moved)
    assert for_run({"head_motion": "keep"}, ch)[0] is ch
    with pytest.raises(InputError, match="auto.*keep"):
        for_run({"head_motion": "stabilize"}, ch)


def test_the_trimmed_fit_ignores_the_moving_face(demo):
    """head_motion's trimmed fit on frames that open the jaw wide and smile (most of the face
    moving) finds the turn that was applied, where a plain fit on every vertex is pulled off it."""
    _, t, truth = demo
    big = (t.neutral + 1.5 * (truth["jawOpen"] - t.neutral) + (truth["mouthSmileLeft"] - t.neutral)
           + (truth["mouthSmileRight"] - t.neutral))[None].repeat(3, 0).astype(np.float32)
    moved, Rt = _moved(big, t.neutral, 8.0, 0.0, seed=4)
    R, _ = head_motion(t.neutral, moved)
    plain, _ = rigid_to(moved.astype(np.float64), t.neutral.astype(np.float64), np.ones(moved.shape[:2]))
    err = lambda R: np.degrees(np.arccos(np.clip((np.trace(np.einsum("fab,fbc->fac", R, Rt), axis1=1, axis2=2) - 1) / 2, -1, 1)))  # noqa: E731
    assert err(R).max() < 0.05, err(R)
    assert err(plain).max() > 2 * err(R).max()


def test_the_cli_takes_a_performances_head_motion_out(demo_vroid_case, tmp_path):
    """run.py on a target whose performance nods and sways says so, writes metrics.json's
    head_motion, and scores as the same performance without the motion (to 0.002 per shape);
    head_motion=keep scores worse."""
    case, frames, moved = demo_vroid_case
    scores = {}
    for name, anim, extra in (("still", frames, []), ("moved", moved, []), ("kept", moved, ["head_motion=keep"])):
        tgt = with_performance(case, tmp_path / name, anim)         # the case's target given only anim
        m, p = run_scored(case, tgt, tmp_path / f"run_{name}", "backend=rig_regions", *extra)
        assert p.returncode == 0 and m is not None, p.stderr[-2000:]
        scores[name] = m["summary"]["all"]["rel_mean"]
        assert ("moves the whole head" in p.stdout) == (name == "moved")
        assert ("head_motion" in m) == (name == "moved")
    assert scores["moved"] == pytest.approx(scores["still"], abs=0.002), scores
    assert scores["kept"] > scores["still"] + 0.05, scores


@pytest.fixture(scope="module")
def demo_vroid_case(demo, demo_vroid_performance):
    """The demo VRoid performance's case (conftest): its frames as made and turned (up to 5
    degrees) and shifted (1%) frame by frame."""
    case, frames = demo_vroid_performance
    moved, _ = _moved(frames, demo[1].neutral, 5.0, 0.01)
    return case, frames, moved


def test_a_performance_script_refuses_a_case_without_a_rig(demo_vroid_case, capsys):
    """examples/head_motion.py's and smooth_performances.py's command line
    (framework.benchmark.performance_args): a case whose target has no rig to make performances
    of is a usage error, one line and exit status 2."""
    from framework.benchmark import performance_args

    case, _, _ = demo_vroid_case
    with pytest.raises(SystemExit) as e:
        performance_args("a script", ["rig_regions"], "out", ["--case", str(case)])
    assert e.value.code == 2 and "has no rig/ to make a performance of" in capsys.readouterr().err
