"""The target's own rig used where it holds (backend rig_regions) and the realistic benchmark rigs."""
import re

import numpy as np
import pytest

from conftest import REPO, SHARED, needs_shared
from framework.evaluation import evaluate
from framework.registry import create, load_plugins
from framework.rigs import FANGS, RIG_RECIPES, realistic_rig, style_shapes, with_fangs
from framework.synth import arkit_weights
from plugins.backends.rig_regions import (ALONE_AT_LEAST, REACH, SHARE_FROM, STYLE_FROM, alone_at, half_weights,
                                          limit_change, style_map, mid_plane, mirror_name, nonneg_fit,
                                          not_expressions, signed_fit, sparse_gram_fit, sparse_nonneg_fit,
                                          unmix_rig)

load_plugins()


def test_half_weights_split_smoothly_across_the_mid_plane():
    x = np.linspace(-1, 1, 201)
    h = half_weights(x, 0.0, 0.2)
    assert h[100] == pytest.approx(0.5)
    assert np.all(np.diff(h) >= 0)
    assert h[0] < 1e-3 and h[-1] > 1 - 1e-3
    np.testing.assert_allclose(h + half_weights(-x, 0.0, 0.2), 1.0, atol=1e-12)  # mirror symmetric


def test_sparse_fit_recovers_a_two_column_mix_and_nnls_stays_nonnegative():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(300, 12))
    b = 0.7 * A[:, 3] + 1.4 * A[:, 8]
    c = sparse_nonneg_fit(A, b, max_atoms=2)
    assert np.count_nonzero(c) == 2
    np.testing.assert_allclose(c[[3, 8]], [0.7, 1.4], atol=1e-8)
    c2 = nonneg_fit(A, -A[:, 0])  # the opposite of a column: no non-negative mix makes it
    assert np.all(c2 >= 0)


def test_the_signed_fit_takes_the_jaw_out_of_a_viseme_which_no_nonnegative_mix_can():
    """Visemes that all open the jaw: the lips' stretch alone is "ss" less some of "aa" (and "ou"
    adds a little jaw too). The signed fit makes it exactly; the best non-negative mix leaves a
    quarter of it. Its pull (each column's own) goes to its start: a large one keeps the start,
    none forgets it; it keeps two nearly equal columns from cancelling at large weights, and a
    column 100 x bigger takes 1/100 of the weight."""
    rng = np.random.default_rng(0)
    jaw, stretch, pucker = rng.normal(size=(3, 300))
    rig = np.stack([0.65 * jaw + 0.3 * stretch, 0.3 * jaw + 0.4 * stretch, 0.8 * pucker + 0.1 * jaw]).T
    c = signed_fit(rig, stretch, ridge=0.0)
    np.testing.assert_allclose(rig @ c, stretch, atol=1e-9)
    assert c[0] < 0 < c[1]
    nn = nonneg_fit(rig, stretch)
    assert (nn >= 0).all() and np.sum((rig @ nn - stretch) ** 2) > 0.2 * np.sum(stretch ** 2)
    assert np.sum((rig @ signed_fit(rig, stretch, ridge=1e-3) - stretch) ** 2) < 1e-3 * np.sum(stretch ** 2)
    np.testing.assert_allclose(signed_fit(rig, stretch, ridge=0.0, start=nn), c, atol=1e-9)
    np.testing.assert_allclose(signed_fit(rig, stretch, ridge=1e9, start=nn), nn, atol=1e-6)
    half = signed_fit(rig, stretch, ridge=1.0, start=nn)                  # between the two, closer to the fit
    assert np.sum((rig @ half - stretch) ** 2) < np.sum((rig @ nn - stretch) ** 2)
    big = rig * np.array([1.0, 100.0, 1.0])
    np.testing.assert_allclose(signed_fit(big, stretch, ridge=1e-3), signed_fit(rig, stretch, ridge=1e-3)
                               / np.array([1.0, 100.0, 1.0]), rtol=1e-9)
    twins, b = np.stack([jaw, jaw + 1e-3 * pucker]).T, jaw + 0.01 * pucker     # exactly -9 x one + 10 x the other
    np.testing.assert_allclose(signed_fit(twins, b, ridge=0.0), [-9.0, 10.0], rtol=1e-6)
    assert np.abs(signed_fit(twins, b, ridge=1e-3)).max() < 1.0
    assert signed_fit(np.zeros((5, 0)), np.ones(5)).shape == (0,)


def test_a_shapes_mix_of_the_rig_with_weights_of_either_sign_errs_less(demo_vroid, demo_vroid_result):
    """The demo's VRoid rig: the signed mix (the default: the two-controller non-negative fit's,
    moved with weights of either sign as far as that fits the transfer better) against the
    non-negative one, per-shape mean 0.1974 -> 0.1928 and cosine 0.9862 -> 0.9876 (measured);
    eyeSquintLeft "from Fcl_EYE_Angry + Fcl_EYE_Fun - Fcl_BRW_Angry (left half)". The rig is used
    for the same shapes (the share explained that gates the blend is the non-negative fit's)."""
    s, t, truth, _ = demo_vroid
    _, on, out = demo_vroid_result
    off = create("backend", "rig_regions", mix="nonneg")
    a, b = evaluate(out, truth, t)["summary"]["all"], evaluate(off.transfer(s, t), truth, t)["summary"]["all"]
    assert a["rel_mean"] < b["rel_mean"] - 0.003 and a["cos_mean"] > b["cos_mean"], (a, b)
    assert on.report_["rig/mix"] == "signed" and off.report_["rig/mix"] == "nonneg"
    for k in ("rig/shapes_from_rig", "rig/shapes_blended", "rig/shapes_geometric"):
        assert on.report_[k] == off.report_[k], k
    taken_out = [n for n, v in on.report_["sources"].items() if re.search(r" from \S+.* - \S", v)]
    assert taken_out and not any(" - " in v for v in off.report_["sources"].values())
    with pytest.raises(ValueError, match="backend.mix must be"):
        create("backend", "rig_regions", mix="positive")
    with pytest.raises(ValueError, match="backend.mix_ridge"):
        create("backend", "rig_regions", mix_ridge=-1.0)


def test_unmixing_recovers_shapes_from_a_rig_of_their_mixes():
    """Rig shapes R = W T; starting from T plus an error in its own region, unmixing moves
    the shapes towards T (the rig holds the truth)."""
    rng = np.random.default_rng(1)
    V = 60
    masks = np.zeros((4, V))
    for k in range(4):
        masks[k, 15 * k:15 * k + 15] = 1
    T = rng.normal(size=(4, V, 3)) * masks[..., None]
    W = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0.5, 0, 1, 0], [0, 0.3, 0, 1], [0, 0, 0.6, 0.6]], float)
    R = np.tensordot(W, T, 1)
    G = T + 0.3 * rng.normal(size=T.shape) * masks[..., None]
    out, Wfit = unmix_rig(G, R, masks, prior=1e-3, iterations=5)
    err = lambda X: np.linalg.norm(X - T) / np.linalg.norm(T)  # noqa: E731
    assert err(out) < 0.5 * err(G)
    assert Wfit.shape == (5, 4) and np.all(Wfit >= 0)


def test_the_style_map_learns_how_the_rig_moves_and_carries_it_to_a_shape_no_controller_uses():
    """Five bump shapes on a sheet; the target moves each of them with a sideways lift (motion
    along x also moves it 0.6 as far along y, fading from the middle: a smile that curls up). The
    rig is six non-negative mixes of four of the target's shapes. The map learned from the rig
    brings every transfer closer to the target's shape, the fifth that no controller uses too;
    a rig of the transfers' own mixes says there is no style and leaves them as they are."""
    from test_hybrid import grid

    V, tri = grid(24)
    V /= 23.0                                                                  # the unit square
    rng = np.random.default_rng(0)
    centres = np.array([[0.35, 0.4], [0.6, 0.45], [0.5, 0.65], [0.45, 0.3], [0.55, 0.5]])
    G = np.stack([np.exp(-((V[:, :2] - c) ** 2).sum(1) / (2 * 0.12 ** 2))[:, None] * rng.normal(size=3)
                  for c in centres])                                            # (5, V, 3) the transfers
    fade = np.exp(-((V[:, :2] - 0.5) ** 2).sum(1) / (2 * 0.3 ** 2))
    lift = fade[:, None, None] * np.array([[0, 0, 0], [0.6, 0, 0], [0, 0, 0.0]])[None]
    T = G + np.einsum("vab,kvb->kva", lift, G)                                 # the target's shapes
    W = np.array([[1, 0.5, 0, 0, 0], [0, 1, 0.3, 0, 0], [0.2, 0, 1, 0.6, 0], [0, 0, 0, 1, 0],
                  [0.4, 0.4, 0.4, 0.2, 0], [0, 0.7, 0, 0.5, 0]])                 # shape 4 in none
    out, L = style_map(G, np.tensordot(W, T, 1), tri)
    assert out.shape == G.shape and L.shape == (len(V), 3, 3)
    err = lambda X, k: np.linalg.norm(X[k] - T[k]) / np.linalg.norm(T[k])  # noqa: E731
    for k in range(5):   # measured 0.09 -> 0.03, 0.09 -> 0.05, 0.30 -> 0.17, 0.33 -> 0.16, 0.42 -> 0.26
        assert err(out, k) < 0.65 * err(G, k), (k, err(G, k), err(out, k))
    same, L0 = style_map(G, np.tensordot(W, G, 1), tri)
    assert np.abs(L0).max() < 1e-6 and np.allclose(same, G, atol=1e-9)


@pytest.fixture(scope="module")
def demo_vroid(demo):
    """The demo pair with the target's truth styled and a VRoid rig made from it (no jitter)."""
    s, t, gt = demo
    styled = style_shapes(t.neutral, gt, seed=3)
    rigged, key = realistic_rig(t, styled, "vroid", seed=0, jitter=0.0)
    return s, rigged.replace(animation=None), styled, key


def test_realistic_rig_controllers_are_their_recipes(demo_vroid):
    s, t, truth, key = demo_vroid
    assert set(t.rig) <= set(RIG_RECIPES["vroid"]) and len(t.rig) >= 30
    close = t.rig["Fcl_EYE_Close"] - t.neutral
    want = (truth["eyeBlinkLeft"] - t.neutral) + (truth["eyeBlinkRight"] - t.neutral)
    np.testing.assert_allclose(close, want, atol=1e-5)
    assert key["Fcl_MTH_A"] == pytest.approx({n: v for n, v in RIG_RECIPES["vroid"]["Fcl_MTH_A"].items()})
    names, W = arkit_weights(["Fcl_MTH_A"], np.array([[0.5]]), key)
    assert dict(zip(names, W[0])) == pytest.approx({"jawOpen": 0.35, "mouthLowerDownLeft": 0.15,
                                                     "mouthLowerDownRight": 0.15})


def test_style_keeps_blinks_and_curls_smiles_up(demo):
    _, t, gt = demo
    st = style_shapes(t.neutral, gt, seed=0)
    np.testing.assert_allclose(st["eyeBlinkLeft"], gt["eyeBlinkLeft"], atol=1e-6)
    up = lambda x: float((x - t.neutral)[:, 1].sum())  # noqa: E731
    assert up(st["mouthSmileLeft"]) > up(gt["mouthSmileLeft"])
    d0 = np.linalg.norm(gt["jawOpen"] - t.neutral)
    assert np.linalg.norm(st["jawOpen"] - t.neutral) == pytest.approx(1.25 * d0, rel=1e-5)


@pytest.fixture(scope="module")
def demo_vroid_result(demo_vroid):
    s, t, truth, _ = demo_vroid
    dt = create("backend", "deformation_transfer").transfer(s, t)
    rr = create("backend", "rig_regions")
    return dt, rr, rr.transfer(s, t)


def test_one_sided_shapes_split_from_two_sided_rig_and_beat_the_transfer(demo_vroid, demo_vroid_result):
    s, t, truth, _ = demo_vroid
    dt, rr, out = demo_vroid_result
    e_dt, e_rr = evaluate(dt, truth, t)["per_shape"], evaluate(out, truth, t)["per_shape"]
    for n in ("eyeBlinkLeft", "eyeBlinkRight", "browDownLeft"):
        assert e_rr[n]["rel"] < 0.9 * e_dt[n]["rel"], (n, e_dt[n]["rel"], e_rr[n]["rel"])
    src = rr.report_["sources"]
    assert "left half" in src["eyeBlinkLeft"] and "Fcl_EYE_Close" in src["eyeBlinkLeft"]
    assert "right half" in src["eyeBlinkRight"]
    # the left blink moves the left eye only: the right eye stays where the neutral has it
    right = t.neutral[:, 0] < np.median(t.neutral[:, 0]) - 0.1 * np.ptp(t.neutral[:, 0])
    moved = np.linalg.norm(out["eyeBlinkLeft"] - t.neutral, axis=1)
    assert moved[right].max() < 0.05 * moved.max()
    a_dt, a_rr = evaluate(dt, truth, t)["summary"]["all"], evaluate(out, truth, t)["summary"]["all"]
    assert a_rr["rel_mean"] < a_dt["rel_mean"] and a_rr["cos_mean"] > a_dt["cos_mean"]
    assert rr.report_["dictionary/taken"] is False  # a VRoid rig is not ARKit in disguise


