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
    b = create("backend", "latent", n_frames=90, collapse=None)  # a 2-epoch VAE: plumbing, not quality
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
    # to the DR inverse's accuracy (its intermediate solves are float32: up to 2.1e-5 of the
    # diagonal, at 6 of the 8,601 coordinates, on this machine)
    np.testing.assert_allclose(ex["rest"], t.neutral, atol=5e-5 * t.diagonal)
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


def _offset_frames(s, n=200, k=10, seed=1):
    names = list(s.blendshapes)[:k]
    ch = s.replace(blendshapes={m: s.blendshapes[m] for m in names})
    return ch, sample_rig(ch, n, seed=seed).frames


def test_vae_pca_path_starts_at_pca_and_training_keeps_it(demo, monkeypatch):
    """The fast VAE's linear path: untrained it reconstructs exactly as PCA with as many codes;
    a few epochs at the fast budget's settings keep the reconstruction near it."""
    s, _, _ = demo
    ch, X = _offset_frames(s)
    pca = create("extractor", "pca", latent_dim=10)
    pca.features = create("features", "offsets")
    pca.fit(X, ch)
    small = dict(conv_channels=[8, 4, 1], hidden=32, latent_dim=10, pca_path=True, loss="mse", kl_weight=1e-7)
    untrained = create("extractor", "vae", epochs=0, **small)
    untrained.features = create("features", "offsets")
    untrained.fit(X, ch)
    motion = np.linalg.norm(X - ch.neutral, axis=(1, 2)).mean()
    err = lambda e: np.linalg.norm(e.decode(e.encode(X)) - X, axis=(1, 2)).mean() / motion  # noqa: E731
    assert err(pca) < 1e-3 and err(untrained) < 1e-3, (err(pca), err(untrained))
    trained = create("extractor", "vae", epochs=3, lr=1e-4, **small)
    trained.features = create("features", "offsets")
    trained.fit(X, ch)
    assert err(trained) < 0.05, err(trained)
    # keep_best: the weights of the best check, the start included (here training only adds noise)
    best = create("extractor", "vae", epochs=3, lr=1e-3, keep_best=True, **small)
    best.features = create("features", "offsets")
    best.fit(X, ch)
    assert len(best.checks_) == 4 and best.checks_[best.best_epoch_] == min(best.checks_)
    assert err(best) <= err(untrained) + 1e-3, (err(best), err(untrained))
    # patience: the same run up to the first epoch whose check is no better than the best before it
    stop = next((e for e in range(1, 4) if best.checks_[e] >= min(best.checks_[:e])), 3)
    import tqdm.auto
    bars = []

    class Recorded(tqdm.auto.tqdm):
        def close(self):
            bars.append((self.n, self.total))
            super().close()

    monkeypatch.setattr(tqdm.auto, "tqdm", Recorded)
    patient = create("extractor", "vae", epochs=3, lr=1e-3, keep_best=True, patience=1, **small)
    patient.features = create("features", "offsets")
    patient.fit(X, ch)
    assert patient.checks_ == best.checks_[:stop + 1] and len(patient.losses_) == stop
    assert bars[-1] == (stop, stop), bars           # the progress bar ends full, at the epochs run
    assert patient.best_epoch_ == int(np.argmin(best.checks_[:stop + 1]))
    if best.best_epoch_ < stop:                            # no later epoch did better: the same weights
        np.testing.assert_array_equal(patient.decode(patient.encode(X[:5])), best.decode(best.encode(X[:5])))
    for bad in ({"patience": 0, "keep_best": True}, {"patience": 1, "keep_best": False}):
        with pytest.raises(ValueError, match="extractor.patience must be None or at least 1"):
            create("extractor", "vae", **bad)
    # the seed's VAE (L1, no linear path) at the same tiny budget does not come close
    seed_vae = create("extractor", "vae", epochs=3, lr=1e-4, conv_channels=[8, 4, 1], hidden=32, latent_dim=10)
    seed_vae.features = create("features", "offsets")
    seed_vae.fit(X, ch)
    assert err(seed_vae) > 0.5, err(seed_vae)


