"""Classical backends on what artists' meshes bring: degenerate faces, stray vertices, extra parts."""
import warnings

import numpy as np

from framework.character import Character
from framework.evaluation import evaluate
from framework.registry import create, load_plugins

load_plugins()


def _with_extras(t: Character) -> Character:
    """The demo target plus a zero-area face, a stray vertex and a floating 'eyeball' part."""
    V = t.neutral
    c = V[t.landmarks[36:42]].mean(0) - np.array([0, 0, 0.5], np.float32)
    ball = c + 0.3 * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    n = len(V)
    V2 = np.vstack([V, V[:1], ball, V[:1] + 5.0]).astype(np.float32)
    ball_f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]) + n + 1
    P = t.polygons
    pad = lambda f: np.pad(f, ((0, 0), (0, P.shape[1] - 3)), constant_values=-1)  # noqa: E731
    P2 = np.vstack([P, pad(np.array([[0, n, 1]])), pad(ball_f)]).astype(np.int32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return t.replace(neutral=V2, polygons=P2, rig={}, animation=None).validate()


def test_deformation_transfer_survives_artist_mesh_extras(demo):
    s, t, gt = demo
    s = s.replace(blendshapes={n: s.blendshapes[n] for n in ["jawOpen", "eyeBlinkLeft", "mouthSmileLeft"]})
    t2 = _with_extras(t)
    n = t.n_vertices
    for name in ("deformation_transfer", "wrap"):
        out = create("backend", name).transfer(s, t2)
        for shape in out.values():
            assert np.isfinite(shape).all()
            np.testing.assert_allclose(shape[n + 1:], t2.neutral[n + 1:], atol=1e-4 * t.diagonal)  # parts stay
        ev = evaluate({k: v[:n] for k, v in out.items()}, gt, t)
        assert ev["summary"]["all"]["rel_mean"] < 0.5, (name, ev["summary"]["all"])