def test_a_controller_sizes_only_the_one_shape_it_makes_alone():
    """_alone: the controllers that explain the shape alone, with how far along it they move;
    smaller controllers, controllers of other motions and unexplained shapes give none.
    _exclusive_growth: a controller (or one half of it) sizes only the shape it explains best,
    and only ever grows it."""
    rng = np.random.default_rng(2)
    b = rng.normal(size=90)
    other = rng.normal(size=90)
    rr = create("backend", "rig_regions")           # controller_size 0.95
    alone = rr._alone(np.stack([2.0 * b, 0.5 * b, other], 1), b, e=1.0, at=0.95)
    assert set(alone) == {0, 1}
    assert alone[0] == pytest.approx((1.0, 2.0)) and alone[1] == pytest.approx((1.0, 0.5))
    assert rr._alone(np.stack([2.0 * b + 3.0 * other], 1), b, e=1.0, at=0.95) == {}   # not this motion alone
    assert rr._alone(np.stack([2.0 * b], 1), b, e=0.9, at=0.95) == {}   # the rig's mix explains too little
    fits = {"eyeBlinkLeft": {"side": "+x", "alone": {0: (0.99, 2.0)}},
            "eyeLookDownLeft": {"side": "+x", "alone": {0: (0.96, 2.5)}},   # the same lid's close, less well
            "eyeBlinkRight": {"side": "-x", "alone": {0: (0.98, 1.5)}},     # the other half is another controller
            "browDownLeft": {"side": "+x", "alone": {1: (0.99, 0.5)}}}      # a smaller controller: no shrinking
    assert rr._exclusive_growth(fits) == {"eyeBlinkLeft": 2.0, "eyeBlinkRight": 1.5}


def test_the_controller_size_test_scales_with_the_thresholds_down_to_a_floor():
    """Near the rig the test is controller_size; far from it (kappa < 1) it scales, but a
    controller explaining less than ALONE_AT_LEAST of a shape (the artist head's vowel: 0.59 of
    mouthLowerDownLeft) is not that motion alone and sizes nothing."""
    assert alone_at(0.95, 1.0) == pytest.approx(0.95)
    assert alone_at(0.95, 0.8) == pytest.approx(0.76)
    assert alone_at(0.95, 0.6) == pytest.approx(ALONE_AT_LEAST) == pytest.approx(0.7)
    assert alone_at(0.6, 0.5) == pytest.approx(0.6)          # a lower test asked for is kept
    rng = np.random.default_rng(4)
    b, other = rng.normal(size=90), rng.normal(size=90)
    other -= (other @ b) / (b @ b) * b
    vowel = 2.0 * b + 1.6 * np.linalg.norm(b) / np.linalg.norm(other) * other   # cos^2 = 4 / (4 + 1.6^2) = 0.61
    cos2 = (vowel @ b) ** 2 / ((vowel @ vowel) * (b @ b))
    assert 0.55 < cos2 < ALONE_AT_LEAST
    rr = create("backend", "rig_regions")
    assert rr._alone(vowel[:, None], b, e=1.0, at=alone_at(0.95, 0.6)) == {}
    assert set(rr._alone(vowel[:, None], b, e=1.0, at=cos2 - 0.01)) == {0}   # without the floor it would size


def test_a_shape_and_its_mirror_claim_controllers_together():
    """The artist head's numbers (mpfb_hm08_vroid): its right lid's close explains the transfer of
    eyeLookDownRight (0.815) a little better than eyeBlinkRight's (0.784), the left one the blink
    (0.887 vs 0.747). A shape competes with the mean of its own share and its mirror's best, so
    both closes size the blinks, as left and right are made alike."""
    assert mirror_name("eyeBlinkLeft") == "eyeBlinkRight" and mirror_name("jawOpen") == "jawOpen"
    fits = {"eyeBlinkLeft": {"side": "+x", "alone": {0: (0.887, 2.5)}},
            "eyeLookDownLeft": {"side": "+x", "alone": {0: (0.747, 2.2)}},
            "eyeBlinkRight": {"side": "-x", "alone": {1: (0.784, 2.9)}},
            "eyeLookDownRight": {"side": "-x", "alone": {1: (0.815, 2.7)}}}
    rr = create("backend", "rig_regions")
    assert rr._exclusive_growth(fits) == {"eyeBlinkLeft": 2.5, "eyeBlinkRight": 2.9}
    del fits["eyeBlinkLeft"], fits["eyeLookDownLeft"]           # no mirror to go by: the better share
    assert rr._exclusive_growth(fits) == {"eyeLookDownRight": 2.7}


def test_a_controller_and_its_halves_size_one_shape_or_one_mirror_pair():
    """The artist head with a landmark set one vertex off its own (mpfb_hm08_vroid): the left
    half of the vowel Fcl_MTH_A explained 0.72 of the transferred mouthLowerDownLeft (the jaw
    carries the lip down) and moves 7.9 x as far, while the whole vowel is jawOpen's (0.91). A
    controller and its halves are one controller: jawOpen owns it, and it is no bigger than the
    transfer there, so nothing grows. Two halves still size a Left/Right pair."""
    vowel = {"jawOpen": {"side": None, "alone": {0: (0.91, 0.9)}},
             "mouthLowerDownLeft": {"side": "+x", "alone": {0: (0.72, 7.9)}},
             "mouthLowerDownRight": {"side": "-x", "alone": {0: (0.70, 7.5)}}}
    rr = create("backend", "rig_regions")
    assert rr._exclusive_growth(vowel) == {}
    del vowel["jawOpen"]                                    # no whole-face claim: the pair's halves
    assert rr._exclusive_growth(vowel) == {"mouthLowerDownLeft": 7.9, "mouthLowerDownRight": 7.5}
    blink = {"eyeBlinkLeft": {"side": "+x", "alone": {1: (0.99, 2.0)}},
             "eyeBlinkRight": {"side": "-x", "alone": {1: (0.98, 1.5)}},
             "jawOpen": {"side": None, "alone": {1: (0.5, 3.0)}}}
    assert rr._exclusive_growth(blink) == {"eyeBlinkLeft": 2.0, "eyeBlinkRight": 1.5}


#: landmarks of the artist head (hm08) as the detector found them on one export of it: 52 differ
#: from its stored set; the mouth corner 48 is one vertex off the detection on another export
#: (the same head in cm), and with it the vowel grew the lower lips 7.9 x and the eye close the
#: eyeLookDowns 2.6 x
HM08_DETECTED = [1450, 1649, 1644, 736, 1704, 915, 917, 1757, 1760, 3912, 3098, 3096, 3862, 3091, 3827, 3825,
                 3819, 255, 225, 224, 205, 208, 2462, 2459, 2477, 2478, 2503, 133, 131, 1598, 1518, 344, 332,
                 317, 2573, 2584, 12, 1462, 55, 97, 47, 44, 2361, 2318, 2263, 2275, 2304, 2310, 1445, 1816, 457,
                 466, 2695, 3967, 2664, 2714, 2720, 492, 486, 480, 433, 472, 474, 2707, 2669, 2707, 474, 472]


@pytest.fixture(scope="module")
def hm08_vroid_case(tmp_path_factory):
    """The benchmark's artist-head VRoid case (ICT source onto MakeHuman hm08, 20 frames)."""
    from framework.benchmark import build_cases

    root = tmp_path_factory.mktemp("hm08_vroid")
    return [p for p in build_cases(SHARED, root / "cases", n_frames=20, cases=(), rigs=("vroid",))
            if p.name == "mpfb_hm08_vroid"][0]


@needs_shared
def test_the_artist_heads_vroid_rig_grows_no_shape_by_a_controller_of_another_motion(hm08_vroid_case, tmp_path):
    """The artist head's VRoid case (ICT source, the rig explained only as another artist's, so the
    controller-size test is down at ALONE_AT_LEAST) with HM08_DETECTED as its landmarks: only the
    blinks, the wide eyes and a frown take a controller's size; the lower lips (a vowel's jaw) and
    the eye turns (Fcl_EYE_Close_L, Fcl_EYE_Joy: the blink's) do not, and no shape moves 2.5 x as far
    as its truth. Measured: 0.677 per shape, largest size 1.88 (noseSneer, the transfer's own);
    before, 0.860 with mouthLowerDownLeft at 4.2 x and eyeLookDownLeft at 3.3 x its truth."""
    import json
    import shutil

    from framework.pipeline import generate

    case = tmp_path / "case"
    shutil.copytree(hm08_vroid_case, case)
    (case / "target" / "landmarks.json").write_text(json.dumps({"scheme": "multipie68", "vertices": HM08_DETECTED}))
    m = generate(source=str(case / "source"), target=str(case / "target"), groundtruth=str(case / "truth"),
                 output_dir=str(tmp_path / "out"), backend="rig_regions")
    grown = set(m["report"]["rig/grown"])
    assert grown <= {"eyeBlinkLeft", "eyeBlinkRight", "eyeWideLeft", "eyeWideRight", "mouthFrownLeft",
                     "mouthFrownRight", "browDownLeft", "browDownRight"}, grown
    assert {"eyeBlinkLeft", "eyeBlinkRight"} <= grown
    sizes = {n: v["size"] for n, v in m["per_shape"].items()}
    assert max(sizes.values()) < 2.5, max(sizes.items(), key=lambda kv: kv[1])
    assert m["summary"]["all"]["rel_mean"] < 0.72


def _others_error(out, truth, t, kept):
    ps = evaluate(out, truth, t)["per_shape"]
    return float(np.mean([v["rel"] for n, v in ps.items() if n not in kept])), ps


def test_the_targets_own_blinks_claim_their_controllers_and_share_their_size(demo_vroid):
    """A target with eyeBlinkLeft/Right of its own beside its VRoid rig: they stay as the artist
    made them, and they are evidence as named blinks are: the lids' closes are theirs, and the
    shapes that move the same lids share their size (eyeLookDownLeft 'grown ... as eyeBlinkLeft').
    The other shapes' error: test_kept_shapes_prints_the_others_error_with_and_without_them."""
    s, t, truth, _ = demo_vroid
    kept = ("eyeBlinkLeft", "eyeBlinkRight")
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, t.replace(blendshapes={n: truth[n] for n in kept}))
    for n in kept:
        np.testing.assert_array_equal(out[n], truth[n].astype(np.float32))
    sizes = rr.report_["rig/kept_size"]
    assert set(sizes) == set(kept) and min(sizes.values()) > 1.3, sizes     # the transferred blinks are short
    assert not set(rr.report_["rig/grown"]) & set(kept)
    assert "as eyeBlinkLeft" in rr.report_["sources"]["eyeLookDownLeft"]


def test_kept_shapes_prints_the_others_error_with_and_without_them(demo_vroid, tmp_path, capsys):
    """examples/kept_shapes.py on a case folder made of the demo VRoid target: with its blinks
    kept, the other shapes' error is printed beside the rig alone's, no higher (0.2041 vs 0.2050),
    with the kept blinks' sizes; a case that is not there is said and exits 2."""
    import re

    mod = _demo_case_and_example(demo_vroid, tmp_path, "kept_shapes")
    assert mod.main(["--cases", str(tmp_path / "cases"), "--only", "demo_vroid",
                     "--keep", "eyeBlinkLeft,eyeBlinkRight"]) == 0
    row = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("| demo_vroid"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "eyeBlinkLeft + eyeBlinkRight" and cells[2].startswith("controllers"), row
    assert float(cells[4]) <= float(cells[3]), row
    assert re.search(r"eyeBlinkLeft 1\.\d\d", cells[5]), row
    assert mod.main(["--cases", str(tmp_path / "cases"), "--only", "nowhere"]) == 2
    assert mod.main(["--cases", str(tmp_path / "cases"), "--only", "demo_vroid", "--keep", "tongueOut"]) == 2


@needs_shared
def test_the_artist_heads_own_blinks_keep_its_eye_closes_from_sizing_the_eye_turns(hm08_vroid_case):
    """The artist head's VRoid case with its own eyeBlinkLeft/Right kept: its lids' closes
    (Fcl_EYE_Close_L/_R) are the blinks'. Before, unclaimed, they grew eyeLookDownLeft/Right
    2.5 / 2.7 x, to 3.2 / 3.6 x the truth's size (error 2.5 / 2.9), and the other shapes erred
    0.790; now 0.715, no eye turn grown."""
    from framework.benchmark import load_case

    s, t, truth = load_case(hm08_vroid_case.parent, hm08_vroid_case.name)
    kept = ("eyeBlinkLeft", "eyeBlinkRight")
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, t.replace(blendshapes={n: truth[n] for n in kept}))
    assert not {n for n in rr.report_["rig/grown"] if n.startswith("eyeLook")}, rr.report_["rig/grown"]
    err, ps = _others_error(out, truth, t, kept)
    biggest = max(((n, v["size"]) for n, v in ps.items()), key=lambda kv: kv[1])
    assert biggest[1] < 2.5, biggest
    assert err < 0.75, err


def test_a_growth_beyond_a_faces_reach_is_not_taken():
    """A shape whose largest vertex motion, grown, would pass REACH face width units keeps its
    transfer's size and is reported with its factor and where it would reach (in width units); a
    shape not fitted (the target's own) is left as it is."""
    G = np.zeros((3, 4, 3))
    G[0, 1, 1], G[1, 2, 0] = 0.5, -0.25                  # largest motions 0.5 and 0.25
    fits = {"jawOpen": {"k": 0}, "mouthClose": {"k": 1}}
    far: dict = {}
    kept = create("backend", "rig_regions")._within_reach(      # a face width unit of 1: reach REACH
        {"jawOpen": 4.0, "mouthClose": 4.0, "eyeBlinkLeft": 50.0}, G, fits, 1.0, far)
    assert kept == {"mouthClose": 4.0, "eyeBlinkLeft": 50.0}          # 1.0 and not fitted
    assert far == {"jawOpen": [4.0, pytest.approx(2.0)]}


