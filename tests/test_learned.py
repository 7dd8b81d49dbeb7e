"""The learned parts on known cases: exact PCA, pair mining with a known answer, the latent
pipeline end to end, and the rig dictionary's side-awareness."""
import numpy as np
import pytest

from framework.dataset import sample_rig
from framework.interfaces import FrameSet
from framework.registry import create, load_plugins

load_plugins()


def test_pca_with_offsets_is_exact_at_the_rigs_rank(demo):
    s, _, _ = demo
    names = list(s.blendshapes)[:10]
    ch = s.replace(blendshapes={n: s.blendshapes[n] for n in names})
    X = sample_rig(ch, 200, seed=1).frames
    ext = create("extractor", "pca", latent_dim=10)
    ext.features = create("features", "offsets")
    ext.fit(X, ch)
    back = ext.decode(ext.encode(X))
    assert np.abs(back - X).max() < 1e-4 * ch.diagonal
    low = create("extractor", "pca", latent_dim=4)
    low.features = create("features", "offsets")
    low.fit(X, ch)
    assert np.abs(low.decode(low.encode(X)) - X).max() > 1e-3 * ch.diagonal


def test_landmark_miner_recovers_a_known_matching(demo):
    s, _, _ = demo
    X = sample_rig(s, 300, seed=2).frames
    perm = np.random.default_rng(0).permutation(len(X))
    pairs = create("miner", "landmark", n_pairs=0).mine(FrameSet(s, X), FrameSet(s, X[perm]))
    assert len(pairs) == 300
    # target frame j shows source frame perm[j]
    correct = np.mean(perm[pairs.target] == pairs.source)
    assert correct > 0.9, correct
    assert pairs.report["pairs"] == 300 and len(pairs.report["histogram_counts"]) == 10


def test_landmark_miner_threshold_and_budget(demo):
    s, t, _ = demo
    fs, ft = sample_rig(s, 200, seed=0).frames, sample_rig(t, 200, seed=1).frames
    few = create("miner", "landmark", n_pairs=50).mine(FrameSet(s, fs), FrameSet(t, ft))
    assert len(few) == 50
    allp = create("miner", "landmark", n_pairs=0).mine(FrameSet(s, fs), FrameSet(t, ft))
    assert few.distance.max() <= np.sort(allp.distance)[49] + 1e-6
    with pytest.raises(RuntimeError, match="no pair under threshold"):
        create("miner", "landmark", threshold=1e-9).mine(FrameSet(s, fs[1:]), FrameSet(t, ft[1:]))


@pytest.mark.slow
def test_latent_vae_pipeline_end_to_end(demo):
    s, t, gt = demo
    s = s.replace(blendshapes={n: s.blendshapes[n] for n in ["jawOpen", "eyeBlinkLeft", "mouthSmileLeft"]})
    b = create("backend", "latent", n_frames=90)
    b.use_components({"features": create("features", "dr"),
                      "extractor": create("extractor", "vae", epochs=2, conv_channels=[8, 4, 1], hidden=32,
                                          lr=1e-3),
                      "converter": create("converter", "mlp", epochs=5, lr=1e-3),
                      "miner": create("miner", "landmark", n_pairs=60)})
    logged = []
    b.log = lambda k, v, step=None: logged.append(k)
    out = b.transfer(s, t)
    assert set(out) == {"jawOpen", "eyeBlinkLeft", "mouthSmileLeft"}
    assert all(x.shape == (t.n_vertices, 3) and np.isfinite(x).all() for x in out.values())
    assert b.report_["miner/pairs"] == 60 and b.report_["frames/source"] == 90
    assert any(k.startswith("vae/") for k in logged) and "converter/mse" in logged
    # expressions go through the fitted spaces (no second training): the neutral maps to the neutral
    ex = b.transfer_expressions(s, t, {"rest": s.neutral, "jaw": s.blendshapes["jawOpen"]})
    np.testing.assert_allclose(ex["rest"], t.neutral, atol=1e-5 * t.diagonal)
    np.testing.assert_allclose(ex["jaw"], out["jawOpen"], atol=1e-4 * t.diagonal)


def test_rig_dictionary_improves_on_its_prior_and_keeps_sides(demo):
    s, t, gt = demo
    names = ["eyeBlinkLeft", "eyeBlinkRight", "jawOpen", "mouthSmileLeft", "mouthSmileRight", "browInnerUp"]
    src = s.replace(blendshapes={n: s.blendshapes[n] for n in names})
    from framework.evaluation import evaluate

    dt = create("backend", "deformation_transfer").transfer(src, t)
    rd_backend = create("backend", "rig_dictionary", n_frames=400)
    rig = {f"c{k}": gt[n] for k, n in enumerate(names)}
    rd = rd_backend.transfer(src, t.replace(rig=rig))
    e_dt = evaluate(dt, gt, t)["summary"]["all"]["rel_mean"]
    e_rd = evaluate(rd, gt, t)["summary"]["all"]["rel_mean"]
    assert e_rd < e_dt, (e_rd, e_dt)
    # a rig that only blinks both eyes together cannot teach a one-sided blink to blink both
    both = gt["eyeBlinkLeft"] + gt["eyeBlinkRight"] - t.neutral
    tied = {"blink": both, "jaw": gt["jawOpen"], "smile": gt["mouthSmileLeft"] + gt["mouthSmileRight"] - t.neutral,
            "brow": gt["browInnerUp"]}
    rd2 = create("backend", "rig_dictionary", n_frames=400).transfer(src, t.replace(rig=tied))
    right_eye = np.linalg.norm(gt["eyeBlinkRight"] - t.neutral, axis=1) > 0.2 * np.linalg.norm(
        gt["eyeBlinkRight"] - t.neutral, axis=1).max()
    moved_right = np.linalg.norm(rd2["eyeBlinkLeft"] - t.neutral, axis=1)[right_eye].mean()
    moved_left_truth = np.linalg.norm(gt["eyeBlinkLeft"] - t.neutral, axis=1).max()
    assert moved_right < 0.05 * moved_left_truth


