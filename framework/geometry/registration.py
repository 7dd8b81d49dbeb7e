"""Registering one head onto another: similarity, thin-plate warp, non-rigid ICP, surface maps.

Free functions on arrays (V (n, 3), F (m, 3)); float64 inside, float32 out.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .operators import cotangent_weights, vertex_adjacency


def similarity_transform(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (Umeyama 1991) taking points ``src`` (n, 3) onto ``dst`` (n, 3).

    Returns:
        (s, R, t) with dst ~= s * src @ R.T + t, R a proper rotation.
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    if len(src) < 3:
        raise ValueError(f"a similarity needs at least 3 point pairs, got {len(src)}")
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    var = (a ** 2).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var) if var > 0 else 1.0
    t = md - s * ms @ R.T
    return s, R, t


def tps_warp(ctrl_src: np.ndarray, ctrl_dst: np.ndarray, points: np.ndarray,
             regularization: float = 0.0) -> np.ndarray:
    """Thin-plate (biharmonic, kernel |r| in 3D) warp taking ``ctrl_src`` to ``ctrl_dst``.

    Args:
        ctrl_src, ctrl_dst: (k, 3) control points, k >= 4.
        points: (n, 3) points to warp.
        regularization: smoothing (0 interpolates the controls exactly), relative to the
            controls' spread.

    Returns:
        (n, 3) warped points.
    """
    cs = np.asarray(ctrl_src, np.float64)
    cd = np.asarray(ctrl_dst, np.float64)
    k = len(cs)
    scale = float(np.linalg.norm(cs.max(0) - cs.min(0))) or 1.0
    K = np.linalg.norm(cs[:, None] - cs[None], axis=2)
    K += regularization * scale * np.eye(k)
    P = np.hstack([np.ones((k, 1)), cs])
    A = np.zeros((k + 4, k + 4))
    A[:k, :k], A[:k, k:], A[k:, :k] = K, P, P.T
    rhs = np.zeros((k + 4, 3))
    rhs[:k] = cd
    coef = np.linalg.lstsq(A, rhs, rcond=None)[0]
    pts = np.asarray(points, np.float64)
    out = np.empty_like(pts)
    for s in range(0, len(pts), 20000):
        q = pts[s:s + 20000]
        Kq = np.linalg.norm(q[:, None] - cs[None], axis=2)
        out[s:s + 20000] = Kq @ coef[:k] + np.hstack([np.ones((len(q), 1)), q]) @ coef[k:]
    return out


def closest_points(points: np.ndarray, V: np.ndarray, F: np.ndarray):
    """Closest points on the mesh (V, F) to ``points``.

    Returns:
        (dist (n,), face (n,) int, closest (n, 3), barycentric (n, 3)).
    """
    import igl

    P = np.ascontiguousarray(points, np.float64)
    Vd = np.ascontiguousarray(V, np.float64)
    Fi = np.ascontiguousarray(F, np.int64)
    sq, I, C = igl.point_mesh_squared_distance(P, Vd, Fi)
    I = np.asarray(I, np.int64).ravel()
    C = np.asarray(C)
    bary = barycentric(C, Vd[Fi[I, 0]], Vd[Fi[I, 1]], Vd[Fi[I, 2]])
    return np.sqrt(np.maximum(np.asarray(sq).ravel(), 0)), I, C, bary


def barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (n, 3) of points p in triangles (a, b, c), clipped to the triangle."""
    v0, v1, v2 = b - a, c - a, p - a
    d00 = (v0 * v0).sum(1)
    d01 = (v0 * v1).sum(1)
    d11 = (v1 * v1).sum(1)
    d20 = (v2 * v0).sum(1)
    d21 = (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) < 1e-30, 1e-30, den)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    bc = np.stack([1 - v - w, v, w], 1)
    bc = np.clip(bc, 0, None)
    return bc / np.maximum(bc.sum(1, keepdims=True), 1e-30)


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (n, 3)."""
    V = np.asarray(V, np.float64)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.zeros_like(V)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)


def face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return fn / np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)


@dataclass
class SurfaceMap:
    """Where each point of one mesh lies on another: a triangle and barycentric weights.

    Attributes:
        face: (n,) triangle ids on the other mesh.
        bary: (n, 3) barycentric weights.
        distance: (n,) distance to the other surface at registration.
        valid: (n,) bool, False where the point has no counterpart (too far, facing away).
    """

    face: np.ndarray
    bary: np.ndarray
    distance: np.ndarray
    valid: np.ndarray

    def apply(self, values: np.ndarray, F: np.ndarray) -> np.ndarray:
        """Interpolate per-vertex ``values`` (..., V_other, c) of the other mesh at these points."""
        tri = F[self.face]                                      # (n, 3)
        vals = np.asarray(values)
        return np.einsum("...nkc,nk->...nc", vals[..., tri, :], self.bary)


def surface_map(points: np.ndarray, normals: np.ndarray | None, V: np.ndarray, F: np.ndarray,
                max_distance: float = np.inf, min_normal_dot: float = -1.0) -> SurfaceMap:
    """Map ``points`` onto the mesh (V, F) by closest point; mark far or back-facing ones invalid."""
    dist, face, _, bary = closest_points(points, V, F)
    valid = dist <= max_distance
    if normals is not None and min_normal_dot > -1:
        fn = face_normals(np.asarray(V, np.float64), F)[face]
        valid &= (fn * normals).sum(1) >= min_normal_dot
    return SurfaceMap(face, bary, dist, valid)


def harmonic_fill(values: np.ndarray, known: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Values at the vertices not ``known`` replaced by the harmonic interpolation of their
    neighbours' (uniform Laplacian, Dirichlet on the known ones).

    Args:
        values: (..., V, C) per-vertex values.
        known: (V,) bool, the vertices whose values stay.
        triangles: (T, 3) the mesh whose edges define the neighbours.

    Returns:
        A copy of ``values``; an unknown vertex with no path to a known one gets 0.
    """
    vals = np.asarray(values, np.float64)
    n = vals.shape[-2]
    known = np.asarray(known, bool)
    u, k = np.nonzero(~known)[0], np.nonzero(known)[0]
    out = vals.copy()
    if len(u) == 0:
        return out
    A = vertex_adjacency(triangles, n)
    L = (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocsr()
    # a tiny diagonal keeps islands without a known vertex solvable (they get 0)
    solve = spla.factorized((L[u][:, u] + 1e-9 * sp.eye(len(u))).tocsc())
    Luk = L[u][:, k]
    flat = vals.reshape(-1, n, vals.shape[-1])
    res = out.reshape(-1, n, vals.shape[-1])
    for s in range(len(flat)):
        rhs = -(Luk @ flat[s, k])
        res[s, u] = np.stack([solve(rhs[:, c]) for c in range(rhs.shape[1])], 1)
    return res.reshape(vals.shape)


@dataclass
class Registration:
    """The source neutral deformed onto the target's surface, and the maps between them.

    Attributes:
        registered: (V_s, 3) source vertices after registration (in target space).
        scale, rotation, translation: the similarity from source space to target space.
        target_on_source: where each target vertex lies on the registered source surface.
        residual: mean distance of registered source vertices to the target, over the target
            diagonal.
        report: numbers for the logs.
    """

    registered: np.ndarray
    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    target_on_source: SurfaceMap
    residual: float
    report: dict = field(default_factory=dict)
    source_faces: np.ndarray | None = None
    target_skin: np.ndarray | None = None


def _normalized_laplacian(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    C = cotangent_weights(V, F)
    d = np.asarray(C.sum(1)).ravel()
    return (sp.eye(len(V)) - sp.diags(1.0 / np.maximum(d, 1e-30)) @ C).tocsr()


def register_landmarks_nicp(src_V: np.ndarray, src_F: np.ndarray, src_landmarks: np.ndarray,
                            tgt_V: np.ndarray, tgt_F: np.ndarray, tgt_landmarks: np.ndarray,
                            stiffness=(3.0, 1.0, 0.3, 0.1), iterations: int = 3,
                            landmark_weight: float = 1.0, max_distance: float = 0.05,
                            min_normal_dot: float = 0.5, tps_regularization: float = 0.01,
                            map_max_distance: float = 0.04) -> Registration:
    """Register a source head onto a target head from landmark vertices.

    1. similarity from the common landmarks; 2. thin-plate warp through them; 3. non-rigid ICP:
    closest-point targets (rejected when farther than ``max_distance`` of the target diagonal or
    when normals disagree), landmark targets, and a Laplacian term that keeps the warped source's
    local shape, relaxed step by step along ``stiffness``.

    Args:
        src_V, src_F: source neutral and triangles.
        src_landmarks: (68,) source vertex ids, -1 where unknown.
        tgt_V, tgt_F: target neutral and triangles.
        tgt_landmarks: (68,) target vertex ids, -1 where unknown.

    Returns:
        A :class:`Registration`.

    Raises:
        ValueError: fewer than 4 landmarks known on both.
    """
    src_V = np.asarray(src_V, np.float64)
    tgt_V = np.asarray(tgt_V, np.float64)
    sl = np.asarray(src_landmarks)
    tl = np.asarray(tgt_landmarks)
    common = np.nonzero((sl >= 0) & (tl >= 0))[0]
    if len(common) < 4:
        raise ValueError(f"registration needs at least 4 landmarks known on both characters, "
                         f"got {len(common)}; supply landmarks.json for both")
    si, ti = sl[common], tl[common]
    diag = float(np.linalg.norm(tgt_V.max(0) - tgt_V.min(0)))
    s, R, t = similarity_transform(src_V[si], tgt_V[ti])
    X = s * src_V @ R.T + t
    lm_err_sim = float(np.linalg.norm(X[si] - tgt_V[ti], axis=1).mean() / diag)
    X = tps_warp(X[si], tgt_V[ti], X, regularization=tps_regularization)
    X_warp = X.copy()
    Lap = _normalized_laplacian(X_warp, src_F)
    LtL = (Lap.T @ Lap).tocsr()
    delta_w = LtL @ X_warp
    n = len(X)
    S = sp.csr_matrix((np.ones(len(si)), (np.arange(len(si)), si)), shape=(len(si), n))
    StS = (S.T @ S).tocsr()
    St_t = S.T @ tgt_V[ti]
    history = []
    for alpha in stiffness:
        for _ in range(iterations):
            nrm = vertex_normals(X, src_F)
            sm = surface_map(X, nrm, tgt_V, tgt_F, max_distance * diag, min_normal_dot)
            C = sm.apply(tgt_V, tgt_F)
            w = sm.valid.astype(np.float64)
            A = sp.diags(w) + alpha * LtL + landmark_weight * StS
            b = w[:, None] * C + alpha * delta_w + landmark_weight * St_t
            X = spla.spsolve(A.tocsc(), b)
            history.append(float(sm.distance[sm.valid].mean() / diag) if sm.valid.any() else np.nan)
    used = np.unique(np.asarray(src_F).ravel())
    dist, _, _, _ = closest_points(X[used], tgt_V, tgt_F)
    tgt_n = vertex_normals(tgt_V, tgt_F)
    t_on_s = surface_map(tgt_V, tgt_n, X, src_F, map_max_distance * diag, 0.0)
    report = {"landmarks_used": int(len(common)), "landmark_error_similarity": lm_err_sim,
              "landmark_error_final": float(np.linalg.norm(X[si] - tgt_V[ti], axis=1).mean() / diag),
              "icp_history": history, "target_mapped_fraction": float(t_on_s.valid.mean())}
    return Registration(X.astype(np.float32), s, R, t, t_on_s, float(dist.mean() / diag), report)