@pytest.mark.parametrize("factor", [10.0, 100.0])
def test_a_controller_out_of_scale_sizes_nothing_and_every_shape_stays_in_reach(demo_vroid, demo_vroid_result,
                                                                                factor):
    """A controller made ``factor`` x too large (a vowel "A" whose chin drops several head widths) is
    out of scale: it sizes no shape, by its own size or its recipe, and neither restyles nor unmixes
    the transfers. Before, it grew jawOpen to its size and, shared, the whole mouth (the anime
    head's VRoid rig with ``Fcl_MTH_A`` 100 x: 27.6 per shape, against 0.211 as made; now 0.225).
    Every shape stays within REACH eye-corner distances, and the error stays near the rig's as
    made."""
    s, t, truth, _ = demo_vroid
    _, rr0, out0 = demo_vroid_result
    big = t.replace(rig={**t.rig, "Fcl_MTH_A": t.neutral + factor * (t.rig["Fcl_MTH_A"] - t.neutral)})
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, big)
    e0, e = (evaluate(x, truth, t)["summary"]["all"]["rel_mean"] for x in (out0, out))
    assert e < e0 + 0.03, (e, e0)
    _, unit = mid_plane(t)
    assert max(float(np.linalg.norm(out[n] - t.neutral, axis=1).max()) for n in out) <= REACH * unit
    assert rr.report_["rig/out_of_scale"] == ["Fcl_MTH_A"] and "rig/out_of_scale" not in rr0.report_
    assert not any("Fcl_MTH_A uses it" in v for v in rr.report_["sources"].values())


def test_shapes_that_move_like_a_grown_one_share_its_growth():
    """1 + c (f - 1), c = cos^2 of the shape's motion and the grown one's in the shape's region."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(40, 3))
    o = rng.normal(size=(40, 3))
    o -= (o * a).sum() / (a * a).sum() * a                       # orthogonal to a
    o *= np.linalg.norm(a) / np.linalg.norm(o)
    G = np.stack([a, 2.0 * a, o, a + o, -a])
    names = ["blink", "same", "across", "half", "opposite"]
    fits = {n: {"k": k, "w": np.ones((40, 1))} for k, n in enumerate(names)}
    shared = create("backend", "rig_regions")._shared_growth(fits, {"blink": 3.0}, G)
    assert shared["same"] == (pytest.approx(3.0), "blink")
    assert shared["half"] == (pytest.approx(2.0), "blink")      # cos^2 = 0.5
    assert "across" not in shared and "opposite" not in shared and "blink" not in shared
    half = create("backend", "rig_regions")._shared_growth(fits, {"blink": 3.0}, G, trust=0.5)
    assert half["same"] == (pytest.approx(2.0), "blink") and half["half"] == (pytest.approx(1.5), "blink")


def test_shapes_that_move_a_grown_ones_vertices_share_its_growth_in_any_direction():
    """by="region": c = cos^2 of the per-vertex motion magnitudes, so a lid moved sideways (the
    blink's vertices, another direction) takes the blink's growth; one on other vertices takes
    none, nor one that a controller makes alone (it keeps that controller's size)."""
    rng = np.random.default_rng(4)
    a = np.zeros((40, 3))
    a[:20, 1] = rng.uniform(0.5, 1.5, 20)                        # the blink: the first 20 vertices, down
    side = np.zeros((40, 3))
    side[:20, 0] = a[:20, 1]                                     # the same vertices, sideways
    other = np.zeros((40, 3))
    other[20:, 1] = 1.0                                          # other vertices
    half = side.copy()
    half[10:20] = 0.0
    G = np.stack([a, side, other, half, side])
    names = ["blink", "sideways", "elsewhere", "half", "own"]
    fits = {n: {"k": k, "w": np.ones((40, 1)), "alone": {}} for k, n in enumerate(names)}
    fits["own"]["alone"] = {3: (0.97, 0.8)}
    rr = create("backend", "rig_regions")
    shared = rr._shared_growth(fits, {"blink": 3.0}, G, by="region")
    assert shared["sideways"] == (pytest.approx(3.0), "blink")
    m = np.linalg.norm(a, axis=1)
    c = (m[:10] ** 2).sum() / (m ** 2).sum()                     # cos^2 of |half| and |blink|
    assert shared["half"] == (pytest.approx(1.0 + 2.0 * c), "blink")
    assert "elsewhere" not in shared and "own" not in shared and "blink" not in shared
    assert rr._shared_growth(fits, {"blink": 3.0}, G, by="motion") == {}    # orthogonal motions
    with pytest.raises(ValueError, match="share_by"):
        create("backend", "rig_regions", share_by="everywhere")


def test_recipe_growth_takes_the_largest_weight_the_smaller_side_and_only_shapes_the_rig_makes():
    fits = {n: {"k": k} for k, n in enumerate(["mouthSmileLeft", "mouthSmileRight", "jawOpen", "eyeLookInLeft",
                                               "eyeBlinkLeft"])}
    W = np.array([[1.4, 0.2, 0.9, 3.0, 0.0],       # Joy: the left smile 1.4, an eye turn 3.0
                  [0.5, 1.3, 1.2, 0.0, 1.5],       # Fun: the right smile 1.3, the jaw 1.2
                  [0.0, 0.0, 0.6, 0.0, 0.0]])
    names = ["Joy", "Fun", "A"]
    rr = create("backend", "rig_regions")
    made = {"mouthSmileLeft", "mouthSmileRight", "jawOpen", "eyeBlinkLeft"}
    got = rr._recipe_growth(fits, {"eyeBlinkLeft": 2.0}, W, names, 1.0, made)
    assert got["mouthSmileLeft"] == (pytest.approx(1.3), "Joy")          # its mirror's 1.3 is smaller
    assert got["mouthSmileRight"] == (pytest.approx(1.3), "Fun")
    assert got["jawOpen"] == (pytest.approx(1.2), "Fun")
    assert "eyeLookInLeft" not in got and "eyeBlinkLeft" not in got     # the rig does not make it; grown
    assert set(rr._recipe_growth(fits, {}, W, names, 1.0)) == set(fits)   # made=None: all
    half = rr._recipe_growth(fits, {}, W, names, 0.5, made)
    assert half["jawOpen"][0] == pytest.approx(1.1)
    assert rr._recipe_growth(fits, {}, 0.5 * W, names, 1.0, made) == {}  # no weight above 1


def test_a_shape_grows_to_the_largest_weight_a_controller_gives_it(demo_vroid, demo_vroid_result):
    """The styled smile curls higher and is bigger than the transferred one, and the rig's
    Joy and vowels hold it at that size: the unmixing's recipes give it a weight above 1, so the
    smile grows to it (both sides alike: the smaller of the two), closer to its true size; with
    ``recipe_size=false`` it stays at the transfer's. On the demo pair (its registration slid by
    the rig, which sizes the transferred smile closer already: it grows 1.10 x):
    per-shape mean 0.210 -> 0.208 (global 0.216 -> 0.208), mouthSmileLeft 0.415 -> 0.364,
    mouthSmileRight 0.362 -> 0.311."""
    s, t, truth, _ = demo_vroid
    _, rr, out = demo_vroid_result
    off = create("backend", "rig_regions", recipe_size=False).transfer(s, t)
    grown = rr.report_["rig/grown_by_recipe"]
    assert {"mouthSmileLeft", "mouthSmileRight"} <= set(grown)
    assert grown["mouthSmileLeft"][0] == pytest.approx(grown["mouthSmileRight"][0]) and grown["mouthSmileLeft"][0] > 1.05
    assert grown["mouthSmileLeft"][1] in t.rig
    assert "uses it that far" in rr.report_["sources"]["mouthSmileLeft"]
    size = lambda x, n: float(np.linalg.norm(x[n] - t.neutral)) / float(np.linalg.norm(truth[n] - t.neutral))  # noqa: E731
    err = lambda x: evaluate(x, truth, t)  # noqa: E731
    on_e, off_e = err(out), err(off)
    for n in ("mouthSmileLeft", "mouthSmileRight"):
        assert abs(size(out, n) - 1) < abs(size(off, n) - 1), n
        assert on_e["per_shape"][n]["rel"] < off_e["per_shape"][n]["rel"] - 0.03, n
    assert on_e["summary"]["all"]["rel_mean"] < off_e["summary"]["all"]["rel_mean"]
    assert not (set(grown) & set(rr.report_["rig/grown"]))       # a shape its controller sizes keeps that size


def test_a_blink_takes_the_eye_close_controllers_size(demo_vroid, demo_vroid_result):
    """Fcl_EYE_Close_L is the whole left blink (no jitter): without reading its name, eyeBlinkLeft
    moves as far as it, where the transfer stops short of it; the report says so."""
    s, t, truth, _ = demo_vroid
    dt = demo_vroid_result[0]
    rr = create("backend", "rig_regions", named_blinks=False)
    out = rr.transfer(s, t)
    size = lambda x: float(np.linalg.norm(x - t.neutral))  # noqa: E731
    assert size(dt["eyeBlinkLeft"]) < 0.9 * size(truth["eyeBlinkLeft"])
    assert size(out["eyeBlinkLeft"]) == pytest.approx(size(truth["eyeBlinkLeft"]), rel=0.1)
    assert "at its controller's size" in rr.report_["sources"]["eyeBlinkLeft"]
    assert len(rr.report_["rig/grown"]) >= 2 and rr.report_["rig/grown"]["eyeBlinkLeft"] > 1.0
    assert rr.report_["rig/named"] == {}
    same = create("backend", "rig_regions", controller_size=1.1, named_blinks=False, recipe_size=False)
    off = same.transfer(s, t)
    assert same.report_["rig/grown"] == {} and same.report_["rig/grown_shared"] == {}
    e_on, e_off = (evaluate(x, truth, t)["per_shape"]["eyeBlinkLeft"]["rel"] for x in (out, off))
    assert e_on < 0.7 * e_off, (e_on, e_off)


def test_a_controller_named_a_blink_is_the_targets_blink_as_the_artist_made_it(demo_vroid, demo_vroid_result):
    """eyeBlinkLeft is the mean of Fcl_EYE_Close_L and Fcl_EYE_Close's left half, exactly; a
    controller named a blink that moves elsewhere (the mouth, the other eye) is not taken."""
    s, t, truth, _ = demo_vroid
    _, rr, out = demo_vroid_result
    N = t.neutral.astype(np.float64)
    x0, unit = mid_plane(t)
    left = half_weights(t.neutral[:, 0], x0, 0.15 * unit)[:, None]
    both, one = (t.rig[n].astype(np.float64) - N for n in ("Fcl_EYE_Close", "Fcl_EYE_Close_L"))
    np.testing.assert_allclose(out["eyeBlinkLeft"] - N, 0.5 * (both * left + one), atol=1e-5 * t.diagonal)
    assert "Fcl_EYE_Close (left half) and Fcl_EYE_Close_L" in rr.report_["rig/named"]["eyeBlinkLeft"]
    assert "its name says it closes the eye" in rr.report_["sources"]["eyeBlinkLeft"]
    assert "eyeBlinkRight" in rr.report_["rig/grown"]        # sized by the rig: blend keeps it whole
    rig = dict(t.rig)
    rig["Blink_R"] = rig.pop("Fcl_MTH_A")                      # a misnamed mouth
    rr2 = create("backend", "rig_regions")
    out2 = rr2.transfer(s, t.replace(rig=rig))
    assert "Blink_R" not in rr2.report_["rig/named"]["eyeBlinkRight"]
    np.testing.assert_allclose(out2["eyeBlinkRight"], out["eyeBlinkRight"], atol=1e-5 * t.diagonal)
    # MMD's plain winks name their side: ｳｨﾝｸ２右 is Fcl_EYE_Close_R by its MMD name; a ウィンク２
    # (left) that closes the right eye, as some models have it, is refused for the left blink
    for mmd, blink in (("ｳｨﾝｸ２右", "eyeBlinkRight"), ("ウィンク２", "eyeBlinkLeft")):
        rig = dict(t.rig)
        rig[mmd] = rig.pop("Fcl_EYE_Close_R")
        rr3 = create("backend", "rig_regions")
        out3 = rr3.transfer(s, t.replace(rig=rig))
        assert (mmd in rr3.report_["rig/named"][blink]) == (blink == "eyeBlinkRight"), rr3.report_["rig/named"]
        np.testing.assert_allclose(out3[blink], out[blink], atol=1e-5 * t.diagonal)


def test_an_mmd_rigs_plain_winks_are_its_blinks_and_its_smiling_winks_are_not(demo):
    """An MMD rig (framework.rigs.MMD) made from the demo's styled truth: eyeBlinkLeft is the mean
    of まばたき's left half and ウィンク２ (the plain wink, as VRM converters take it), not the
    smiling ウィンク (one eye of 笑い: the blink with the cheek and the squint). Were the smiling
    wink's name the plain one's, the blink would carry its cheek: 0.012 -> 0.411."""
    from framework.rigs import MMD

    s, t, gt = demo
    styled = style_shapes(t.neutral, gt, seed=3)
    rigged, key = realistic_rig(t, styled, "mmd", seed=0, jitter=0.0)
    rigged = rigged.replace(animation=None)
    assert set(rigged.rig) == set(MMD) and key["ウィンク"] == MMD["ウィンク"]
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, rigged)
    assert rr.report_["rig/named"] == {"eyeBlinkLeft": "the mean of まばたき (left half) and ウィンク２",
                                       "eyeBlinkRight": "the mean of まばたき (right half) and ｳｨﾝｸ２右"}
    swapped = dict(rigged.rig)
    swapped["ウィンク２"], swapped["ウィンク"] = rigged.rig["ウィンク"], rigged.rig["ウィンク２"]
    rr2 = create("backend", "rig_regions")
    out2 = rr2.transfer(s, rigged.replace(rig=swapped))
    e, e2 = (evaluate(x, styled, rigged)["per_shape"]["eyeBlinkLeft"]["rel"] for x in (out, out2))
    assert e < 0.1 and e2 > 2 * e, (e, e2)                 # 0.012 and 0.411


def test_what_the_rig_cannot_make_stays_geometric(demo_vroid, demo_vroid_result):
    """A VRoid rig has no eye turns: eyeLook* keep the (unmixed) geometric transfer."""
    dt, rr, out = demo_vroid_result
    for n in ("eyeLookInLeft", "eyeLookOutRight"):
        assert rr.report_["sources"][n].startswith("geometric transfer"), rr.report_["sources"][n]


def test_a_shape_the_rig_does_not_make_takes_the_unmixing_only_as_far_as_the_rig_explains_it(demo_vroid):
    """eyeLook* on a VRoid rig: the rig explains e of the transfer, below explained_low; the
    change the unmixing makes to it is taken in proportion e / low, the whole change without the
    rule. Shapes the rig's mix is used for (e >= low) take it all either way. The restyling
    (``style_map``) is off in both, so that the change measured is the unmixing's alone."""
    import re

    s, t, truth, _ = demo_vroid
    rr = create("backend", "rig_regions", style_map=False)
    on = rr.transfer(s, t)
    off_b = create("backend", "rig_regions", unmix_as_explained=False, style_map=False)
    off = off_b.transfer(s, t)
    base = create("backend", "hybrid", motion_registration=True).transfer(s, t)   # rig_regions' start
    N = t.neutral.astype(np.float64)
    low = rr.report_["rig/threshold_scale"] * rr.explained_low
    checked = 0
    for n, src in rr.report_["sources"].items():
        m = re.search(r"\((-?[0-9.]+) explained by the rig\)", src)
        if not m or any(n in rr.report_[k] for k in ("rig/grown_shared", "rig/grown", "rig/grown_by_recipe")):
            continue
        e = float(m.group(1))
        change_on = np.linalg.norm(on[n] - base[n])
        change_off = np.linalg.norm(off[n] - base[n])
        if change_off < 1e-3 * np.linalg.norm(base[n] - N):
            continue
        assert change_on <= (max(e, 0.0) / low + 0.01) * change_off + 1e-6, (n, e, change_on, change_off)
        checked += 1
    assert checked >= 5
    made = 0
    for n, src in rr.report_["sources"].items():   # the rig's own shapes do not change with the rule
        if re.match(r"^[0-9.]+ from ", src) and n not in rr.report_["rig/named"]:
            np.testing.assert_allclose(on[n], off[n], atol=1e-6 * t.diagonal)
            made += 1
    assert made >= 5


def another_artists(shapes: dict, neutral: np.ndarray, turn: float = 0.8, seed: int = 4) -> dict:
    """Transfers as another artist's motions would leave them: each vertex's motion d turned by a
    random error of ``turn`` |d| (the rig is then explained only to q well below ``calibrate``)."""
    rng = np.random.default_rng(seed)
    out = {}
    for n, x in shapes.items():
        d = x.astype(np.float64) - neutral
        u = rng.normal(size=d.shape)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        out[n] = (neutral + d + turn * np.linalg.norm(d, axis=1, keepdims=True) * u).astype(np.float32)
    return out


def test_the_transfers_are_restyled_as_the_targets_rig_moves_and_not_by_another_artists_rig(
        demo_vroid, demo_vroid_result):
    """The demo target's own style (a wider jaw, smiles curling up) on a VRoid rig: the transfers,
    restyled by the map the rig says, explain the rig better and err less than without it (measured
    0.2076 -> 0.1974 per shape, cosine 0.984 -> 0.986). Transfers that explain the rig only as
    another artist's do (each vertex's motion turned by a random error of 0.8 its size: threshold
    scale 0.72) are not restyled: the result is the one without the map."""
    s, t, truth, _ = demo_vroid
    _, rr, on = demo_vroid_result
    rep = rr.report_
    assert rep["rig/style/applied"] is True and rep["rig/style/threshold_scale"] >= STYLE_FROM
    assert rep["rig/style/explained_after"] > rep["rig/style/explained_before"] + 0.005
    assert 0.02 < rep["rig/style/mean_change"] <= rep["rig/style/max_change"] < 0.5
    off = create("backend", "rig_regions", style_map=False).transfer(s, t)
    a, b = (evaluate(x, truth, t)["summary"]["all"] for x in (on, off))
    assert a["rel_mean"] < b["rel_mean"] - 0.005 and a["cos_mean"] > b["cos_mean"], (a, b)
    dt = create("backend", "deformation_transfer").transfer(s, t)
    noisy = another_artists(dt, t.neutral)
    with_map, without = create("backend", "rig_regions"), create("backend", "rig_regions", style_map=False)
    with_map.report_, without.report_ = {}, {}
    x, y = with_map.refine(noisy, t), without.refine(noisy, t)
    assert with_map.report_["rig/style/applied"] is False
    assert with_map.report_["rig/style/threshold_scale"] < STYLE_FROM
    for n in x:
        np.testing.assert_array_equal(x[n], y[n])


def test_a_rig_of_blinks_alone_restyles_nothing(demo_vroid, capsys):
    """A rig of eye closes alone (many avatars ship no more) teaches no style: a transferred blink
    stops short because the eye is another shape, and a map learned from the lids alone bent the
    brows and nose around them (the anime head's VRChat rig cut to ``Blink``: 0.358 per shape with
    the map, 0.279 without; ``hybrid``, which uses no rig, 0.317). The result is the one without the
    map, exactly, and
    the log says why; with any other rig shape beside them the map is learned as before."""
    from framework.pipeline import _print_summary

    s, t, truth, _ = demo_vroid
    closes = t.replace(rig={n: t.rig[n] for n in ("Fcl_EYE_Close", "Fcl_EYE_Close_L", "Fcl_EYE_Close_R")})
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, closes)
    assert rr.report_["rig/style/applied"] is False and rr.report_["rig/style/blinks_only"] is True
    off = create("backend", "rig_regions", style_map=False).transfer(s, closes)
    for n in out:
        np.testing.assert_array_equal(out[n], off[n])
    _print_summary({"shapes": out, "output_dir": "OUT", "report": rr.report_})
    assert "not restyled by the rig: its shapes are blinks alone" in capsys.readouterr().out
    with_mouth = t.replace(rig={n: t.rig[n] for n in ("Fcl_EYE_Close", "Fcl_MTH_A")})
    rr2 = create("backend", "rig_regions")
    rr2.transfer(s, with_mouth)
    assert rr2.report_["rig/style/applied"] is True and "rig/style/blinks_only" not in rr2.report_


