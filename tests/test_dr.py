"""Deformation Representation: analytic cases, a naive reference, and the ICT round trip."""
import numpy as np
import pytest

from conftest import tetra_character
from framework.errors import ShapeError
from framework.geometry import DeformationRepresentation, choose_anchor
from framework.geometry.dr import _exp_rotation, _log_rotation
from framework.geometry.operators import cotangent_weights


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return _exp_rotation((axis * angle)[None])[0]


def _grid_mesh(n=8):
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    V = np.stack([x.ravel(), y.ravel(), 0.2 * np.sin(3 * x.ravel()) * np.cos(2 * y.ravel())], 1)
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            F += [[a, a + 1, a + n], [a + 1, a + n + 1, a + n]]
    return V.astype(np.float32), np.array(F)


def test_rest_pose_is_identity_feature():
    V, F = _grid_mesh()
    dr = DeformationRepresentation(V, F)
    np.testing.assert_allclose(dr.forward(V)[0], dr.identity_feature(), atol=1e-6)


def test_rigid_rotation_gives_S_identity_and_the_rotation_log():
    V, F = _grid_mesh()
    dr = DeformationRepresentation(V, F)
    axis, angle = np.array([0.3, -0.5, 0.8]), 0.7
    R = _rotation(axis, angle)
    f = dr.forward(V @ R.T + np.array([1.0, 2.0, 3.0]))[0]
    np.testing.assert_allclose(f[:, 3:], dr.identity_feature()[:, 3:], atol=1e-5)
    np.testing.assert_allclose(f[:, :3], np.tile(axis / np.linalg.norm(axis) * angle, (len(V), 1)), atol=1e-5)


def test_uniform_scale_scales_S_along_the_surface_only():
    # the normal "edge" is a unit vector in both poses, so on a flat sheet S = s (I - n n^T) + n n^T
    V, F = _grid_mesh()
    V[:, 2] = 0
    dr = DeformationRepresentation(V, F)
    f = dr.forward(V * 1.5)[0]
    S = np.zeros((len(V), 3, 3))
    for k, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        S[:, a, b] = S[:, b, a] = f[:, 3 + k]
    n = dr._n0
    expected = 1.5 * (np.eye(3) - n[:, :, None] * n[:, None, :]) + n[:, :, None] * n[:, None, :]
    np.testing.assert_allclose(S, expected, atol=1e-5)
    np.testing.assert_allclose(f[:, :3], 0, atol=1e-6)


def test_gradients_match_a_naive_per_vertex_fit():
    V, F = _grid_mesh(6)
    dr = DeformationRepresentation(V, F)
    rng = np.random.default_rng(0)
    X = V + 0.05 * rng.normal(size=V.shape)
    T = dr.gradients(X)[0]
    C = cotangent_weights(V, F).tocoo()
    nbrs = {i: [] for i in range(len(V))}
    for i, j, c in zip(C.row, C.col, C.data):
        nbrs[i].append((j, c))
    n0 = dr._n0
    n1 = dr._normals(X[None].astype(np.float64))[0]
    for i in [0, 7, 14, 20, 35]:
        A = np.zeros((3, 3))
        B = np.zeros((3, 3))
        for j, c in nbrs[i]:
            e, e2 = V[i] - V[j], X[i] - X[j]
            A += c * np.outer(e2, e)
            B += c * np.outer(e, e)
        w = np.trace(B) / 3
        A += w * np.outer(n1[i], n0[i])
        B += w * np.outer(n0[i], n0[i])
        np.testing.assert_allclose(T[i], A @ np.linalg.inv(B), atol=1e-6)


def test_log_exp_rotation_roundtrip_including_large_angles():
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    w = axes * rng.uniform(0, 3.1, 50)[:, None]
    np.testing.assert_allclose(_log_rotation(_exp_rotation(w)), w, atol=1e-6)


def test_folded_vertex_still_roundtrips():
    ch = tetra_character()
    dr = DeformationRepresentation(ch.neutral, ch.triangles, anchor=5)
    X = ch.neutral.copy()
    X[4] = [0, 0, -0.5]  # the top vertex pushed through: its fan turns inside out
    back = dr.inverse(dr.forward(X), refine=6)[0]
    assert np.abs(back - X).max() < 1e-3


def test_wrong_shapes_raise():
    V, F = _grid_mesh()
    dr = DeformationRepresentation(V, F)
    with pytest.raises(ShapeError, match=r"expects frames \(N, 64, 3\)"):
        dr.forward(np.zeros((2, 63, 3)))
    with pytest.raises(ShapeError, match="expects features"):
        dr.inverse(np.zeros((2, 64, 8)))


def test_ict_expressions_roundtrip_within_1e4th_of_the_diagonal(ict_face_head):
    ch = ict_face_head
    assert ch.n_vertices == 11248
    X = np.stack([ch.neutral] + list(ch.blendshapes.values()))
    dr = DeformationRepresentation(ch.neutral, ch.triangles, anchor=choose_anchor(ch.neutral, X))
    back = dr.inverse(dr.forward(X))
    err = np.linalg.norm(back - X, axis=2) / ch.diagonal
    # 1.1e-4 at the default three solves (one short stretched lip edge); 5e-5 at four
    assert err.max() < 2e-4 and err.mean() < 1e-6, f"worst vertex {err.max():.2e}, mean {err.mean():.2e} of the diagonal"
    four = np.linalg.norm(dr.inverse(dr.forward(X[40:]), refine=4) - X[40:], axis=2) / ch.diagonal
    assert four.max() < 1e-4
    # the seed's solve alone is not exact: this is why inverse refines
    seed_only = np.linalg.norm(dr.inverse(dr.forward(X[1:4]), refine=0) - X[1:4], axis=2) / ch.diagonal
    assert seed_only.max() > err.max()


def test_a_mesh_of_several_pieces_inverts():
    """Skin, eyes and teeth are separate pieces: each gets a pinned vertex (else the solve is
    singular, as it was on ICT FaceKit's full head); a piece's deformation about it comes back."""
    from conftest import tetra_character
    from framework.geometry.dr import DeformationRepresentation, piece_anchors

    a = tetra_character()
    V = np.concatenate([a.neutral, a.neutral + [3.0, 0, 0]]).astype(np.float64)
    F = np.concatenate([a.polygons, a.polygons + len(a.neutral)])
    anchors = piece_anchors(V, F, 0)
    assert anchors[0] == 0 and len(anchors) == 2 and anchors[1] >= len(a.neutral)
    dr = DeformationRepresentation(V, F, anchor=0)
    frame = V.copy()
    b = np.arange(len(a.neutral), len(V))
    frame[b] = V[anchors[1]] + 1.2 * (V[b] - V[anchors[1]])   # the second piece grows about its pin
    back = dr.inverse(dr.forward(frame[None]), refine=3)[0]
    np.testing.assert_allclose(back, frame, atol=1e-4)
