import numpy as np
import pytest

from framework.dataset import (EMOTIONS, character_frames, find_mirror_partners, sample_rig,
                               sample_weights, smooth_weights)
from framework.errors import InputError


def test_sampling_is_reproducible_and_vectorised(demo):
    s, t, _ = demo
    a = sample_rig(s, 300, seed=3)
    b = sample_rig(s, 300, seed=3)
    c = sample_rig(s, 300, seed=4)
    np.testing.assert_array_equal(a.frames, b.frames)
    assert not np.array_equal(a.frames, c.frames)
    assert a.frames.shape == (300, s.n_vertices, 3) and a.frames.dtype == np.float32
    np.testing.assert_array_equal(a.frames[0], s.neutral)
    D = np.stack([s.blendshapes[n] - s.neutral for n in a.names])
    np.testing.assert_allclose(a.frames[17], s.neutral + np.tensordot(a.weights[17], D, 1), atol=1e-5)


def test_frames_are_sparse_with_emotions_and_tied_sides(demo):
    s, _, _ = demo
    ds = sample_rig(s, 2000, seed=0, emotion_fraction=0.1, max_active=4, symmetric_prob=0.5)
    kinds = ds.kinds
    n_emo = sum(k.startswith("emotion:") for k in kinds)
    assert abs(n_emo - 200) <= 1
    assert {k.split(":")[1] for k in kinds if k.startswith("emotion:")} == set(EMOTIONS)
    rand = ds.weights[kinds == "random"]
    active = (rand > 0).sum(1)
    assert active.min() >= 1 and np.median(active) <= 6
    assert rand.min() >= 0 and rand.max() <= 1
    i, j = ds.names.index("eyeBlinkLeft"), ds.names.index("eyeBlinkRight")
    both = ((rand[:, i] > 0) & (rand[:, j] > 0)).sum()
    either = ((rand[:, i] > 0) | (rand[:, j] > 0)).sum()
    assert 0.3 < both / either < 0.8  # tied part of the time, not always
    happy = ds.weights[kinds == "emotion:happy"]
    assert happy[:, ds.names.index("mouthSmileLeft")].mean() > 0.4


def test_partners_found_from_geometry_when_names_say_nothing(demo):
    s, _, _ = demo
    names = list(s.blendshapes)
    D = np.stack([s.blendshapes[n] - s.neutral for n in names])
    by_name = find_mirror_partners(names, D, s.neutral)
    assert len(by_name) == 40
    opaque = find_mirror_partners([f"c{k}" for k in range(len(names))], D, s.neutral)
    agree = sum(opaque.get(a) == b for a, b in by_name.items())
    assert agree >= 36, f"geometry found {agree} of 40 partner links"


def test_target_rig_is_used_and_animation_preferred(demo):
    _, t, _ = demo
    assert t.rig and not t.blendshapes
    ds = sample_rig(t, 50)
    assert ds.names == list(t.rig)
    anim = np.stack([t.neutral] * 3)
    assert character_frames(t.replace(animation=anim), 10).shape == (3, t.n_vertices, 3)
    with pytest.raises(InputError, match="no rig shapes or blendshapes"):
        sample_rig(t.replace(rig={}), 10)


def test_weights_without_shapes():
    W, kinds = sample_weights(["a", "b", "c"], 5, seed=0)
    assert W.shape == (5, 3) and kinds[0] == "neutral" and (W[0] == 0).all()


def test_a_smooth_performance_rises_and_falls_and_neighbouring_frames_are_alike(demo):
    s, _, _ = demo
    W = smooth_weights(600, 20, bumps=3, seed=2)
    np.testing.assert_array_equal(W, smooth_weights(600, 20, bumps=3, seed=2))
    assert W.shape == (600, 20) and W.min() >= 0 and W.max() <= 1
    assert (W.max(0) >= 0.3 - 1e-9).all()                       # every controller peaks at 0.3 or more
    # one bump changes by at most 0.18 a frame (peak 1, sigma 10/3 frames), two rising together 0.36
    assert np.abs(np.diff(W, axis=0)).max() < 0.37
    ds = sample_rig(s, 600, seed=2)                             # independent frames jump
    assert np.abs(np.diff(ds.weights, axis=0)).max() > 0.5
    # more bumps in the same frames: more controllers at once
    busy = (smooth_weights(600, 20, bumps=12, seed=2) >= 0.1).sum(1).mean()
    assert busy > 3 * (W >= 0.1).sum(1).mean()