@pytest.mark.parametrize("given", ["controllers", "performance"])
def test_lids_alone_by_their_motion_restyle_nothing_whatever_their_names(demo_vroid, given):
    """Blinks alone are known by where they move, not only by their names: eye closes named
    ``Shape1..3``, or an idle performance that only blinks and winks (its controllers recovered,
    named by frame), move their motion inside the transferred blinks' regions, and the transfers
    are not restyled (the anime head's VRoid performance cut to one eye-close frame: 0.375 per
    shape with the map, 0.303 without); the result is the one without the map and beats
    deformation transfer. A mouth shape beside them is not lids alone."""
    s, t, truth, _ = demo_vroid
    lids = [t.rig[n] - t.neutral for n in ("Fcl_EYE_Close", "Fcl_EYE_Close_L", "Fcl_EYE_Close_R")]
    if given == "controllers":
        cut = t.replace(rig={f"Shape{i + 1}": t.neutral + d for i, d in enumerate(lids)})
    else:
        w = np.array([[0.3, 0, 0], [1, 0, 0], [0.6, 0, 0], [0, 1, 0], [0, 0, 0.8], [0, 0.5, 0], [0, 0, 0]])
        cut = t.replace(rig={}, animation=(t.neutral + np.einsum("fk,kvc->fvc", w, np.stack(lids))).astype(np.float32))
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, cut)
    assert rr.report_["rig/style/applied"] is False and rr.report_["rig/style/blinks_only"] is True
    if given == "performance":
        assert rr.report_["rig/kind"] == "controllers recovered from the animation"
    off = create("backend", "rig_regions", style_map=False).transfer(s, cut)
    for n in out:
        np.testing.assert_array_equal(out[n], off[n])
    dt = create("backend", "deformation_transfer").transfer(s, cut)
    e_rr, e_dt = (evaluate(x, truth, t)["summary"]["all"]["rel_mean"] for x in (out, dt))
    assert e_rr < e_dt, (e_rr, e_dt)
    if given == "controllers":
        rr2 = create("backend", "rig_regions")
        rr2.transfer(s, cut.replace(rig={**cut.rig, "Shape4": t.rig["Fcl_MTH_A"]}, animation=None))
        assert rr2.report_["rig/style/applied"] is True


def test_cut_rigs_makes_a_blinks_only_case_that_the_cli_runs_unrestyled_and_says_so(demo_vroid, tmp_path):
    """examples/cut_rigs.py copies a case with only the named controllers in its target's rig;
    run.py on a cut to the eye closes says the rig is blinks alone and restyles nothing; a
    controller the rig lacks is refused, naming the ones it has."""
    import json
    import subprocess
    import sys

    from framework.io import load_character

    mod = _demo_case_and_example(demo_vroid, tmp_path, "cut_rigs")
    cases, out = tmp_path / "cases", tmp_path / "cut"
    keep = ["Fcl_EYE_Close_L", "Fcl_EYE_Close_R"]
    assert mod.main(["--cases", str(cases), "--out", str(out), "--keep", *keep, "--suffix", "b2", "demo_vroid"]) == 0
    case = out / "demo_vroid_b2"
    t = load_character(case / "target")
    assert sorted(t.rig) == keep
    for n in keep:
        np.testing.assert_allclose(t.rig[n], demo_vroid[1].rig[n], atol=1e-5)
    assert json.loads((case / "case.json").read_text())["kept"] == keep
    p = subprocess.run([sys.executable, str(REPO / "run.py"), f"source.path={case / 'source'}",
                        f"target.path={case / 'target'}", f"output_dir={tmp_path / 'run'}", "backend=rig_regions",
                        "tracking=none"], capture_output=True, text=True, timeout=900, cwd=REPO)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "the transfers not restyled by the rig: its shapes are blinks alone" in p.stdout
    rep = json.loads((tmp_path / "run" / "metrics.json").read_text())["report"]
    assert rep["rig/style/blinks_only"] is True and rep["rig/style/applied"] is False
    with pytest.raises(SystemExit):
        mod.main(["--cases", str(cases), "--out", str(out), "--keep", "Blink", "--suffix", "x", "demo_vroid"])


def _example(script: str):
    """examples/<script>.py loaded as a module."""
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location(script, REPO / "examples" / f"{script}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _demo_case_and_example(demo_vroid, tmp_path, script: str):
    """The demo VRoid pair written as benchmark case ``demo_vroid`` under tmp_path/cases, and
    examples/<script>.py loaded as a module."""
    from framework.benchmark import write_case

    s, t, truth, _ = demo_vroid
    write_case(tmp_path / "cases" / "demo_vroid", s, t, truth, {})
    return _example(script)


def test_style_weights_prints_the_restyled_transfers_closer_to_the_truth(demo_vroid, tmp_path, capsys):
    """examples/style_weights.py on a case folder made of the demo VRoid target: the restyled
    transfers' per-shape error (0.3 / 0.02) is below the transfers' own, and their mixes explain
    more of the rig (measured 0.2819 -> 0.2615, 0.977 -> 0.990); a case that is not there is said and
    exits 2."""
    import re

    mod = _demo_case_and_example(demo_vroid, tmp_path, "style_weights")
    assert mod.main(["--cases", str(tmp_path / "cases"), "--only", "demo_vroid", "--weights", "0.3,0.02"]) == 0
    row = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("| demo_vroid"))
    (e0, q0), (e1, q1) = [(float(a), float(b)) for a, b in re.findall(r"([0-9.]+) \(explains ([0-9.]+)\)", row)]
    assert e1 < e0 - 0.005 and q1 > q0, row
    assert mod.main(["--cases", str(tmp_path / "cases"), "--only", "nowhere"]) == 2


def test_the_targets_own_arkit_shapes_are_kept_exactly(demo_vroid):
    s, t, truth, _ = demo_vroid
    t2 = t.replace(blendshapes={"eyeBlinkLeft": truth["eyeBlinkLeft"] + 0.0})
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, t2)
    np.testing.assert_array_equal(out["eyeBlinkLeft"], truth["eyeBlinkLeft"].astype(np.float32))
    assert "kept as the artist made it" in rr.report_["sources"]["eyeBlinkLeft"]


