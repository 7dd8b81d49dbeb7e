"""The wrap's filled rims, and backend hybrid: wrap and deformation transfer mixed as the rig says."""
import numpy as np
import pytest

from framework.evaluation import evaluate
from framework.geometry.registration import harmonic_fill
from framework.registry import create, load_plugins
from plugins.backends.hybrid import explained_share

load_plugins()


def grid(n=9):
    """A flat n x n grid, triangulated with one diagonal direction (every inner vertex has six
    neighbours in opposite pairs, so linear functions are harmonic under the uniform Laplacian)."""
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    T = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            T += [(a, b, d), (a, d, c)]
    return V, np.array(T)


def test_harmonic_fill_reproduces_a_linear_field_and_keeps_the_known_values():
    V, T = grid()
    f = np.stack([2 * V[:, 0] - V[:, 1] + 1, 0.5 * V[:, 1], -V[:, 0]], 1)       # (V, 3) linear
    known = np.ones(len(V), bool)
    known[[20, 21, 30, 40, 41, 50]] = False                                     # inner vertices
    vals = f.copy()
    vals[~known] = 99.0
    out = harmonic_fill(vals[None], known, T)[0]
    np.testing.assert_allclose(out, f, atol=1e-6)
    np.testing.assert_array_equal(out[known], vals[known])
    # a batch of fields at once, each filled on its own
    both = harmonic_fill(np.stack([vals, 2 * vals]), known, T)
    np.testing.assert_allclose(both[1][~known], 2 * f[~known], atol=1e-6)


def test_harmonic_fill_gives_zero_to_an_island_without_known_vertices():
    V, T = grid(4)
    T2 = np.vstack([T, np.array([[16, 17, 18]])])        # a separate triangle, nothing known on it
    vals = np.ones((19, 2))
    known = np.ones(19, bool)
    known[16:] = False
    out = harmonic_fill(vals, known, T2)
    np.testing.assert_allclose(out[16:], 0.0, atol=1e-6)
    np.testing.assert_allclose(out[:16], 1.0)


def test_explained_share_of_mixes_and_of_what_no_mix_makes():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(5, 40, 3))
    atoms = np.stack([0.3 * S[0] + 0.7 * S[2],     # a non-negative mix: all of it
                      -S[1],                      # the opposite of a shape: (almost) none of it
                      np.zeros((40, 3))])          # nothing to explain: 0
    e = explained_share(S, atoms)
    assert e[0] == pytest.approx(1.0, abs=1e-8)
    assert e[1] < 0.1
    assert e[2] == 0.0
    np.testing.assert_allclose(explained_share(np.zeros((3, 40, 3)), atoms[:2]), 0.0, atol=1e-12)  # nothing moves
    # the Gram-matrix NNLS agrees with a direct one
    from scipy.optimize import nnls

    b = rng.normal(size=120)
    A = S.reshape(5, -1).T
    c = nnls(A, b)[0]
    direct = 1 - ((A @ c - b) ** 2).sum() / (b @ b)
    assert explained_share(S, b.reshape(1, 40, 3))[0] == pytest.approx(direct, abs=1e-8)


def test_wrap_moves_the_rims_a_back_facing_map_left_still(demo):
    """A lid rim curling into the eye socket finds its closest registered point facing away;
    such vertices used to stay still (every blink stayed open at the rim). Now they move with
    their neighbours, and the demo's shapes get closer to its truth."""
    s, t, gt = demo
    still = create("backend", "wrap", fill_distance=0.0)
    filled = create("backend", "wrap")
    a, b = still.transfer(s, t), filled.transfer(s, t)
    assert still.report_["wrap/filled_vertices"] == 0
    assert filled.report_["wrap/filled_vertices"] > 0
    ea = evaluate(a, gt, t)["summary"]["all"]["rel_mean"]
    eb = evaluate(b, gt, t)["summary"]["all"]["rel_mean"]
    assert eb < 0.9 * ea, (ea, eb)


@pytest.fixture(scope="module")
def demo_members(demo):
    s, t, _ = demo
    names = list(s.blendshapes)
    w = create("backend", "wrap").transfer(s, t)
    d = create("backend", "deformation_transfer").transfer(s, t)
    return names, w, d


def _rig_of(target, shapes, names, seed=0):
    """12 controllers, each a non-negative mix of 2-3 of ``shapes`` (offsets from the neutral)."""
    rng = np.random.default_rng(seed)
    N = target.neutral.astype(np.float64)
    rig = {}
    for k in range(12):
        pick = rng.choice(len(names), size=rng.integers(2, 4), replace=False)
        rig[f"c{k}"] = (N + sum(rng.uniform(0.3, 1.0) * (shapes[names[i]] - N) for i in pick)).astype(np.float32)
    return target.replace(rig=rig, animation=None, blendshapes={})


@pytest.mark.parametrize("made_from, share", [("wrap", 1.0), ("deformation_transfer", 0.0)])
def test_hybrid_takes_the_transfer_the_rig_is_made_of(demo, demo_members, made_from, share):
    s, t, _ = demo
    names, w, d = demo_members
    target = _rig_of(t, w if made_from == "wrap" else d, names)
    be = create("backend", "hybrid")
    out = be.transfer(s, target)
    assert be.report_["hybrid/wrap_share"] == share
    ex = be.report_["hybrid/explained"]
    assert ex["1" if share else "0"] == pytest.approx(1.0, abs=1e-6)
    assert max(ex.values()) == ex["1" if share else "0"]
    N = t.neutral
    for n in names[:5]:   # the chosen mix of the two members, nothing else
        np.testing.assert_allclose(out[n] - N, share * (w[n] - N) + (1 - share) * (d[n] - N), atol=2e-4)


def test_hybrid_without_evidence_takes_its_default_share_and_checks_its_arguments(demo, demo_members):
    s, t, _ = demo
    names, w, d = demo_members
    bare = t.replace(rig={}, animation=None, blendshapes={})
    be = create("backend", "hybrid", default_share=0.25)
    out = be.transfer(s, bare)
    assert be.report_["hybrid/wrap_share"] == 0.25
    assert "none" in be.report_["hybrid/evidence"]
    n = names[0]
    np.testing.assert_allclose(out[n] - t.neutral, 0.25 * (w[n] - t.neutral) + 0.75 * (d[n] - t.neutral), atol=2e-4)
    with pytest.raises(ValueError, match="shares"):
        create("backend", "hybrid", shares=[0.5, 1.5])
    with pytest.raises(ValueError, match="default_share"):
        create("backend", "hybrid", default_share=-0.1)