@pytest.mark.parametrize("name", ["deformation_transfer", "rig_dictionary"])
def test_expression_transfer_of_weight_mixes(demo, name):
    from framework.expressions import mix

    s, t, gt = demo
    b = create("backend", name, **({"n_frames": 300} if name == "rig_dictionary" else {}))
    poses = {"smile": mix(s, {"mouthSmileLeft": 1.0}), "blink_half": mix(s, {"eyeBlinkLeft": 0.5})}
    out = b.transfer_expressions(s, t, poses)
    shapes = b.transfer(s, t)
    # a single shape at weight 1 transfers like the shape itself; half a shape moves about half as far
    np.testing.assert_allclose(out["smile"], shapes["mouthSmileLeft"], atol=2e-3 * t.diagonal)
    half = np.linalg.norm(out["blink_half"] - t.neutral)
    full = np.linalg.norm(shapes["eyeBlinkLeft"] - t.neutral)
    assert 0.35 < half / full < 0.65


def test_expressions_spec_errors(demo, tmp_path):
    from framework.errors import InputError
    from framework.expressions import load_expressions

    s, _, _ = demo
    assert set(load_expressions("emotions", s)) == {"happy", "sad", "angry", "surprised", "fearful", "disgusted"}
    bad = tmp_path / "x.json"
    bad.write_text('{"smirk": {"notAShape": 1}}')
    with pytest.raises(InputError, match="'notAShape' is not one of the source's ARKit shapes"):
        load_expressions(str(bad), s)
    with pytest.raises(InputError, match="no such file"):
        load_expressions(str(tmp_path / "missing"), s)


def test_feature_store_matches_the_features_and_halves_big_ones(demo):
    from framework.interfaces import FeatureStore
    from plugins.extractors.pca import feature_scaling

    s, _, _ = demo
    X = sample_rig(s, 40, seed=3).frames
    dr = create("features", "dr").fit(s, X)
    F = dr.forward(X)
    mean, scale = feature_scaling(F)
    full = FeatureStore(dr, X, s.neutral, chunk=16)            # 40 frames in three chunks
    assert full.dtype == np.float32 and full.data.shape == F.shape
    np.testing.assert_allclose(full.mean, mean, atol=1e-6)
    assert abs(full.scale - scale) < 1e-5 * scale
    np.testing.assert_allclose(full.normalized(slice(None)), (F - mean) / scale, atol=1e-4)
    half = FeatureStore(dr, X, s.neutral, half_above=0)         # float16 whatever the size
    assert half.dtype == np.float16 and half.nbytes * 2 == full.nbytes
    # deviations from the rest feature keep 11 bits of their own size: far below the VAE's error
    err = np.abs(half.normalized(slice(None)) - full.normalized(slice(None)))
    assert err.max() < 2e-3 * np.abs(full.normalized(slice(None))).max(), err.max()
    assert abs(half.scale - full.scale) < 1e-3 * full.scale


def test_vae_trains_on_a_float16_store_and_estimates_its_memory(demo):
    s, _, _ = demo
    X = sample_rig(s, 60, seed=4).frames
    kw = dict(epochs=2, conv_channels=[8, 4, 1], hidden=32, lr=1e-3, latent_dim=6)
    a = create("extractor", "vae", **kw).fit(X, s)
    h = create("extractor", "vae", **kw)
    h.half_precision_bytes = 0
    h.fit(X, s)
    assert a.codes_.shape == h.codes_.shape == (60, 6) and np.isfinite(h.codes_).all()
    # the same training from features that differ by float16 rounding: nearby codes, decodes alike
    assert np.abs(a.codes_ - h.codes_).max() < 0.05 * np.abs(a.codes_).max()
    np.testing.assert_allclose(h.decode(h.codes_[:5]), a.decode(a.codes_[:5]), atol=2e-3 * s.diagonal)
    # memory: the store halves past the threshold, the model grows with the vertices
    e = create("extractor", "vae", conv_channels=[64, 32, 32, 32, 1])
    small, big = e.memory_estimate(600, 26719, 9), e.memory_estimate(4800, 26719, 9)
    store32 = 4 * 600 * 26719 * 9
    assert big - small == 2 * 4800 * 26719 * 9 - store32  # 4,800 frames are held in float16
    assert 2.2e9 < e.memory_estimate(0, 26719, 9) < 2.7e9  # measured 2.40 GB: model, Adam, a batch


def test_long_animations_are_capped_evenly(demo):
    from framework.dataset import animation_frame_ids, character_frames

    ids = animation_frame_ids(4800, 600)
    assert len(ids) == 600 and ids[0] == 0 and ids[-1] == 4799 and (np.diff(ids) > 0).all()
    np.testing.assert_array_equal(animation_frame_ids(90, 600), np.arange(90))
    _, t, _ = demo
    anim = sample_rig(t, 50, seed=5).frames
    ch = t.replace(animation=anim)
    np.testing.assert_array_equal(character_frames(ch, 10, cap_animation=True), anim[animation_frame_ids(50, 10)])
    assert len(character_frames(ch, 10)) == 50  # uncapped: all of it (rig_dictionary's use)