def test_no_rig_means_the_geometric_transfer_and_an_arkit_like_animation_the_dictionary(demo):
    s, t, gt = demo
    bare = t.replace(rig={}, animation=None)
    geo = create("backend", "hybrid").transfer(s, bare)   # its init, at its default share: no evidence
    rr = create("backend", "rig_regions")
    out = rr.transfer(s, bare)
    assert rr.report_["hybrid/wrap_share"] == 0.25
    for n in geo:
        np.testing.assert_array_equal(out[n], geo[n])
    # the demo target's rig is 51 ARKit-like controllers: the dictionary's premise holds
    out = rr.transfer(s, t)
    assert rr.report_["dictionary/taken"] is True and rr.report_["dictionary/atoms_used"] >= 0.5
    rd = create("backend", "rig_dictionary", init="hybrid", motion_registration=True).transfer(s, t)
    for n in rd:
        np.testing.assert_array_equal(out[n], rd[n])


def test_the_dictionary_starts_where_it_reproduces_the_animation_best(demo):
    """A start whose dictionary reproduces the target's frames clearly better (here the true
    shapes, which made the demo target's animation) is kept over hybrid's mix; a worse one (the
    mix with noise) or one within the margin is not, and dictionary_start_margin > 1 never
    switches."""
    s, t, gt = demo
    base = create("backend", "hybrid").transfer(s, t)
    truth = {n: gt[n] for n in base}
    rng = np.random.default_rng(5)
    noisy = {n: x + rng.normal(scale=0.3 * float(np.abs(truth[n] - t.neutral).max()) + 1e-6, size=x.shape)
             for n, x in base.items()}
    rr = create("backend", "rig_regions")
    rr.report_ = {}
    shapes, _ = rr._dictionary(base, t, {"truth": truth, "noisy": noisy})
    rep = rr.report_
    assert rep["dictionary/start"] == "truth" and rep["dictionary/start_default"] == "hybrid"
    assert rep["dictionary/fit_residual_from/truth"] < 0.95 * rep["dictionary/fit_residual_from/hybrid"]
    assert rep["dictionary/fit_residual_from/noisy"] > rep["dictionary/fit_residual_from/hybrid"]
    assert rep["dictionary/fit_residual"] == rep["dictionary/fit_residual_from/truth"]
    err = {k: evaluate(x, gt, t)["summary"]["all"]["rel_mean"] for k, x in
           (("kept", shapes), ("hybrid", rr._dictionary(base, t, {})[0]))}
    assert err["kept"] < err["hybrid"]
    never = create("backend", "rig_regions", dictionary_start_margin=1.1)
    never.report_ = {}
    never._dictionary(base, t, {"truth": truth})
    assert never.report_["dictionary/start"] == "hybrid"
    assert never.report_["dictionary/fit_residual_from/truth"] < never.report_["dictionary/fit_residual_from/hybrid"]


def test_poses_are_mixes_of_the_refined_shapes(demo, demo_vroid):
    """expressions=: a pose made of source shapes becomes the same mix of the generated shapes
    (a pose run through the refinement alone would be refined as a one-shape rig)."""
    s, t, _, _ = demo_vroid
    rr = create("backend", "rig_regions")
    shapes = rr.transfer(s, t)
    pose = s.neutral + 0.6 * (s.blendshapes["jawOpen"] - s.neutral) + (s.blendshapes["eyeBlinkLeft"] - s.neutral)
    out = rr.transfer_expressions(s, t, {"mix": pose})["mix"]
    want = t.neutral + 0.6 * (shapes["jawOpen"] - t.neutral) + (shapes["eyeBlinkLeft"] - t.neutral)
    np.testing.assert_allclose(out, want, atol=1e-4 * t.diagonal)
    assert rr.report_["expressions/unexplained_mean"] < 1e-3
    # where rig_regions takes the dictionary's shapes, its poses are the dictionary's too
    s0, t0, _ = demo
    emo = {"surprised": s0.neutral + 0.8 * (s0.blendshapes["browInnerUp"] - s0.neutral)}
    a = create("backend", "rig_regions").transfer_expressions(s0, t0, emo)["surprised"]
    b = create("backend", "rig_dictionary", init="hybrid", motion_registration=True).transfer_expressions(
        s0, t0, emo)["surprised"]
    np.testing.assert_allclose(a, b, atol=1e-5 * t0.diagonal)


def test_transfers_far_from_the_rig_lower_the_thresholds(demo_vroid, demo_vroid_result):
    """A rig that the transfers explain only to a share q below ``calibrate`` (a target far from
    the source's style) has its shapes' own controllers explain their transfers only about as
    far: the explained thresholds scale by q / calibrate, and the rig is used where, unscaled,
    the transfer's errors would hide it."""
    s, t, truth, _ = demo_vroid
    dt, _, _ = demo_vroid_result
    rng = np.random.default_rng(4)
    noisy = {}
    for n, x in dt.items():           # each vertex's motion turned by a random error of 0.8 its size
        d = x.astype(np.float64) - t.neutral
        u = rng.normal(size=d.shape)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        noisy[n] = (t.neutral + d + 0.8 * np.linalg.norm(d, axis=1, keepdims=True) * u).astype(np.float32)
    on, off = create("backend", "rig_regions"), create("backend", "rig_regions", calibrate=0)
    on.report_, off.report_ = {}, {}
    a, b = on.refine(noisy, t), off.refine(noisy, t)
    q = on.report_["rig/transfer_explains_rig"]
    assert 0.3 < q < 0.9 and on.report_["rig/threshold_scale"] == pytest.approx(q / 0.95)
    assert "rig/threshold_scale" not in off.report_
    assert on.report_["rig/shapes_from_rig"] > off.report_["rig/shapes_from_rig"]
    # transfers that far off are not right up to their size: no shape shares another's growth
    assert q / 0.95 <= SHARE_FROM and on.report_["rig/grown_shared"] == {}
    e_on, e_off = (evaluate(x, truth, t)["summary"]["all"]["rel_mean"] for x in (a, b))
    assert e_on < e_off, (e_on, e_off)


def test_on_another_artists_rig_what_the_rig_does_not_make_moves_as_far_as_the_transfers_are_trusted(
        demo_vroid, demo_vroid_result):
    """Transfers that explain the rig only to q below ``calibrate`` (each vertex's motion turned by a
    random error of 0.8 its size): a shape the rig does not make (beta 0, "geometric transfer") moves
    k = q / calibrate as far as without the rule, a shape the rig makes (beta 1) and a named blink
    keep their size, and the per-shape error falls (a motion of uncertain direction errs least
    below its own size). With the target's own style (k = 1) nothing changes."""
    import re

    s, t, truth, _ = demo_vroid
    dt, rr, _ = demo_vroid_result
    assert rr.report_["rig/size_trust"] == 1.0 and not any(
        "x its size" in v for v in rr.report_["sources"].values())
    noisy = another_artists(dt, t.neutral)
    on, off = create("backend", "rig_regions"), create("backend", "rig_regions", size_trust=False)
    on.report_, off.report_ = {}, {}
    a, b = on.refine(noisy, t), off.refine(noisy, t)
    k = on.report_["rig/threshold_scale"]
    assert k < 0.9 and on.report_["rig/size_trust"] == k and off.report_["rig/size_trust"] == 1.0
    N = t.neutral.astype(np.float64)
    geometric = made = 0
    for n, src in off.report_["sources"].items():
        if src.startswith("geometric transfer"):
            np.testing.assert_allclose(a[n] - N, k * (b[n] - N), atol=1e-5 * t.diagonal)
            assert f"at {k:.2f} x its size" in on.report_["sources"][n], on.report_["sources"][n]
            geometric += 1
        elif n in off.report_["rig/named"] or re.match(r"^[0-9.]+ from ", src):
            np.testing.assert_allclose(a[n], b[n], atol=1e-6 * t.diagonal)
            assert "x its size" not in on.report_["sources"][n]
            made += 1
    assert geometric >= 5 and made >= 3, (geometric, made)
    e_on, e_off = (evaluate(x, truth, t)["summary"]["all"]["rel_mean"] for x in (a, b))
    assert e_on < e_off - 0.01, (e_on, e_off)
    # size_trust_power: the trust is k to that power (2 measured worse on the held-out heads; 1 kept)
    sq = create("backend", "rig_regions", size_trust_power=2.0)
    sq.report_ = {}
    c = sq.refine(noisy, t)
    assert sq.report_["rig/size_trust"] == pytest.approx(k * k)
    for n, src in off.report_["sources"].items():
        if src.startswith("geometric transfer"):
            np.testing.assert_allclose(c[n] - N, k * k * (b[n] - N), atol=1e-5 * t.diagonal)
    with pytest.raises(ValueError, match="size_trust_power must be above 0"):
        create("backend", "rig_regions", size_trust_power=0)


def test_size_gaps_finds_the_one_factor_common_to_shapes_that_err_least():
    """examples/size_gaps.py's ``best_common_factor`` (the one factor of the shapes another artist's rig
    does not make): shapes all twice the truth give 0.5 and no error there; the truth itself 1 and no
    error; a shape twice the truth beside one at its size: (|2f - 1| + |f - 1|) / 2 is least at 0.5
    (0.25, against 0.5 at 1); a shape at right angles to its truth errs least not moving (the
    smallest factor)."""
    from framework.evaluation import shape_metrics

    mod = _example("size_gaps")

    rng = np.random.default_rng(0)
    T = [rng.normal(size=(30, 3)) for _ in range(4)]
    N = np.zeros((30, 3))
    scores = lambda pairs: [shape_metrics(P, t, N, 1.0) for P, t in pairs]  # noqa: E731
    f, before, after = mod.best_common_factor(scores([(2 * t, t) for t in T]))
    assert f == pytest.approx(0.5) and before == pytest.approx(1.0) and after == pytest.approx(0.0, abs=1e-9)
    f, before, after = mod.best_common_factor(scores([(t, t) for t in T]))
    assert f == pytest.approx(1.0) and before == pytest.approx(0.0, abs=1e-9) == after
    f, before, after = mod.best_common_factor(scores([(2 * T[0], T[0]), (T[1], T[1])]))
    assert f == pytest.approx(0.5) and before == pytest.approx(0.5) and after == pytest.approx(0.25)
    f, _, _ = mod.best_common_factor(scores([(np.cross(T[0], [1.0, 0.0, 0.0]), T[0])]))   # cosine 0, row by row
    assert f == pytest.approx(0.2)


def test_the_command_line_says_which_shapes_took_a_size_from_the_rig(demo_vroid, tmp_path):
    """`python run.py backend=rig_regions` on a VRoid-rigged target: the log names the blinks taken
    from the controllers named so, the shapes at their controller's size and those grown as the
    shape they move like, and how far the registration slid by the rig; metrics.json has them all."""
    import json

    from framework.io import save_character_folder, write_obj
    from test_pipeline import run_cli

    s, t, truth, _ = demo_vroid
    save_character_folder(s, tmp_path / "source")
    save_character_folder(t, tmp_path / "target")
    (tmp_path / "truth").mkdir()
    for n, x in truth.items():
        write_obj(tmp_path / "truth" / f"{n}.obj", x, t.polygons)
    p = run_cli(f"source.path={tmp_path / 'source'}", f"target.path={tmp_path / 'target'}",
                f"target.groundtruth={tmp_path / 'truth'}", f"output_dir={tmp_path / 'out'}",
                "backend=rig_regions", "tracking=none")
    rep = json.loads((tmp_path / "out" / "metrics.json").read_text())["report"]
    assert rep["rig/grown"]["eyeBlinkLeft"] > 1.0 and rep["rig/grown_shared"]
    # the transfer's stages in timings.json and memory.json: the geometric start, the regions, within the whole
    secs = json.loads((tmp_path / "out" / "timings.json").read_text())
    stages = {k for k in secs if k.startswith("transfer/")}
    assert {"transfer/geometric", "transfer/regions"} <= stages, stages
    assert sum(secs[k] for k in stages) <= secs["transfer"]
    assert stages <= set(json.loads((tmp_path / "out" / "memory.json").read_text())["peak_resident_mb"])
    named = next(x for x in p.stdout.splitlines() if "the artist's blinks, from the controllers named so" in x)
    assert (f"eyeBlinkLeft = {rep['rig/named']['eyeBlinkLeft']} (x{rep['rig/grown']['eyeBlinkLeft']:.2f} "
            "the transfer's size)") in named and "Fcl_EYE_Close_L" in named
    others = [n for n in rep["rig/grown"] if n not in rep["rig/named"]]
    assert others   # shapes grown by a controller's size, not by a name (eyeWide from Fcl_EYE_Surprised)
    line = next(x for x in p.stdout.splitlines() if "at their controller's size" in x)
    assert f"{others[0]} x" in line and "eyeBlinkLeft" not in line
    shared = next(x for x in p.stdout.splitlines() if "grown as the shape they move like" in x)
    n, (g, by) = next(iter(rep["rig/grown_shared"].items()))
    assert f"{n} x{g:.2f} ({by})" in shared and by in rep["rig/grown"]
    sources = json.loads((tmp_path / "out" / "shape_sources.json").read_text())
    assert f"grown {g:.2f} x as {by}" in sources[n]
    slid = next(x for x in p.stdout.splitlines() if "registration slid by the target's rig" in x)
    assert f"{100 * rep['registration/motion/slide']:.2f}% of the head" in slid
    assert f"explain {rep['registration/motion/explained']:.3f} of the rig" in slid
    assert rep["registration/motion/explained"] > rep["registration/motion/explained_start"]
    restyled = next(x for x in p.stdout.splitlines() if "the transfers restyled as the target's rig moves" in x)
    assert f"{100 * rep['rig/style/mean_change']:.0f}% changed on average" in restyled
    assert f"now explain {rep['rig/style/explained_after']:.3f} of the rig" in restyled
    assert any(", restyled by the rig (changed " in v for v in sources.values())