def test_a_second_fit_of_the_same_frames_is_the_cached_one_bit_for_bit(demo, tmp_path):
    """A VAE fitted on frames it (or another instance with the same settings) was fitted on before
    takes the cached weights: the same codes, reconstructions and training curves, no training;
    other frames, another setting or cache_dir="off" train; the cache keeps at most
    ``cache_max_bytes`` of fits, the least recently used going first."""
    s, _, _ = demo
    ch, X = _offset_frames(s, n=60)
    small = dict(conv_channels=[8, 4, 1], hidden=32, latent_dim=10, pca_path=True, loss="mse", kl_weight=1e-7,
                 keep_best=True, epochs=2, lr=1e-3)
    cache = tmp_path / "cache"

    def fit(frames, cache_dir=cache, **extra):
        e = create("extractor", "vae", cache_dir=str(cache_dir), **{**small, **extra})
        e.features = create("features", "dr")
        logged = []
        e.log = lambda k, v, step=None: logged.append((k, round(float(v), 12), step))
        return e.fit(frames, ch), logged

    first, log1 = fit(X)
    again, log2 = fit(X)
    assert (first.from_cache_, again.from_cache_) == (False, True)
    assert len(list(cache.glob("extractor-*.npz"))) == 1
    assert log1 == log2 and any(k.endswith("/loss") for k, _, _ in log1) and any(k.endswith("/best_epoch") for k, _, _ in log1)
    np.testing.assert_array_equal(first.codes_, again.codes_)
    np.testing.assert_array_equal(first.encode(X[:7]), again.encode(X[:7]))
    np.testing.assert_array_equal(first.decode(first.encode(X[:7])), again.decode(again.encode(X[:7])))
    assert first.best_epoch_ == again.best_epoch_ and first.checks_ == again.checks_ and first.losses_ == again.losses_
    moved = X.copy()
    moved[3, 5, 0] += 1e-3 * ch.diagonal                   # one coordinate of one frame
    assert not fit(moved)[0].from_cache_ and not fit(X, epochs=3)[0].from_cache_
    assert len(list(cache.glob("extractor-*.npz"))) == 3
    off = tmp_path / "never"
    assert not fit(X, cache_dir="off")[0].from_cache_ and not off.exists()
    size = max(p.stat().st_size for p in cache.glob("extractor-*.npz"))
    trimmed = create("extractor", "vae", cache_dir=str(cache), **{**small, "epochs": 1})
    trimmed.features, trimmed.cache_max_bytes = create("features", "dr"), int(1.5 * size)
    trimmed.fit(X, ch)                                      # a fourth fit: room for it alone
    assert len(list(cache.glob("extractor-*.npz"))) == 1
    assert fit(X, epochs=1)[0].from_cache_                  # the fit just stored is the one kept


