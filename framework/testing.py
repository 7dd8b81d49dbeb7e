"""Contract checks that every plugin passes, blendforge's and third parties'.

Use them from pytest::

    from framework.testing import check_backend, demo_pair
    def test_my_backend():
        check_backend(lambda: MyBackend(), *demo_pair())

blendforge's own ``tests/test_contracts.py`` runs them over everything in the registry, so a
third-party plugin that is installed is checked too.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .character import Character
from .errors import InputError, NotFittedError, ShapeError
from .interfaces import Backend, Converter, Extractor, FrameSet, PairMiner


def _raises(exc, fn, what: str) -> None:
    try:
        fn()
    except exc:
        return
    except Exception as e:  # the wrong error is a failure too
        raise AssertionError(f"{what}: expected {exc.__name__}, got {type(e).__name__}: {e}") from e
    raise AssertionError(f"{what}: expected {exc.__name__}, nothing was raised")


def demo_pair(max_shapes: int | None = None) -> tuple[Character, Character]:
    """The shipped demo source and target (optionally only the first ``max_shapes`` shapes)."""
    from .io import load_character
    from .demo import DEMO_SOURCE, DEMO_TARGET

    s, t = load_character(DEMO_SOURCE), load_character(DEMO_TARGET)
    if max_shapes:
        s = s.replace(blendshapes=dict(list(s.blendshapes.items())[:max_shapes]))
    return s, t


def check_backend(factory: Callable[[], Backend], source: Character, target: Character) -> dict:
    """A backend maps the source's ARKit shapes to finite (V_t, 3) float32 target shapes,
    deterministically, refuses a source without shapes, and reports what it did.

    Returns:
        The first transfer's result, for further checks.
    """
    b = factory()
    out = b.transfer(source, target)
    assert set(out) == set(source.blendshapes), \
        f"{type(b).__name__} returned {sorted(set(out) ^ set(source.blendshapes))} beyond/short of the source's shapes"
    moved = 0
    for n, s in out.items():
        assert s.shape == (target.n_vertices, 3), f"{n}: shape {s.shape}"
        assert s.dtype == np.float32, f"{n}: dtype {s.dtype}"
        assert np.isfinite(s).all(), f"{n}: not finite"
        moved += float(np.abs(s - target.neutral).max()) > 1e-6 * target.diagonal
    assert moved >= 0.5 * len(out), f"{type(b).__name__} left {len(out) - moved} of {len(out)} shapes at the neutral"
    assert isinstance(b.report_, dict)
    again = factory().transfer(source, target)
    for n in out:
        np.testing.assert_allclose(again[n], out[n], atol=1e-5 * target.diagonal,
                                   err_msg=f"{type(b).__name__} is not deterministic on '{n}'")
    empty = source.replace(blendshapes={})
    _raises(InputError, lambda: factory().transfer(empty, target), "a source without blendshapes")
    return out


def check_extractor(factory: Callable[[], Extractor], frames: np.ndarray, character: Character) -> None:
    """fit returns self; encode (N, d), decode (N, V, 3) float32; not-fitted and wrong-V errors;
    the same seed gives the same codes."""
    e = factory()
    _raises(NotFittedError, lambda: e.encode(frames[:2]), "encode before fit")
    assert e.fit(frames, character) is e, "fit must return self"
    z = e.encode(frames[:5])
    assert z.ndim == 2 and z.shape[0] == 5 and z.dtype == np.float32, z.shape
    assert z.shape[1] == e.latent_dim_
    x = e.decode(z)
    assert x.shape == (5, character.n_vertices, 3) and x.dtype == np.float32
    assert np.isfinite(x).all()
    _raises(ShapeError, lambda: e.encode(frames[:2, :-1]), "frames with another V")
    _raises(ShapeError, lambda: e.decode(z[:, :-1]), "codes with another d")
    z2 = factory().fit(frames, character).encode(frames[:5])
    np.testing.assert_allclose(z, z2, atol=1e-4, err_msg="same seed, different codes")


def check_converter(factory: Callable[[], Converter], d_source: int = 6, d_target: int = 4) -> None:
    """fit returns self; predict (K, d2) float32; not-fitted and wrong-d errors; learns a linear map."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(d_source, d_target))
    zs = rng.normal(size=(200, d_source)).astype(np.float32)
    zt = (zs @ A).astype(np.float32)
    c = factory()
    _raises(NotFittedError, lambda: c.predict(zs[:2]), "predict before fit")
    assert c.fit(zs, zt) is c, "fit must return self"
    p = c.predict(zs[:10])
    assert p.shape == (10, d_target) and p.dtype == np.float32
    rel = np.linalg.norm(p - zt[:10]) / np.linalg.norm(zt[:10])
    assert rel < 0.5, f"{type(c).__name__} does not learn a plain linear map (relative error {rel:.2f})"
    _raises(ShapeError, lambda: c.predict(zs[:2, :-1]), "codes with another d")
    p2 = factory().fit(zs, zt).predict(zs[:10])
    np.testing.assert_allclose(p, p2, atol=1e-4, err_msg="same seed, different predictions")


def check_miner(factory: Callable[[], PairMiner], character: Character, frames: np.ndarray) -> None:
    """Mining a character against itself finds pairs, in range, mostly the identical frame (a
    miner that makes the target's side makes poses closer to the source frame than half its motion)."""
    m = factory()
    fs = FrameSet(character, frames)
    pairs = m.mine(fs, fs)
    assert len(pairs) > 0, "no pairs between a character and itself"
    assert pairs.source.shape == pairs.target.shape == pairs.distance.shape
    if pairs.target_frames is None:
        same = float(np.mean(pairs.source == pairs.target))
    else:
        want = frames[pairs.source]
        err = np.linalg.norm(pairs.target_frames[pairs.target] - want, axis=(1, 2))
        motion = np.linalg.norm(want - character.neutral[None], axis=(1, 2))
        same = float(np.mean(err[motion > 0] < 0.5 * motion[motion > 0]))
    assert same > 0.5, f"only {same:.0%} of self-pairs are the identical frame"
    assert isinstance(pairs.report, dict)