def test_the_heldout_cases_share_no_identity_or_proportions_with_the_default_ones():
    """The held-out set measures what the defaults were not chosen on: other identities, other
    proportions, wider artist sizes (each recipe weight scaled within 1 -/+ HELDOUT_JITTER)."""
    from framework.benchmark import HELDOUT_CASES, HELDOUT_JITTER, ICT_CASES
    from framework.synth import STYLE_PRESETS

    assert not {c.identity for c in HELDOUT_CASES} & {c.identity for c in ICT_CASES}
    assert not {c.name for c in HELDOUT_CASES} & {c.name for c in ICT_CASES}
    new = {c.preset for c in HELDOUT_CASES} - {c.preset for c in ICT_CASES}
    assert len(new) >= 2 and new <= set(STYLE_PRESETS)
    assert HELDOUT_JITTER > 0.2


def test_the_fresh_cases_are_a_third_set_with_draws_of_their_own():
    """The third set shares no identity or case name with the other two, and draws its cases'
    random parts (style gains, artist sizes, animations) from a seed of its own."""
    from framework.benchmark import FRESH_CASES, FRESH_JITTER, FRESH_SEED, HELDOUT_CASES, ICT_CASES
    from framework.synth import STYLE_PRESETS

    others = ICT_CASES + HELDOUT_CASES
    assert not {c.identity for c in FRESH_CASES} & {c.identity for c in others}
    assert not {c.name for c in FRESH_CASES} & {c.name for c in others}
    assert {c.preset for c in FRESH_CASES} <= set(STYLE_PRESETS) and len({c.preset for c in FRESH_CASES}) == 4
    assert FRESH_SEED != 0 and 0.2 < FRESH_JITTER < 0.35 + 1e-9


def test_realistic_rig_weights_spread_as_its_jitter_says(demo):
    _, t, gt = demo
    ratios = []
    for seed in range(3):
        _, key = realistic_rig(t, gt, "vroid", seed=seed, jitter=0.35)
        ratios += [w / RIG_RECIPES["vroid"][c][n] for c, ws in key.items() for n, w in ws.items()]
    ratios = np.array(ratios)
    assert ratios.min() >= 0.65 - 1e-9 and ratios.max() <= 1.35 + 1e-9
    assert (ratios < 0.8).any() and (ratios > 1.2).any()   # beyond the default cases' 0.2


def test_a_sparse_recipe_from_the_normal_equations_is_the_sparse_fit_and_keeps_its_limit():
    """sparse_gram_fit sees only A^T A, A^T b and |b|^2 and picks what sparse_nonneg_fit picks on A
    itself; a rig shape made of 2 of 8 shapes comes back as those 2 at their weights, and the
    unmixing with ``max_shapes`` gives every recipe at most that many shapes."""
    rng = np.random.default_rng(3)
    A = rng.standard_normal((300, 8))
    b = A[:, 2] * 0.7 + A[:, 5] * 0.4
    c = sparse_gram_fit(A.T @ A, A.T @ b, float(b @ b), max_atoms=4)
    np.testing.assert_allclose(c, sparse_nonneg_fit(A, b, 4), atol=1e-9)
    assert set(np.nonzero(c)[0]) == {2, 5}
    np.testing.assert_allclose(c[[2, 5]], [0.7, 0.4], atol=1e-9)
    G = rng.standard_normal((6, 40, 3))
    R = np.stack([G[[0, 1, 2]].sum(0), G[[3, 4, 5]].sum(0) + 0.1 * rng.standard_normal((40, 3))])
    _, W = unmix_rig(G, R, np.ones((6, 40)), max_shapes=2)
    assert ((W > 0).sum(1) <= 2).all()
    _, W = unmix_rig(G, R, np.ones((6, 40)))
    assert ((W > 1e-6).sum(1) >= 3).all()


def test_unmixing_changes_a_shape_at_most_by_its_limit():
    rng = np.random.default_rng(4)
    G0 = rng.normal(size=(3, 20, 3))
    D = rng.normal(size=(3, 20, 3))
    D *= (np.array([0.1, 0.5, 2.0]) * np.linalg.norm(G0.reshape(3, -1), axis=1)
          / np.linalg.norm(D.reshape(3, -1), axis=1))[:, None, None]        # changes of 10%, 50%, 200%
    G, change = limit_change(G0, G0 + D, 0.3)
    np.testing.assert_allclose(change, [0.1, 0.3, 0.3])
    np.testing.assert_allclose(G[0], G0[0] + D[0])                           # below the limit: as it was
    np.testing.assert_allclose(G[2], G0[2] + 0.15 * D[2])                    # shrunk along its change
    _, change = limit_change(G0, G0 + D, 0.0)                                # 0: no limit
    np.testing.assert_allclose(change, [0.1, 0.5, 2.0])


@needs_shared
def test_benchmark_cases_take_the_source_asked_for(tmp_path):
    """build_cases(source="mpfb"): every case's source is the MakeHuman head and its artist's shapes
    (no MPFB target case then); an unknown source is refused by name."""
    from framework.benchmark import HELDOUT_CASES, build_cases
    from framework.io import load_character

    paths = build_cases(SHARED, tmp_path, n_frames=20, cases=HELDOUT_CASES[:1], rigs=(), source="mpfb")
    assert [p.name for p in paths] == [HELDOUT_CASES[0].name]
    src = load_character(paths[0] / "source")
    assert src.n_vertices == 4409 and "eyeBlinkLeft" in src.blendshapes
    with pytest.raises(ValueError, match="unknown benchmark source 'x'"):
        build_cases(SHARED, tmp_path / "x", cases=(), source="x")


@needs_shared
def test_benchmark_cases_take_the_rig_kinds_asked_for(tmp_path):
    """build_cases(rigs=("mmd",)), as ``examples/benchmark.py --rigs mmd`` builds them: besides the
    full-rig case, an MMD rig given (its morphs by their Japanese names, framework.rigs.MMD) and
    a performance made with it; an MMD rig is no VRChat rig: its artist's sizes are drawn apart."""
    import json

    from framework.benchmark import HELDOUT_CASES, build_cases
    from framework.io import load_character
    from framework.rigs import MMD

    paths = build_cases(SHARED, tmp_path, n_frames=20, cases=HELDOUT_CASES[:1], mpfb=False, rigs=("mmd",))
    name = HELDOUT_CASES[0].name
    assert [p.name for p in paths] == [name, f"{name}_mmd", f"{name}_mmd_anim"]
    info = json.loads((paths[1] / "case.json").read_text())
    assert info["rig"] == "mmd" and info["given"] == "rig" and info["controllers"] == len(MMD)
    rigged = load_character(paths[1] / "target")
    assert set(rigged.rig) == set(MMD) and rigged.blendshapes == {}
    anim = load_character(paths[2] / "target")
    assert anim.rig == {} and anim.animation.shape[0] == 20
    vrchat = build_cases(SHARED, tmp_path / "v", n_frames=20, cases=HELDOUT_CASES[:1], mpfb=False, rigs=("vrchat",))
    a = np.asarray(rigged.rig["まばたき"], np.float64) - rigged.neutral
    b = np.asarray(load_character(vrchat[1] / "target").rig["Blink"], np.float64) - rigged.neutral
    assert np.abs(a - b).max() > 1e-3 * np.abs(b).max()           # the same recipe, another artist's size


@needs_shared
def test_a_benchmark_seed_changes_the_cases_draws_not_their_head(tmp_path):
    """build_cases(seed=FRESH_SEED), as ``--fresh`` builds its set: the same identity and mesh, other
    random draws (the hidden rig's weights, so the animation); seed 0 (the other sets) is repeatable."""
    from framework.benchmark import FRESH_CASES, FRESH_SEED, build_cases
    from framework.io import load_character

    spec = FRESH_CASES[:1]
    a, b, c = (load_character(build_cases(SHARED, tmp_path / d, n_frames=20, cases=spec, mpfb=False, rigs=(),
                                          seed=sd)[0] / "target") for d, sd in (("a", 0), ("b", FRESH_SEED), ("c", 0)))
    np.testing.assert_array_equal(a.neutral, b.neutral)
    np.testing.assert_array_equal(a.animation, c.animation)
    motion = np.abs(a.animation - a.neutral).mean()
    assert np.abs(a.animation - b.animation).mean() > 0.3 * motion


def test_a_performances_controllers_are_recovered_at_their_size():
    """Frames that are non-negative mixes of 7 controllers (one of them the sum of two others, as
    VRoid's Fcl_ALL_Joy of its parts): the 6 that are extreme rays come back, each at the largest
    weight a frame shows it alone with (1.0 here, whatever frame was chosen); the sum is not one
    of them. Frames that are not a few controllers' mixes give None."""
    from plugins.backends.rig_regions import performance_controllers

    rng = np.random.default_rng(3)
    P = 900
    C = np.abs(rng.normal(size=(6, P))) * (rng.random((6, P)) < 0.3)   # six overlapping regions
    C = np.vstack([C, C[0] + C[1]])                                     # a sum of two: not a ray
    n = 400
    W = np.zeros((n, 7))
    for i in range(n):
        k = rng.integers(1, 4)
        W[i, rng.choice(7, k, replace=False)] = rng.uniform(0.2, 0.9, k)
    for j in range(6):
        W[j] = 0
        W[j, j] = 1.0                                                   # each ray once at full weight, alone
    F = W @ C
    ids, size = performance_controllers(F, sketch=256)
    assert len(ids) == 6
    Cn = C / np.linalg.norm(C, axis=1, keepdims=True)
    got = F[ids] * size[:, None]
    match = [int(np.argmax(Cn @ g)) for g in got]
    assert sorted(match) == list(range(6))
    for j, g in zip(match, got):
        np.testing.assert_allclose(g, C[j], atol=1e-6 * np.abs(C).max())
    assert performance_controllers(rng.normal(size=(300, 500)), max_atoms=20) is None


def test_a_short_dense_performance_is_not_a_rigs_mixes_and_a_range_of_motion_is():
    """120 frames of 12 controllers, about 4 at once: 94 of the frames are extreme rays, most of
    them and far more than the frames' rank (12), so the "controllers" would be frames that show
    none alone: None (the frames are the rig). A range of motion, each controller alone in a frame
    of its own, needs every frame but no more than the rank: all 12 come back at their size."""
    from plugins.backends.rig_regions import performance_controllers

    rng = np.random.default_rng(5)
    C = np.abs(rng.normal(size=(12, 600))) * (rng.random((12, 600)) < 0.3)
    F = np.clip(rng.uniform(-1.5, 1.0, (120, 12)), 0, 1) @ C
    assert len(performance_controllers(F, sketch=256, most=2.0)[0]) == 94          # the rule off
    assert performance_controllers(F, sketch=256) is None
    assert performance_controllers(F, sketch=256, per_rank=8.0) is not None        # 94 < 8 x 12
    ids, size = performance_controllers(C, sketch=256)
    assert sorted(ids.tolist()) == list(range(12)) and np.allclose(size, 1.0)


def test_the_lazy_search_for_a_performances_controllers_chooses_as_refitting_every_frame_does():
    """performance_controllers refits only the frames whose last residual could still be the worst
    (a residual only falls as frames join): on random cones it picks the same frames, in the same
    order, as the plain greedy that refits every frame each round (written out here), and sizes
    them alike."""
    from scipy.optimize import nnls

    from plugins.backends.hybrid import explained_share
    from plugins.backends.rig_regions import performance_controllers

    def plain(F, tol=0.05):
        Y = F / np.linalg.norm(F, axis=1, keepdims=True)
        chosen = [int(np.argmax(np.linalg.norm(F, axis=1)))]
        while True:
            r = np.sqrt(np.clip(1.0 - explained_share(Y[chosen], Y), 0.0, None))
            if r.max() < tol:
                return chosen
            chosen.append(int(np.argmax(r)))

    rng = np.random.default_rng(11)
    for K, P, n in ((9, 300, 500), (15, 400, 700)):
        C = np.abs(rng.normal(size=(K, P))) * (rng.random((K, P)) < 0.4)
        W = rng.uniform(0.1, 1.0, (n, K)) * (rng.random((n, K)) < 3.0 / K)
        W[:K] += np.eye(K)                                           # each controller shown alone once
        F = W @ C + 1e-3 * np.abs(rng.normal(size=(n, P)))           # no two residuals tie
        F = F[np.linalg.norm(F, axis=1) > 0.05 * np.linalg.norm(F, axis=1).max()]
        want = plain(F)
        ids, size = performance_controllers(F, sketch=10 ** 6, max_atoms=100)
        assert len(want) > K // 2
        assert set(ids.tolist()) <= set(want) and ids.tolist() == [i for i in want if i in set(ids.tolist())]
        A = F[ids].T
        ref = np.ones(len(ids))
        for y in F:                                                  # sized as the docstring says
            c = nnls(A, y)[0]
            alone = c * np.linalg.norm(A, axis=0) >= 0.97 * np.linalg.norm(y)
            ref = np.where(alone & (c > ref), c, ref)
        np.testing.assert_allclose(size, ref, rtol=1e-6)