def test_mlp_linear_path_maps_a_linear_map_exactly_outside_its_pairs():
    """Pairs are mixes of many shapes; a code of one shape at weight 1 lies outside them: the
    linear path maps it as the linear map does, the plain MLP does not."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(12, 9))
    W = rng.uniform(0, 0.4, (400, 12)) * (rng.uniform(size=(400, 12)) < 0.5)
    corners = np.eye(12)
    lin = create("converter", "mlp", linear_path=True, epochs=20, lr=1e-3).fit(W @ A, (W @ A) @ np.eye(9)[:, ::-1])
    want = (corners @ A) @ np.eye(9)[:, ::-1]
    rel = np.linalg.norm(lin.predict((corners @ A).astype(np.float32)) - want) / np.linalg.norm(want)
    assert rel < 0.05, rel
    plain = create("converter", "mlp", epochs=20, lr=1e-3).fit(W @ A, (W @ A) @ np.eye(9)[:, ::-1])
    rel_plain = np.linalg.norm(plain.predict((corners @ A).astype(np.float32)) - want) / np.linalg.norm(want)
    assert rel_plain > 2 * rel, (rel, rel_plain)


def test_transfer_miner_makes_each_source_frames_deformation_transfer(demo):
    s, t, _ = demo
    ch, X = _offset_frames(s, n=12, k=5)
    pairs = create("miner", "transfer", chunk=5).mine(FrameSet(ch, X), FrameSet(t, t.neutral[None].repeat(3, 0)))
    assert len(pairs) == 12 and pairs.target_frames.shape == (12, t.n_vertices, 3)
    np.testing.assert_array_equal(pairs.source, np.arange(12))
    dt = create("backend", "deformation_transfer").transfer_expressions(ch, t, {"f7": X[7]})["f7"]
    np.testing.assert_allclose(pairs.target_frames[pairs.target[7]], dt, atol=1e-5 * t.diagonal)
    few = create("miner", "transfer", n_pairs=4).mine(FrameSet(ch, X), FrameSet(t, t.neutral[None]))
    assert len(few) == 4 and few.source[0] == 0 and few.source[-1] == 11


def test_a_second_mining_of_the_same_frames_is_the_cached_one_bit_for_bit(demo, tmp_path):
    """The transfer miner's pairs (each source frame's deformation transfer) are kept in the cache:
    the same frames of the same two characters give the stored pairs, bit for bit, without a
    transfer; another frame, landmark or rig of either character, another setting or
    cache_dir="off" transfer anew."""
    s, t, _ = demo
    ch, X = _offset_frames(s, n=12, k=5)
    still = t.neutral[None].repeat(3, 0)
    cache = tmp_path / "cache"

    def mine(src=ch, tgt=t, frames=X, cache_dir=cache, **extra):
        m = create("miner", "transfer", chunk=5, cache_dir=str(cache_dir), **extra)
        return m.mine(FrameSet(src, frames), FrameSet(tgt, still)), m.from_cache_

    (first, hit1), (again, hit2) = mine(), mine()
    assert (hit1, hit2) == (False, True) and len(list(cache.glob("miner-*.npz"))) == 1
    for a in ("source", "target", "distance", "target_frames"):
        np.testing.assert_array_equal(getattr(first, a), getattr(again, a))
    assert again.report == first.report and again.report["made_by"] == "deformation_transfer"
    moved = X.copy()
    moved[4, 9, 1] += 1e-3 * ch.diagonal
    lm = np.array(t.landmarks)
    lm[30] = next(v for v in range(t.n_vertices) if v not in set(lm))
    rigged = t.replace(rig={"Fcl_MTH_A": first.target_frames[3]})
    misses = [mine(frames=moved), mine(tgt=t.replace(landmarks=lm)), mine(tgt=rigged), mine(n_pairs=6)]
    assert [hit for _, hit in misses] == [False] * 4 and len(list(cache.glob("miner-*.npz"))) == 5
    assert not misses[1][0].target_frames[5].tobytes() == first.target_frames[5].tobytes()
    assert not mine(cache_dir="off")[1] and not (tmp_path / "off").exists()


def test_a_second_converter_fit_of_the_same_codes_is_the_cached_one_bit_for_bit(tmp_path):
    """The MLP converter's fit is kept in the cache: the same codes and settings give the stored
    weights (the same predictions, bit for bit, and the same training curve, replayed), other
    codes or settings or cache_dir="off" train; the RBF converter, which has no state to keep,
    always fits."""
    rng = np.random.default_rng(3)
    zs = rng.normal(size=(80, 6)).astype(np.float32)
    zt = np.tanh(zs @ rng.normal(size=(6, 4))).astype(np.float32)
    cache = tmp_path / "cache"

    def fit(a=zs, cache_dir=cache, **extra):
        c = create("converter", "mlp", cache_dir=str(cache_dir),
                   **{"hidden": 16, "layers": 2, "epochs": 3, "linear_path": True, **extra})
        logged = []
        c.log = lambda k, v, step=None: logged.append((k, float(v), step))
        return c.fit(a, zt), logged

    (first, log1), (again, log2) = fit(), fit()
    assert (first.from_cache_, again.from_cache_) == (False, True) and len(list(cache.glob("converter-*.npz"))) == 1
    assert log1 == log2 and len(log1) == 3 and first.losses_ == again.losses_
    q = rng.normal(size=(9, 6)).astype(np.float32)
    np.testing.assert_array_equal(first.predict(q), again.predict(q))
    other = zs.copy()
    other[0, 0] += 0.01
    assert not fit(other)[0].from_cache_ and not fit(epochs=4)[0].from_cache_
    assert not fit(cache_dir="off")[0].from_cache_ and len(list(cache.glob("converter-*.npz"))) == 3
    rbf = create("converter", "rbf")
    assert not rbf.fit(zs, zt).from_cache_ and not rbf.fit(zs, zt).from_cache_


@pytest.mark.slow
def test_latent_leans_on_geometry_where_the_targets_space_cannot_hold_a_shape(demo):
    """A target whose own frames move only the jaw: its latent space holds jawOpen (the learned
    shape is used) and not eyeBlinkLeft (that shape is deformation transfer's, exactly)."""
    s, t, gt = demo
    s = s.replace(blendshapes={n: s.blendshapes[n] for n in ["jawOpen", "eyeBlinkLeft"]})
    w = np.linspace(0, 1, 120)[:, None, None]
    t_anim = t.replace(animation=(t.neutral[None] + w * (gt["jawOpen"] - t.neutral)[None]).astype(np.float32))
    b = create("backend", "latent", n_frames=120, geometric="deformation_transfer")
    b.use_components({"features": create("features", "offsets"),
                      "extractor": create("extractor", "pca", latent_dim=4),
                      "converter": create("converter", "mlp", linear_path=True, epochs=0),
                      "miner": create("miner", "transfer")})
    out = b.transfer(s, t_anim)
    dt = create("backend", "deformation_transfer").transfer(s, t)
    assert b.report_["learned_share/jawOpen"] == 1.0 and b.report_["learned_share/eyeBlinkLeft"] == 0.0
    assert b.report_["explained/eyeBlinkLeft"] < 0.1 < 0.97 < b.report_["explained/jawOpen"]
    np.testing.assert_allclose(out["eyeBlinkLeft"], dt["eyeBlinkLeft"], atol=1e-5 * t.diagonal)
    # jawOpen: the geometric transfer projected on the target's one-dimensional jaw motion
    d = (dt["jawOpen"] - t.neutral).ravel()
    g = (gt["jawOpen"] - t.neutral).ravel()
    proj = t.neutral + (d @ g / (g @ g) * g).reshape(-1, 3)
    np.testing.assert_allclose(out["jawOpen"], proj, atol=2e-3 * t.diagonal)
    assert b.report_["geometric/space_complete"] is False
    # a target whose frames move both: its space holds every shape, every shape is the learned one
    both = (gt["jawOpen"] - t.neutral, gt["eyeBlinkLeft"] - t.neutral)
    W = np.random.default_rng(0).uniform(0, 1, (120, 2))
    t_both = t.replace(animation=(t.neutral[None] + W[:, 0, None, None] * both[0] + W[:, 1, None, None] * both[1]).astype(np.float32))
    out = b.transfer(s, t_both)
    assert b.report_["geometric/space_complete"] is True
    assert b.report_["learned_share/jawOpen"] == b.report_["learned_share/eyeBlinkLeft"] == 1.0


def _cheap_latent_parts():
    return {"features": create("features", "offsets"), "extractor": create("extractor", "pca", latent_dim=20),
            "converter": create("converter", "rbf"), "miner": create("miner", "transfer", n_pairs=60)}


def test_blend_trusts_the_rig_where_the_rig_member_grew_a_shape_to_its_controller():
    """The learned member's weight per shape: 0 for the target's own shapes and, with trust_rig,
    for the shapes at their controller's size; latent_weight elsewhere; the mix is exactly
    (1 - w) a + w b."""
    a = {n: np.zeros((4, 3), np.float32) for n in ("jawOpen", "mouthSmileLeft", "eyeBlinkRight", "eyeBlinkLeft")}
    b = {n: np.ones((4, 3), np.float32) for n in a}
    b.pop("mouthSmileLeft")
    w = create("backend", "blend", latent_weight=0.4).weights(a, b, {"eyeBlinkLeft"}, {"eyeBlinkRight"})
    assert w == pytest.approx({"jawOpen": 0.4, "mouthSmileLeft": 0.0, "eyeBlinkRight": 0.0, "eyeBlinkLeft": 0.0})
    plain = create("backend", "blend", trust_rig=False).weights(a, b, {"eyeBlinkLeft"}, {"eyeBlinkRight"})
    assert plain == pytest.approx({"jawOpen": 0.25, "mouthSmileLeft": 0.0, "eyeBlinkRight": 0.25, "eyeBlinkLeft": 0.0})
    out = create("backend", "blend")._mix(a, b, plain)
    assert [float(out[n][0, 0]) for n in a] == pytest.approx([0.25, 0.0, 0.25, 0.0])


def test_blend_from_members_where_picks_the_shapes_by_the_members_reports():
    """examples/blend_from_members.py --where: the learned member's share only on the shapes its
    report calls at least half learned (or the others), or on those whose rig_regions source takes
    no mix of the rig ("0.91 from X", "0.88 31% from X" take one), or both; --outside leaves the
    others a fraction of the share; --hybrid-share mixes hybrid's shapes into the rig member's
    where it takes no mix of the rig and no controller's size, on a rig the transfers explain."""
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location("blend_from_members", REPO / "examples" / "blend_from_members.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    names = ["jawOpen", "mouthSmileLeft", "eyeLookInLeft", "cheekPuff"]
    learned = {"learned_share/jawOpen": 1.0, "learned_share/mouthSmileLeft": 0.7,
               "learned_share/eyeLookInLeft": 0.0, "learned_share/cheekPuff": 0.05}
    sources = {"jawOpen": "0.91 from Fcl_MTH_A", "mouthSmileLeft": "0.88 31% from Fcl_ALL_Fun (left half), rest ...",
               "eyeLookInLeft": "geometric transfer (0.02 explained by the rig)",
               "cheekPuff": "dictionary of the target's frames"}
    assert script._where("all", names, learned, sources) == set(names)
    assert script._where("learned", names, learned, sources) == {"jawOpen", "mouthSmileLeft"}
    assert script._where("unlearned", names, learned, sources) == {"eyeLookInLeft", "cheekPuff"}
    assert script._where("no-rig-mix", names, learned, sources) == {"eyeLookInLeft", "cheekPuff"}
    sources["cheekPuff"] = "-0.12 from Fcl_MTH_Small"
    assert script._where("unlearned-no-rig-mix", names, learned, sources) == {"eyeLookInLeft"}
    assert script._where("learned", names, {}, sources) == set(names)        # no report: all learned
    w = {n: 0.25 for n in names}
    assert script._outside(w, {"jawOpen"}, 0.0) == {"jawOpen": 0.25, "mouthSmileLeft": 0.0, "eyeLookInLeft": 0.0,
                                                     "cheekPuff": 0.0}
    assert script._outside(w, {"jawOpen"}, 0.5)["cheekPuff"] == 0.125 and script._outside(w, set(), 1.0) == w
    A = {n: np.zeros((2, 3)) for n in names}
    H = {n: np.ones((2, 3)) for n in names}
    rep = {"sources": sources, "rig/threshold_scale": 1.0}
    got = script._with_hybrid(A, H, 0.25, rep, grown={"eyeLookInLeft"})
    assert got["jawOpen"].max() == 0.0 and got["eyeLookInLeft"].max() == 0.0      # the rig's mix; a controller's size
    assert got["mouthSmileLeft"].max() == 0.0 and got["cheekPuff"].max() == 0.0   # "... from X": the rig's mix
    sources["cheekPuff"] = "dictionary of the target's frames"
    got = script._with_hybrid(A, H, 0.25, rep, grown=set())
    assert np.allclose(got["cheekPuff"], 0.25) and np.allclose(got["eyeLookInLeft"], 0.25)
    assert script._with_hybrid(A, H, 0.25, dict(rep, **{"rig/threshold_scale": 0.8}), set()) is A  # another artist's


def _blend_and_rig(source, target, **kw):
    """A blend run with a cheap learned member, and rig_regions' shapes for the same pair:
    (the blend backend after its run, its shapes, rig_regions' shapes)."""
    b = create("backend", "blend", latent={"n_frames": 120, "geometric": "deformation_transfer"}, **kw)
    b.use_components(_cheap_latent_parts())
    return b, b.transfer(source, target), create("backend", "rig_regions").transfer(source, target)


@pytest.mark.slow
def test_blend_keeps_the_shapes_grown_to_their_controllers_size(demo):
    """On a VRoid rig (no jitter), the shapes rig_regions grew to their controller's size are its
    own in the blend, exactly; the others are the members' weighted mean."""
    from framework.rigs import realistic_rig, style_shapes

    s, t, truth = demo
    rigged, _ = realistic_rig(t, style_shapes(t.neutral, truth, seed=3), "vroid", seed=0, jitter=0.0)
    b, out, rig = _blend_and_rig(s, rigged.replace(animation=None))
    grown = b.report_["rig/grown"]
    assert "eyeBlinkLeft" in grown
    for n in grown:
        np.testing.assert_array_equal(out[n], rig[n])
        assert b.report_["blend/latent_weights"][n] == 0.0
    rest = [n for n in out if n not in grown]
    assert rest and all(b.report_["blend/latent_weights"][n] == 0.25 for n in rest)
    assert not np.allclose(out[rest[0]], rig[rest[0]], atol=1e-6)


@pytest.mark.slow
def test_blend_leaves_the_learned_member_out_where_another_artist_made_the_rig(demo):
    """A VRoid rig whose motions are not the source's (each vertex's motion turned by 90 degrees
    in the face's plane): mixes of the transfers explain it below rig_regions' calibrate, so the
    learned member, which learns from the transfer, does not run and the shapes are rig_regions'
    exactly; the report and the sources say why. With latent_min_scale=0 the mean comes back."""
    from framework.rigs import realistic_rig

    s, t, truth = demo
    N = t.neutral.astype(np.float64)
    turned = {}
    for n, x in truth.items():
        d = x.astype(np.float64) - N
        turned[n] = (N + np.stack([-d[:, 1], d[:, 0], d[:, 2]], axis=1)).astype(np.float32)
    rigged, _ = realistic_rig(t, turned, "vroid", seed=0, jitter=0.0)
    rigged = rigged.replace(animation=None)
    b, out, rig = _blend_and_rig(s, rigged)
    assert b.report_["rig/threshold_scale"] < 0.9
    assert b.report_["blend/latent_weight"] == 0.0
    assert "explain" in b.report_["blend/latent_skipped"] and "artist" in b.report_["blend/latent_skipped"]
    assert not any(k.startswith("latent/") for k in b.report_)                  # it did not train
    assert "learned pipeline" not in " ".join(b.report_["sources"].values())
    assert set(out) == set(rig)
    for n in rig:
        np.testing.assert_array_equal(out[n], rig[n])
    b0, out0, _ = _blend_and_rig(s, rigged, latent_min_scale=0.0)
    assert b0.report_["blend/latent_weight"] == 0.25 and "blend/latent_skipped" not in b0.report_
    mixed = [n for n, w in b0.report_["blend/latent_weights"].items() if w > 0]
    assert mixed and max(float(np.abs(out0[n] - rig[n]).max()) for n in mixed) > 1e-4
    with pytest.raises(ValueError, match="latent_min_scale must lie in"):
        create("backend", "blend", latent_min_scale=-0.1)


@pytest.mark.slow
def test_blend_is_the_weighted_mean_of_its_members_and_keeps_the_targets_own_shapes(demo):
    """A quarter of the learned member's shape and three quarters of rig_regions' by default,
    the given share with latent_weight; the target's own ARKit shapes kept."""
    s, t, truth = demo
    t = t.replace(blendshapes={"eyeBlinkLeft": truth["eyeBlinkLeft"]})   # an ARKit shape the artist made
    lat_args = {"n_frames": 120, "geometric": "deformation_transfer"}
    b = create("backend", "blend", latent=lat_args)
    b.use_components(_cheap_latent_parts())
    out = b.transfer(s, t)
    rig = create("backend", "rig_regions").transfer(s, t)
    lat = create("backend", "latent", **lat_args)
    lat.use_components(_cheap_latent_parts())
    learned = lat.transfer(s, t)
    np.testing.assert_array_equal(out["eyeBlinkLeft"], truth["eyeBlinkLeft"])
    for n in ("jawOpen", "mouthSmileLeft", "browInnerUp"):
        np.testing.assert_allclose(out[n], 0.75 * rig[n] + 0.25 * learned[n], atol=1e-5)
        assert np.abs(rig[n] - learned[n]).max() > 1e-4            # the members differ: the mean is a third shape
    assert b.report_["blend/latent_weight"] == 0.25
    # each member's stages by its name (timings.json's transfer/rig_geometric ...), none unnamed
    stages = {k[5:] for k in b.report_ if k.startswith("time/")}
    assert {"rig_geometric", "rig_regions", "latent_extractor_target", "latent_mining"} <= stages, stages
    assert all(k.startswith(("rig_", "latent_")) for k in stages), stages
    assert {k[7:-3] for k in b.report_ if k.startswith("memory/") and k.endswith("_mb")} >= stages
    half = create("backend", "blend", latent=lat_args, latent_weight=0.5)
    half.use_components(_cheap_latent_parts())
    out_half = half.transfer(s, t)
    for n in ("jawOpen", "browInnerUp"):
        np.testing.assert_allclose(out_half[n], 0.5 * (rig[n] + learned[n]), atol=1e-5)
    assert "the learned pipeline" in b.report_["sources"]["jawOpen"]
    assert b.report_["sources"]["eyeBlinkLeft"].startswith("the target's own")
    # a target the learned member cannot learn from (no rig, no animation): rig_regions' shapes, said so
    bare = t.replace(animation=None, rig={}, blendshapes={})
    b2 = create("backend", "blend", latent=lat_args)
    b2.use_components(_cheap_latent_parts())
    out2 = b2.transfer(s, bare)
    ref = create("backend", "rig_regions").transfer(s, bare)
    for n in ref:
        np.testing.assert_array_equal(out2[n], ref[n])
    assert b2.report_["blend/latent_weight"] == 0.0 and b2.report_["blend/latent_skipped"]
    with pytest.raises(ValueError, match="latent_weight must lie in"):
        create("backend", "blend", latent_weight=1.5)
