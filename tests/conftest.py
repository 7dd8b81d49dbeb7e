"""Shared fixtures. Tests that need ../shared/data skip with a reason when it is absent."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "data"
ICT_NPZ = SHARED / "ict-facekit" / "ict_facekit.npz"
FACEX_SAMPLE = SHARED / "ict-facekit" / "FaceXModel-sample"
MPFB = SHARED / "mpfb-hm08"

needs_shared = pytest.mark.skipif(
    not ICT_NPZ.exists(),
    reason=f"needs the shared data at {SHARED} (ICT FaceKit, MPFB hm08); a user's clone has none")


@pytest.fixture(scope="session")
def demo():
    """(source, target, ground truth) of the shipped demo pair."""
    from framework.io import load_character, load_shapes
    from framework.pipeline import DEMO_GROUNDTRUTH, DEMO_SOURCE, DEMO_TARGET

    s, t = load_character(DEMO_SOURCE), load_character(DEMO_TARGET)
    return s, t, load_shapes(DEMO_GROUNDTRUTH, t)


@pytest.fixture(scope="session")
def demo_vroid_performance(demo, tmp_path_factory):
    """(case folder, frames (120, V, 3)): the demo pair as a case whose target has no rig, and a
    performance of a VRoid-style rig made from its truth (``framework.rigs``), to give it
    (``framework.benchmark.with_performance``)."""
    import numpy as np

    from framework.benchmark import write_case
    from framework.rigs import realistic_rig, style_shapes

    s, t, gt = demo
    styled = style_shapes(t.neutral, gt, seed=3)
    rigged, _ = realistic_rig(t, styled, "vroid", seed=0, jitter=0.0)
    rng = np.random.default_rng(2)
    names = sorted(rigged.rig)
    D = np.stack([rigged.rig[k] - t.neutral for k in names])
    W = np.clip(rng.uniform(-1.5, 1.0, (120, len(D))), 0, 1)
    frames = (t.neutral[None] + np.einsum("fk,kvc->fvc", W, D)).astype(np.float32)
    case = write_case(tmp_path_factory.mktemp("perf") / "case", s, t.replace(rig={}, animation=None), styled, {})
    return case, frames


@pytest.fixture(scope="session")
def ict_face_head():
    """ICT FaceKit's face + head region (11,248 vertices) with its expressions."""
    from framework.synth import load_ict

    if not ICT_NPZ.exists():
        pytest.skip(f"needs {ICT_NPZ}")
    return load_ict(ICT_NPZ)


def tetra_character(name="tet"):
    """A tiny closed mesh (octahedron) as a Character, for unit tests."""
    from framework.character import Character

    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                  [0, 3, 5]], np.int32)
    return Character(name=name, neutral=V, polygons=F)


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """Renders and model outputs go to a cache of this test session, not the user's."""
    import os

    old = os.environ.get("BLENDFORGE_CACHE")
    os.environ["BLENDFORGE_CACHE"] = str(tmp_path_factory.mktemp("blendforge_cache"))
    yield
    if old is None:
        os.environ.pop("BLENDFORGE_CACHE", None)
    else:
        os.environ["BLENDFORGE_CACHE"] = old


def posed(character, shapes, weights):
    """The neutral plus weighted shape offsets (shapes: name -> absolute (V, 3))."""
    out = character.neutral.astype(np.float64).copy()
    for n, w in weights.items():
        if n in shapes:
            out += w * (shapes[n] - character.neutral)
    return out.astype(np.float32)