def test_a_recovered_controller_that_closes_one_eye_alone_is_its_blink_at_its_size():
    """Of the controllers recovered from a performance, the blink takes the one that, on its eye's
    half, moves mostly inside the blink's region and as the transfer does there, at its own size:
    not one that also moves the mouth (even if its eye part matches better), not one that moves the
    lid across the transfer's motion; the other eye, with none that qualifies, gets none."""
    V = 100
    x_left = np.zeros(V)
    x_left[:50] = 1.0                                   # vertices 0-49: the character's left (+x)
    halves = {"+x": x_left, "-x": 1.0 - x_left}
    eye, mouth = np.zeros((V, 3)), np.zeros((V, 3))
    eye[:10, 1] = -1.0                                  # the left lid closes (down)
    mouth[20:40, 0] = 1.0                               # a mouth corner, on the same half
    mask = np.zeros(V)
    mask[:12] = 1.0
    w = np.sqrt(mask)[:, None]
    G = np.stack([eye, -np.roll(eye, 50, axis=0)])      # the transfers: left blink, right blink
    fits = {"eyeBlinkLeft": dict(k=0, w=w, gb=float(((eye * w) ** 2).sum())),
            "eyeBlinkRight": dict(k=1, w=np.roll(w, 50, axis=0), gb=float(((eye * w) ** 2).sum()))}
    sideways = np.zeros((V, 3))
    sideways[:10, 0] = 3.0
    lid = eye.copy()
    lid[:10, 2] = 0.2                                   # not quite the transfer's direction: cosine 0.98
    R = np.stack([2.0 * lid, 3.0 * eye + 2.0 * mouth, sideways, 0.5 * mouth])
    rr = create("backend", "rig_regions")
    got = rr._recovered_blink(fits, ["c1", "c2", "c3", "c4"], R, halves, G)
    assert set(got) == {"eyeBlinkLeft"}
    what, part, cos, along = got["eyeBlinkLeft"]
    assert what == "c1 (left half)" and abs(cos - 1 / np.sqrt(1.04)) < 1e-9
    np.testing.assert_allclose(part, 2.0 * lid * x_left[:, None])
    assert abs(along - 2.0) < 1e-9                                # its size: 2 x the transfer's
    assert rr._recovered_blink(fits, ["c2"], R[1:2], halves, G) == {}   # 3/4 of its motion on the mouth
    strict = create("backend", "rig_regions", named_min_cos=0.999)
    assert strict._recovered_blink(fits, ["c1"], R[:1], halves, G) == {}


def test_another_artists_performance_takes_its_blinks_from_the_recovered_controllers(demo_vroid, tmp_path):
    """Where the transfers explain the recovered controllers poorly (``calibrate`` raised so the
    threshold scale falls to 0.60, as with another artist's source) the frames are the rig and no
    controller sizes a shape; the recovered controllers that close one eye still make the blinks, at
    their own size (in process, before the folders' round trip: 1.55 x the transfer's, eyeBlinkLeft
    0.364 -> 0.020, eyeBlinkRight 0.381 -> 0.053, the per-shape mean 0.359 -> 0.346), every other
    shape as it was, and the command line and the sources say where they came from."""
    import json

    from framework.dataset import sample_rig
    from framework.io import load_shapes, save_character_folder
    from test_pipeline import run_cli

    s, t, truth, _ = demo_vroid
    perf = t.replace(rig={}, animation=sample_rig(t, 1200, seed=4, shapes="rig").frames)
    save_character_folder(s, tmp_path / "source")
    save_character_folder(perf, tmp_path / "target")
    runs = {}
    for arm, extra in (("on", []), ("off", ["backend.recovered_blinks=false"])):
        p = run_cli(f"source.path={tmp_path / 'source'}", f"target.path={tmp_path / 'target'}",
                    f"output_dir={tmp_path / arm}", "backend=rig_regions", "backend.calibrate=1.6",
                    "tracking=none", *extra)
        runs[arm] = (p, json.loads((tmp_path / arm / "metrics.json").read_text())["report"],
                     load_shapes(tmp_path / arm / "blendshapes", t))
    p, rep, out_on = runs["on"]
    _, rep_off, out_off = runs["off"]
    assert rep["rig/kind"] == "animation frames" and rep["rig/recovered_threshold_scale"] <= SHARE_FROM
    assert set(rep["rig/named"]) == {"eyeBlinkLeft", "eyeBlinkRight"} and rep_off["rig/named"] == {}
    assert rep["rig/blinks_from"] == "recovered controllers that close one eye alone"
    assert "recovered from the performance (it closes that eye alone)" in rep["sources"]["eyeBlinkLeft"]
    line = next(x for x in p.stdout.splitlines() if "the artist's blinks, from" in x)
    assert "recovered from its performance that close one eye alone" in line and "eyeBlinkRight = " in line
    # another artist's rig: the shapes it does not make move as far as the transfers are trusted
    k, down = rep["rig/size_trust"], rep["rig/sized_down"]
    assert k == rep["rig/threshold_scale"] and down and all(k - 1e-4 <= v < 1 for v in down.values())
    line = next(x for x in p.stdout.splitlines() if "another artist's rig:" in x)
    assert f"{len(down)} shapes" in line and f"threshold scale {k:.2f}" in line, line
    e_on, e_off = (evaluate(o, truth, t) for o in (out_on, out_off))
    for n in ("eyeBlinkLeft", "eyeBlinkRight"):
        assert e_on["per_shape"][n]["rel"] < e_off["per_shape"][n]["rel"] - 0.1, (n, e_on["per_shape"][n], e_off["per_shape"][n])
    assert e_on["summary"]["all"]["rel_mean"] < e_off["summary"]["all"]["rel_mean"]
    others = [n for n in e_on["per_shape"] if not n.startswith("eyeBlink")]
    diff = {n: abs(e_on["per_shape"][n]["rel"] - e_off["per_shape"][n]["rel"]) for n in others}
    assert max(diff.values()) < 1e-9, sorted(diff.items(), key=lambda x: -x[1])[:3]


def test_a_performance_alone_gives_its_rig_back(demo_vroid, demo_vroid_result, tmp_path):
    """The demo target with only a performance of its VRoid rig (`python run.py
    backend=rig_regions`): the controllers are recovered from the frames, the log says so, and the
    shapes come as close to the truth as with the rig given, closer than with the frames themselves
    as the rig (which never size a shape: the transfer's blink onto this target stays short).
    Per-shape means: recovered 0.235, frames 0.279, given 0.221 (0.239 with ``share_by=motion
    recipe_size=false``)."""
    import json

    from framework.dataset import sample_rig
    from framework.io import load_shapes, save_character_folder
    from test_pipeline import run_cli

    s, t, truth, _ = demo_vroid
    _, _, given = demo_vroid_result
    perf = t.replace(rig={}, animation=sample_rig(t, 1200, seed=4, shapes="rig").frames)
    save_character_folder(s, tmp_path / "source")
    save_character_folder(perf, tmp_path / "target")
    p = run_cli(f"source.path={tmp_path / 'source'}", f"target.path={tmp_path / 'target'}",
                f"output_dir={tmp_path / 'out'}", "backend=rig_regions", "tracking=none")
    rep = json.loads((tmp_path / "out" / "metrics.json").read_text())["report"]
    assert rep["rig/kind"] == "controllers recovered from the animation" and rep["rig/sized_by_controllers"]
    assert 0 < rep["rig/atoms"] <= 2 * len(t.rig) and rep["rig/grown"]
    assert f"the target's rig: {rep['rig/atoms']} controllers recovered from its animation" in p.stdout
    sources = json.loads((tmp_path / "out" / "shape_sources.json").read_text())
    assert any(" from controller " in v for v in sources.values())
    out = load_shapes(tmp_path / "out" / "blendshapes", t)
    frames = create("backend", "rig_regions", recover_controllers=False)
    out_f = frames.transfer(s, perf)
    assert frames.report_["rig/kind"] == "animation frames" and frames.report_["rig/grown"] == {}
    same_rules = create("backend", "rig_regions", share_by="motion", recipe_size=False).transfer(s, t)
    err = {k: evaluate(x, truth, t)["summary"]["all"]["rel_mean"] for k, x in
           (("recovered", out), ("frames", out_f), ("given", given), ("given, same rules", same_rules))}
    assert err["recovered"] < err["frames"] - 0.01, err
    # recovered controllers share growth by motion only (their sizes are estimates): as close as the
    # given rig sized by the rules before the region rule and the recipes (0.235 vs 0.239); the
    # given rig with both is closer still
    assert err["recovered"] < err["given, same rules"] + 0.01, err
    assert err["given"] < err["given, same rules"] - 0.01, err


def test_a_performance_beside_the_targets_own_blinks_is_still_its_rig(demo_vroid, tmp_path):
    """A target with a performance and two ARKit blinks of its own (no controllers), through
    `python run.py ... backend=rig_regions`: the performance's controllers are recovered as
    without the blinks, the blinks join them, stay as the artist made them, and the log says what
    they gave. Before, the two blinks were the whole rig and the performance was dropped (the
    anime head's VRoid performance 0.236 -> 0.307 over the other shapes). Measured on the demo:
    0.2328 with both, 0.2375 with the performance alone, 0.2737 with the blinks alone."""
    import json

    from framework.dataset import sample_rig
    from framework.io import load_shapes, save_character_folder
    from test_pipeline import run_cli

    s, t, truth, _ = demo_vroid
    kept = ("eyeBlinkLeft", "eyeBlinkRight")
    frames = sample_rig(t, 600, seed=4, shapes="rig").frames
    own = {n: truth[n] for n in kept}
    both = t.replace(rig={}, animation=frames, blendshapes=own)
    save_character_folder(s, tmp_path / "source")
    save_character_folder(both, tmp_path / "target")
    p = run_cli(f"source.path={tmp_path / 'source'}", f"target.path={tmp_path / 'target'}",
                f"output_dir={tmp_path / 'out'}", "backend=rig_regions", "tracking=none")
    rep = json.loads((tmp_path / "out" / "metrics.json").read_text())["report"]
    out = load_shapes(tmp_path / "out" / "blendshapes", t)
    for n in kept:
        np.testing.assert_allclose(out[n], truth[n], atol=2e-5)          # as the OBJ writes them
    assert "the target's own ARKit shapes, kept as the artist made them, claim the controllers" in p.stdout
    assert "eyeBlinkLeft (x1." in p.stdout, p.stdout
    err = {"both": (_others_error(out, truth, t, kept)[0], rep["rig/kind"], rep["rig/atoms"])}
    for label, tt in (("performance", t.replace(rig={}, animation=frames)),
                      ("blinks alone", t.replace(rig={}, animation=None, blendshapes=own))):
        rr = create("backend", "rig_regions")
        err[label] = (_others_error(rr.transfer(s, tt), truth, t, kept)[0], rr.report_["rig/kind"],
                      rr.report_["rig/atoms"])
    assert err["both"][1] == err["performance"][1] == "controllers recovered from the animation", err
    assert err["both"][2] == err["performance"][2] + 2, err
    assert err["both"][0] < err["performance"][0] + 0.005, err
    assert err["both"][0] < err["blinks alone"][0] - 0.02, err


def test_the_rig_slides_the_registration_per_rig_and_the_classical_transfers_keep_theirs(demo, demo_vroid,
                                                                                         demo_vroid_result):
    """``rig_regions`` registers with the target's motions (``motion_registration``): one mesh
    with two rigs gets two refinements (each kept for its rig, the landmark registration under
    them the same), the slid registration explains the rig better than the landmarks' and its
    shapes err less than the same backend's on the landmark registration; deformation transfer,
    as the literature makes it, does not slide."""
    from plugins.backends.correspondence import register_pair

    s, t_vroid, truth, _ = demo_vroid
    t_vrchat = realistic_rig(demo[1], truth, "vrchat", seed=0, jitter=0.0)[0].replace(animation=None)
    base = register_pair(s, t_vroid)
    by_vroid = register_pair(s, t_vroid, motion=True)
    by_vrchat = register_pair(s, t_vrchat, motion=True)
    assert "motion/explained" not in base.report
    np.testing.assert_array_equal(register_pair(s, t_vrchat).registered, base.registered)
    for reg in (by_vroid, by_vrchat):
        assert reg.report["motion/rounds"] >= 1
        assert reg.report["motion/explained"] > reg.report["motion/explained_start"] >= reg.report["motion/min_explained"]
        assert 0 < reg.report["motion/slide"] < 0.01
    assert np.abs(by_vroid.registered - by_vrchat.registered).max() > 1e-4 * t_vroid.diagonal
    assert register_pair(s, t_vroid, motion=True) is by_vroid                  # cached per rig
    dt_shapes, rr, result = demo_vroid_result
    assert rr.report_["registration/motion/rounds"] == by_vroid.report["motion/rounds"]
    dt = create("backend", "deformation_transfer")
    again = dt.transfer(s, t_vroid)
    assert not any("motion" in k for k in dt.report_)
    np.testing.assert_array_equal(again["jawOpen"], dt_shapes["jawOpen"])
    still = create("backend", "rig_regions", motion_registration=False).transfer(s, t_vroid)
    slid, kept = (evaluate(x, truth, t_vroid)["summary"]["all"]["rel_mean"] for x in (result, still))
    assert slid < kept, (slid, kept)


def test_rig_shapes_far_below_the_rest_are_not_expressions():
    """The shares the transfers explain: three far below a tight rig are left out; an artist's rig,
    spread from 0.25 to 0.91, loses none, nor does one whose median is 0.8 its shape at 0.22 (the
    MakeHuman source's Fcl_BRW_Sorrow on a held-out head: another artist's brow, not a fang); a
    tight rig keeps its least explained (0.95 about 0.97: many deviations, but not 0.3 below), and a
    third of it low is the rig, not outliers."""
    tight = np.r_[np.linspace(0.95, 0.99, 18)]
    assert not_expressions(tight) == []
    assert not_expressions(np.r_[tight, 0.07, 0.04, 0.03]) == [18, 19, 20]
    assert not_expressions(np.r_[tight[:6], 0.1, 0.1, 0.1]) == []           # 3 of 9: more than a quarter
    assert not_expressions(np.r_[tight, 0.3]) == [18]
    other = np.r_[np.linspace(0.7, 0.9, 33), 0.22]
    assert np.median(other) < 0.9 and not_expressions(other) == [] and not_expressions(other + 0.15) == [33]
    artist = np.linspace(0.25, 0.91, 34)
    assert not_expressions(artist) == [] and not_expressions(np.r_[artist, 0.05]) == []
    assert not_expressions([0.9, 0.1, 0.9]) == []                            # too few to tell


def test_a_vroid_rigs_fangs_are_left_out_and_do_not_make_it_another_artists(demo_vroid, demo_vroid_result):
    """A VRoid face's fang bumps are no expression: counted in, the transfers explain the rig as
    another artist's (threshold scale 0.95 where it was 1) and the shapes are worse (0.197 -> 0.214
    per shape); left out (explained 0.04-0.10) of the rig, the registration's slide and hybrid's
    wrap share, the threshold scale, the share and the error are the plain rig's."""
    s, t, truth, _ = demo_vroid
    _, rr, out = demo_vroid_result
    fanged = with_fangs(t)
    assert set(fanged.rig) - set(t.rig) == set(FANGS)
    on = create("backend", "rig_regions")
    got = on.transfer(s, fanged)
    assert set(on.report_["rig/not_expressions"]) == {"Fcl_MTH_SkinFung", "Fcl_MTH_SkinFung_L", "Fcl_MTH_SkinFung_R"}
    assert max(on.report_["rig/not_expressions"].values()) < 0.5
    assert on.report_["rig/threshold_scale"] == pytest.approx(rr.report_["rig/threshold_scale"], abs=0.01)
    assert on.report_["hybrid/left_out"] == 3 and rr.report_["hybrid/left_out"] == 0
    assert on.report_["hybrid/wrap_share"] == rr.report_["hybrid/wrap_share"]
    assert on.report_["hybrid/evidence"] == rr.report_["hybrid/evidence"] + ", 3 left out as no expressions"
    off = create("backend", "rig_regions", drop_outliers=False)
    kept = off.transfer(s, fanged)
    assert "rig/not_expressions" not in off.report_
    assert off.report_["rig/threshold_scale"] < rr.report_["rig/threshold_scale"] - 0.03
    e = {k: evaluate(x, truth, t)["summary"]["all"]["rel_mean"] for k, x in (("plain", out), ("left out", got),
                                                                              ("counted", kept))}
    assert abs(e["left out"] - e["plain"]) < 0.002, e
    assert e["counted"] > e["left out"] + 0.01, e


def test_add_fangs_makes_a_case_whose_fangs_the_cli_leaves_out_and_says_so(demo_vroid, tmp_path):
    """examples/add_fangs.py copies a case with the three fangs in its target's rig; run.py on it
    leaves them out of the rig and of the registration's slide, says so in one line each, and
    reports their shares; a case without rig controllers is refused."""
    import json
    import subprocess
    import sys

    from framework.io import load_character

    mod = _demo_case_and_example(demo_vroid, tmp_path, "add_fangs")
    cases, out = tmp_path / "cases", tmp_path / "fangs"
    assert mod.main(["--cases", str(cases), "--out", str(out), "demo_vroid"]) == 0
    t = load_character(out / "demo_vroid" / "target")
    assert set(FANGS) <= set(t.rig) and len(t.rig) == len(demo_vroid[1].rig) + 3
    assert json.loads((out / "demo_vroid" / "case.json").read_text())["fangs"] is True
    case = out / "demo_vroid"
    p = subprocess.run([sys.executable, str(REPO / "run.py"), f"source.path={case / 'source'}",
                        f"target.path={case / 'target'}", f"output_dir={tmp_path / 'run'}", "backend=rig_regions",
                        "tracking=none"], capture_output=True, text=True, timeout=900, cwd=REPO)
    assert p.returncode == 0, p.stderr[-2000:]
    line = next(x for x in p.stdout.splitlines() if "left out of the rig, not expressions" in x)
    assert all(f in line for f in FANGS) and "backend.drop_outliers=false" in line, line
    assert "registration: 3 rig shapes left out as no expressions" in p.stdout
    rep = json.loads((tmp_path / "run" / "metrics.json").read_text())["report"]
    assert set(rep["rig/not_expressions"]) == set(FANGS) and rep["registration/motion/left_out"] == 3
    s, t0, truth, _ = demo_vroid
    from framework.benchmark import write_case
    write_case(cases / "no_rig", s, t0.replace(rig={}), truth, {})
    with pytest.raises(SystemExit):
        mod.main(["--cases", str(cases), "--out", str(out), "no_rig"])


@pytest.mark.slow
def test_add_body_puts_the_head_on_a_figure_that_the_cli_finds_the_face_of(demo_vroid, demo_vroid_result, tmp_path):
    """examples/add_body.py copies a case with its target's head inside one mesh with a torso and arms
    (its landmarks left out), the body in every rig shape and truth, unmoved; run.py finds the face
    where the rig moves and scores as the head alone does with its known landmarks (measured 0.200
    against 0.197 per shape; the body's vertices never move)."""
    import json
    import subprocess
    import sys

    from framework.benchmark import load_case

    s, t, truth, _ = demo_vroid
    mod = _demo_case_and_example(demo_vroid, tmp_path, "add_body")
    assert mod.main(["--cases", str(tmp_path / "cases"), "--out", str(tmp_path / "body"), "demo_vroid"]) == 0
    case = tmp_path / "body" / "demo_vroid_body"
    _, fig, fig_truth = load_case(tmp_path / "body", "demo_vroid_body")
    B = json.loads((case / "case.json").read_text())["body_vertices"]
    assert fig.n_vertices == t.n_vertices + B and fig.landmarks is None and sorted(fig.rig) == sorted(t.rig)
    np.testing.assert_allclose(fig.neutral[:t.n_vertices], t.neutral, atol=1e-5)
    for n in t.rig:
        np.testing.assert_allclose(fig.rig[n][t.n_vertices:], fig.neutral[t.n_vertices:], atol=0)
    for n in truth:
        np.testing.assert_allclose(fig_truth[n][:t.n_vertices], truth[n], atol=1e-5)
    run = tmp_path / "run"
    p = subprocess.run([sys.executable, str(REPO / "run.py"), f"source.path={case / 'source'}",
                        f"target.path={case / 'target'}", f"target.groundtruth={case / 'truth'}", f"output_dir={run}",
                        "backend=rig_regions", "tracking=none"], capture_output=True, text=True, timeout=900, cwd=REPO)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "found on renders of the part its shapes move" in p.stdout
    m = json.loads((run / "metrics.json").read_text())["summary"]["all"]
    alone = evaluate(demo_vroid_result[2], truth, t)["summary"]["all"]
    assert m["rel_mean"] < alone["rel_mean"] + 0.03, (m["rel_mean"], alone["rel_mean"])


def test_a_rigs_neutral_a_face_slider_and_a_copied_controller_change_nothing(demo_vroid, demo_vroid_result):
    """What real rigs carry beside their expressions: VRoid's ``Fcl_ALL_Neutral`` (moves nothing:
    no atom), a face-shape slider (the whole head 2% wider: left out as no expression) and a
    controller exported twice (it only repeats the evidence): the shapes err as the plain rig's.
    With only two controllers (too few to tell outliers), the one that moves nothing still breaks
    nothing."""
    s, t, truth, _ = demo_vroid
    _, rr, out = demo_vroid_result
    N = t.neutral.astype(np.float64)
    c = N.mean(0)
    rig = dict(t.rig, Fcl_ALL_Neutral=t.neutral.copy(), Fcl_ALL_Fat=(c + 1.02 * (N - c)).astype(np.float32),
               Fcl_EYE_Close_copy=t.rig["Fcl_EYE_Close"].copy())
    on = create("backend", "rig_regions")
    got = on.transfer(s, t.replace(rig=rig))
    assert set(on.report_["rig/not_expressions"]) == {"Fcl_ALL_Fat"}     # the neutral is no atom at all
    assert on.report_["rig/atoms"] == rr.report_["rig/atoms"] + 1         # the copy
    assert on.report_["rig/threshold_scale"] == pytest.approx(rr.report_["rig/threshold_scale"], abs=0.01)
    e = {k: evaluate(x, truth, t)["summary"]["all"]["rel_mean"] for k, x in (("plain", out), ("odd", got))}
    assert abs(e["odd"] - e["plain"]) < 0.005, e
    assert "Fcl_EYE_Close" in on.report_["sources"]["eyeBlinkLeft"]
    two = create("backend", "rig_regions")
    few = two.transfer(s, t.replace(rig={"Fcl_ALL_Neutral": t.neutral.copy(), "Fcl_EYE_Close": t.rig["Fcl_EYE_Close"]}))
    assert set(few) == set(out) and all(np.isfinite(v).all() for v in few.values())
    e_few = evaluate(few, truth, t)["summary"]["all"]
    assert e_few["rel_mean"] < 1.0 and e_few["cos_mean"] > 0.9, e_few


def test_size_evidence_reads_the_recipes_weights_against_the_truth(demo_vroid, demo_vroid_result, tmp_path):
    """rig_regions reports the largest weight any controller's recipe gives each shape, which
    shape the rig makes (explained at least the threshold-scaled ``explained_low``), and
    examples/size_evidence.py scores a shape moved s x as far exactly from its size and cosine
    (framework.evaluation.scaled_sq_error: a shape at the truth's size and direction errs 0 at
    s = 1, 1 at s = 0; at the least-squares s = cos / size sqrt(1 - cos^2)), a Left/Right shape at
    the smaller weight of the pair."""
    import json

    from framework.evaluation import scaled_sq_error, shape_metrics

    _, t_rig, _, _ = demo_vroid
    _, rr, _ = demo_vroid_result
    most = rr.report_["rig/recipe_most"]
    low = rr.report_["rig/threshold_scale"] * rr.explained_low
    assert len(most) >= 40
    for n, (w, by, e, made) in most.items():
        assert w >= 0.0 and by in t_rig.rig, (n, w, by)
        assert made == (e >= low), (n, e, low, made)
    assert any(made for *_, made in most.values()) and not all(made for *_, made in most.values())

    mod = _example("size_evidence")
    err = lambda f, m: float(np.sqrt(scaled_sq_error(m["size"], m["cos"], f)))  # noqa: E731
    rng = np.random.default_rng(1)
    t = rng.normal(size=(40, 3))
    N = np.zeros_like(t)
    m = shape_metrics(t, t, N, 1.0)
    assert err(1.0, m) == pytest.approx(0.0, abs=1e-6)
    assert err(0.0, m) == pytest.approx(1.0)
    p = t + 0.5 * rng.normal(size=t.shape)
    m = shape_metrics(p, t, N, 1.0)
    s = m["cos"] / m["size"]
    assert err(s, m) == pytest.approx(np.sqrt(1 - m["cos"] ** 2), rel=1e-6)
    assert err(s, m) == pytest.approx(np.linalg.norm(s * p - t) / np.linalg.norm(t), rel=1e-6)
    assert err(1.0, m) == pytest.approx(m["rel"], rel=1e-6)

    run = tmp_path / "case_a" / "rig_regions"
    run.mkdir(parents=True)
    per = {n: {"cos": 0.9, "size": 1.5, "rel": 0.6} for n in ("mouthSmileLeft", "mouthSmileRight", "jawOpen")}
    rep = {"rig/recipe_most": {"mouthSmileLeft": [0.8, "A", 0.9, True], "mouthSmileRight": [0.5, "B", 0.9, True],
                               "jawOpen": [1.2, "A", 0.95, True]},
           "rig/grown": {"jawOpen": 1.1}, "rig/threshold_scale": 0.8}
    (run / "metrics.json").write_text(json.dumps({"report": rep, "per_shape": per}))
    rows = {r.shape: r for r in mod.recipe_rows(tmp_path)}
    assert rows["mouthSmileLeft"].weight == rows["mouthSmileRight"].weight == 0.5   # the pair's smaller weight
    assert rows["jawOpen"].grown is True and rows["jawOpen"].weight == 1.2          # grown: left out of the rule
    assert rows["mouthSmileLeft"].wanted == pytest.approx(0.6) and rows["jawOpen"].scale == 0.8
