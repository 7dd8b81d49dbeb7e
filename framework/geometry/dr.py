"""Deformation Representation (DR) features: 9 numbers per vertex, forward and inverse.

For vertex i with one-ring neighbours j and cotangent weights c_ij (clamped >= 0), the local
deformation gradient T_i = argmin sum_j c_ij |e'_ij - T_i e_ij|^2 (e_ij = p_i - p_j at rest,
e'_ij deformed) is split by polar decomposition T_i = R_i S_i; the feature is log R_i (3, axis *
angle) and the upper triangle of the symmetric S_i (6). The rest pose maps to (0, I).

The inverse rebuilds T_i = exp(log R_i) S_i and solves L p = b with
b_i = 1/2 sum_j c_ij (T_i + T_j) e_ij, L the c-weighted graph Laplacian, prefactored once per mesh,
with one anchor vertex pinned to its rest position to fix the translation.

Everything is vectorised over a batch of frames with sparse products; no Python loop over
vertices.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ShapeError

#: index pairs of the 6 stored entries of S (upper triangle, row major)
_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
FEATURE_DIM = 9


def cotangent_weights(V: np.ndarray, F: np.ndarray, floor: float = 1e-4) -> sp.csr_matrix:
    """Symmetric (V, V) matrix of edge weights c_ij = (cot a + cot b) / 2, clamped to >= 0.

    Negative weights (obtuse triangles) are clamped to ``floor`` times the mean weight so that
    the graph stays connected and the Laplacian stays positive semi-definite.

    Args:
        V: (V, 3) vertices.
        F: (T, 3) triangles.
    """
    import igl

    L = igl.cotmatrix(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))
    C = sp.csr_matrix(L, dtype=np.float64)
    C.setdiag(0)
    C.eliminate_zeros()
    C.data[~np.isfinite(C.data)] = 0.0  # zero-area triangles of artist meshes
    finite = np.abs(C.data[C.data != 0])
    mean = float(finite.mean()) if len(finite) else 1.0
    C.data = np.maximum(C.data, floor * mean)
    return C


def _polar_newton(T: np.ndarray, iters: int = 20, tol: float = 1e-9, return_det: bool = False):
    """Rotation factor of a batch of 3x3 matrices (M, 3, 3) by scaled Newton iteration.

    X <- (g X + X^{-T} / g) / 2 with Higham's determinant scaling g = |det X|^{-1/3}; X^{-T} is
    the cofactor matrix over the determinant. Works on the 9 entries as separate arrays (no
    Python loop over matrices, no temporaries of 3x3 shape).
    """
    x = [[np.ascontiguousarray(T[:, a, b], dtype=np.float64) for b in range(3)] for a in range(3)]
    for _ in range(iters):
        c = [[x[(a + 1) % 3][(b + 1) % 3] * x[(a + 2) % 3][(b + 2) % 3]
              - x[(a + 1) % 3][(b + 2) % 3] * x[(a + 2) % 3][(b + 1) % 3] for b in range(3)]
             for a in range(3)]
        det = x[0][0] * c[0][0] + x[0][1] * c[0][1] + x[0][2] * c[0][2]
        det = np.where(np.abs(det) < 1e-30, 1e-30, det)
        g = np.abs(det) ** (-1.0 / 3.0)
        h = 0.5 / (g * det)
        g = 0.5 * g
        delta = 0.0
        for a in range(3):
            for b in range(3):
                new = g * x[a][b] + h * c[a][b]
                delta = max(delta, float(np.abs(new - x[a][b]).max()))
                x[a][b] = new
        if delta < tol:
            break
    R = np.empty_like(T, dtype=np.float64)
    for a in range(3):
        for b in range(3):
            R[:, a, b] = x[a][b]
    return (R, det) if return_det else R


def _fold_reflections(R: np.ndarray, S: np.ndarray, det: np.ndarray | None = None) -> None:
    """Make R a proper rotation where T is locally inverted (det T < 0), in place.

    There the polar factor Q is a reflection (det -1) and has no log. With v the eigenvector of
    the smallest eigenvalue lam of S, T = (Q (I - 2 v v^T)) (S - 2 lam v v^T): a rotation times
    a symmetric S that is negative along v only, so T is still reproduced exactly.
    """
    if det is None:
        det = np.linalg.det(R)
    neg = np.nonzero(det < 0)[0]
    if len(neg) == 0:
        return
    lam, vec = np.linalg.eigh(S[neg])
    v = vec[:, :, 0]
    H = np.eye(3)[None] - 2.0 * v[:, :, None] * v[:, None, :]
    R[neg] = R[neg] @ H
    S[neg] = S[neg] - 2.0 * lam[:, 0, None, None] * v[:, :, None] * v[:, None, :]


def _log_rotation(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (M, 3) of rotations (M, 3, 3)."""
    tr = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) * 0.5, -1.0, 1.0)
    theta = np.arccos(tr)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    s = np.sin(theta)
    small = s < 1e-6
    factor = np.where(small, 0.5 + theta ** 2 / 12.0, theta / (2.0 * np.where(small, 1.0, s)))
    out = w * factor[:, None]
    # near pi the skew part vanishes: take the axis from R + I
    nearpi = small & (theta > 3.0)
    if nearpi.any():
        B = (R[nearpi] + np.eye(3)) * 0.5
        k = np.argmax(np.einsum("mii->mi", B), axis=1)
        axis = B[np.arange(len(k)), :, k]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        out[nearpi] = axis * theta[nearpi, None]
    return out


def _exp_rotation(w: np.ndarray) -> np.ndarray:
    """Rotations (M, 3, 3) of axis-angle vectors (M, 3) (Rodrigues)."""
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    a = np.where(small, 1.0 - theta ** 2 / 6.0, np.sin(theta) / np.where(small, 1.0, theta))
    b = np.where(small, 0.5 - theta ** 2 / 24.0, (1.0 - np.cos(theta)) / np.where(small, 1.0, theta) ** 2)
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return np.eye(3)[None] + a[:, None, None] * K + b[:, None, None] * (K @ K)


class DeformationRepresentation:
    """DR features of one mesh: ``forward`` frames -> features, ``inverse`` features -> frames.

    Args:
        vertices: (V, 3) rest positions.
        triangles: (T, 3) vertex ids.
        anchor: vertex pinned to its rest position by ``inverse`` (fixes the translation, which DR
            does not encode); pick one that the expressions do not move, see :func:`choose_anchor`.
            A mesh of several pieces (skin, eyes, teeth) needs one per piece: pass a list, or the
            piece without one gets its least-z vertex pinned (else its solve would be singular).
        chunk: frames per batch (bounds memory: about chunk * V * 300 bytes).
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, anchor=0, chunk: int = 64):
        V0 = np.asarray(vertices, dtype=np.float64)
        self.n_vertices = len(V0)
        self.rest = V0
        self.anchors = piece_anchors(V0, triangles, anchor)
        self.anchor = int(self.anchors[0])
        self.chunk = int(chunk)
        C = cotangent_weights(V0, triangles).tocoo()
        i, j, c = C.row, C.col, C.data
        e = V0[i] - V0[j]                                    # e_ij for each directed edge
        n = self.n_vertices
        self.C = C.tocsr()
        # W_k p' gives column k of A_i = sum_j c_ij e'_ij e_ij^T, for all i at once
        self._W = []
        for k in range(3):
            off = sp.csr_matrix((-c * e[:, k], (i, j)), shape=(n, n))
            diag = np.asarray(sp.csr_matrix((c * e[:, k], (i, j)), shape=(n, n)).sum(1)).ravel()
            self._W.append((off + sp.diags(diag)).tocsr())
        B = np.einsum("e,ea,eb->eab", c, e, e)
        Bs = np.zeros((n, 3, 3))
        np.add.at(Bs, i, B)
        # A one-ring is nearly flat, so its edges say little about the normal direction (and
        # nothing at all at low-valence boundary corners): add the unit vertex normal as a fourth
        # "edge" (as deformation transfer does), weighted like an average edge of the ring.
        F = np.asarray(triangles, dtype=np.int64)
        self._faces = F
        nf = len(F)
        self._vf = sp.csr_matrix((np.ones(3 * nf), (F.ravel(), np.repeat(np.arange(nf), 3))),
                                 shape=(n, nf))
        self._n0 = self._normals(V0[None])[0]
        self._wn = np.trace(Bs, axis1=1, axis2=2) / 3.0
        Bs += self._wn[:, None, None] * np.einsum("va,vb->vab", self._n0, self._n0)
        self._B = Bs
        self._Binv = np.linalg.inv(Bs)
        # refinement operator: min_p sum_i |A_i(p) - A_i^target|^2 / tr(B_i), A linear in p
        wts = sp.diags(1.0 / np.maximum(np.trace(Bs, axis1=1, axis2=2), 1e-30))
        M = sum(W.T @ wts @ W for W in self._W)
        self._wts = wts
        # inverse: b_i = 1/2 (T_i h_i + sum_j c_ij T_j e_ij), h_i = sum_j c_ij e_ij
        h = np.zeros((n, 3))
        np.add.at(h, i, c[:, None] * e)
        self._hvec = h
        self._Ck = [sp.csr_matrix((c * e[:, k], (i, j)), shape=(n, n)) for k in range(3)]
        L = (sp.diags(np.asarray(self.C.sum(1)).ravel()) - self.C).tocsc()
        free = np.setdiff1d(np.arange(n), self.anchors)
        self._free = free
        self._L_fa = L[free][:, self.anchors]
        self._solve = spla.factorized(L[free][:, free].tocsc())
        M = M.tocsc()
        self._M_fa = M[free][:, self.anchors]
        self._solve_M = spla.factorized(M[free][:, free].tocsc())

    def _normals(self, P: np.ndarray) -> np.ndarray:
        """Unit area-weighted vertex normals (N, V, 3) of frames (N, V, 3)."""
        F = self._faces
        a = P[:, F[:, 1]] - P[:, F[:, 0]]
        b = P[:, F[:, 2]] - P[:, F[:, 0]]
        N, nf = a.shape[:2]
        fn = np.empty((nf, N, 3))
        fn[..., 0] = (a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]).T
        fn[..., 1] = (a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]).T
        fn[..., 2] = (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]).T
        vn = (self._vf @ fn.reshape(nf, N * 3)).reshape(-1, N, 3).transpose(1, 0, 2)
        return vn / np.maximum(np.linalg.norm(vn, axis=2, keepdims=True), 1e-30)

    # ------------------------------------------------------------------ forward
    def _check(self, frames: np.ndarray, what: str) -> np.ndarray:
        frames = np.asarray(frames)
        if frames.ndim == 2:
            frames = frames[None]
        if frames.ndim != 3 or frames.shape[1:] != (self.n_vertices, 3):
            raise ShapeError(f"DeformationRepresentation.{what} expects frames (N, {self.n_vertices}, 3), "
                             f"got {frames.shape}")
        return frames

    def gradients(self, frames: np.ndarray) -> np.ndarray:
        """Per-vertex deformation gradients T_i, (N, V, 3, 3) float64."""
        P = self._check(frames, "gradients").astype(np.float64)
        N, n = P.shape[0], self.n_vertices
        flat = P.transpose(1, 0, 2).reshape(n, N * 3)                 # (V, N*3)
        A = np.stack([(W @ flat).reshape(n, N, 3) for W in self._W], -1)  # (V, N, 3 rows, 3 k)
        nrm = self._normals(P).transpose(1, 0, 2)                      # (V, N, 3)
        A += self._wn[:, None, None, None] * nrm[:, :, :, None] * self._n0[:, None, None, :]
        return np.matmul(A, self._Binv[:, None]).transpose(1, 0, 2, 3)

    def forward(self, frames: np.ndarray) -> np.ndarray:
        """DR features of frames.

        Args:
            frames: (N, V, 3) or (V, 3) absolute positions.

        Returns:
            (N, V, 9) float32: log R (3) and S's upper triangle (6) per vertex.
        """
        frames = self._check(frames, "forward")
        out = np.empty((len(frames), self.n_vertices, FEATURE_DIM), np.float32)
        for s in range(0, len(frames), self.chunk):
            T = self.gradients(frames[s:s + self.chunk])
            n_f = T.shape[0]
            Tm = T.reshape(-1, 3, 3)
            R, det = _polar_newton(Tm, return_det=True)
            S = np.transpose(R, (0, 2, 1)) @ Tm
            S = 0.5 * (S + np.transpose(S, (0, 2, 1)))
            _fold_reflections(R, S, det)
            f = np.empty((len(Tm), FEATURE_DIM))
            f[:, :3] = _log_rotation(R)
            for k, (a, b) in enumerate(_SYM):
                f[:, 3 + k] = S[:, a, b]
            out[s:s + n_f] = f.reshape(n_f, self.n_vertices, FEATURE_DIM)
        return out

    def identity_feature(self) -> np.ndarray:
        """The feature of the rest pose, (V, 9): zero rotation, S = I."""
        f = np.zeros((self.n_vertices, FEATURE_DIM), np.float32)
        f[:, 3], f[:, 6], f[:, 8] = 1.0, 1.0, 1.0
        return f

    # ------------------------------------------------------------------ inverse
    def inverse(self, features: np.ndarray, refine: int = 3) -> np.ndarray:
        """Vertex positions from DR features (prefactored sparse solves for the whole batch).

        The first solve is the seed's: L p = b, b_i = 1/2 sum_j c_ij (T_i + T_j) e_ij. That
        solve is not exact: at very short edges that stretch (lip corners opening) it leaves
        errors of a few 1e-3 of the mesh size. ``refine`` more steps then solve the linear least
        squares min_p sum_i |A_i(p) - T_i B_i + w_i n_i(p_k) n0_i^T|^2 / tr B_i, where
        A_i(p) = sum_j c_ij (p_i - p_j) e_ij^T is linear in p and only the normal term is taken
        from the previous estimate p_k; features of a real mesh are its fixed point, so a round
        trip becomes exact.

        Args:
            features: (N, V, 9) or (V, 9).
            refine: refinement steps after the seed's solve (0 = the seed's inverse alone).

        Returns:
            (N, V, 3) float32 positions; the anchor vertex sits at its rest position.
        """
        feats = np.asarray(features)
        if feats.ndim == 2:
            feats = feats[None]
        if feats.ndim != 3 or feats.shape[1:] != (self.n_vertices, FEATURE_DIM):
            raise ShapeError(f"DeformationRepresentation.inverse expects features (N, {self.n_vertices}, 9), "
                             f"got {feats.shape}")
        out = np.empty((len(feats), self.n_vertices, 3), np.float32)
        n = self.n_vertices
        for s in range(0, len(feats), self.chunk):
            f = feats[s:s + self.chunk].astype(np.float64)
            n_f = len(f)
            fm = f.reshape(-1, FEATURE_DIM)
            S = np.empty((len(fm), 3, 3))
            for k, (a, b) in enumerate(_SYM):
                S[:, a, b] = fm[:, 3 + k]
                S[:, b, a] = fm[:, 3 + k]
            T = (_exp_rotation(fm[:, :3]) @ S).reshape(n_f, n, 3, 3)
            b = np.einsum("nvab,vb->nva", T, self._hvec)
            Tv = T.transpose(1, 0, 2, 3)                           # (V, N, 3, 3)
            for k in range(3):
                b += (self._Ck[k] @ Tv[:, :, :, k].reshape(n, n_f * 3)).reshape(n, n_f, 3).transpose(1, 0, 2)
            b *= 0.5
            rhs = b.transpose(1, 0, 2).reshape(n, n_f * 3)          # (V, N*3)
            anchor_pos = np.tile(self.rest[self.anchors], (1, n_f))  # (A, N*3)
            rhs_f = rhs[self._free] - self._L_fa @ anchor_pos
            sol = np.empty((n, n_f * 3))
            sol[self._free] = self._solve(rhs_f)
            sol[self.anchors] = anchor_pos
            P = sol.reshape(n, n_f, 3).transpose(1, 0, 2)
            if refine:
                TB = np.matmul(T, self._B[None])                      # (N, V, 3, 3): A target
            for _ in range(refine):
                nrm = self._normals(P)                                 # (N, V, 3)
                Y = TB - self._wn[None, :, None, None] * nrm[..., :, None] * self._n0[None, :, None, :]
                Yv = Y.transpose(1, 0, 2, 3)                           # (V, N, 3, 3)
                rhs = sum(self._W[k].T @ (self._wts @ Yv[:, :, :, k].reshape(n, n_f * 3)) for k in range(3))
                rhs_f = rhs[self._free] - self._M_fa @ anchor_pos
                sol[self._free] = self._solve_M(rhs_f)
                P = sol.reshape(n, n_f, 3).transpose(1, 0, 2)
            out[s:s + n_f] = P
        return out


def piece_anchors(vertices: np.ndarray, triangles: np.ndarray, anchor=0) -> np.ndarray:
    """The anchors given, plus the least-z vertex of every connected piece (isolated vertices
    included) that has none: one pinned vertex per piece keeps every solve non-singular."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    given = np.unique(np.atleast_1d(np.asarray(anchor, dtype=np.int64)))
    T = np.asarray(triangles, dtype=np.int64)
    i = np.concatenate([T[:, 0], T[:, 1], T[:, 2]])
    j = np.concatenate([T[:, 1], T[:, 2], T[:, 0]])
    _, label = connected_components(sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n)), directed=False)
    have = set(label[given].tolist())
    extra = []
    z = np.asarray(vertices)[:, 2]
    for piece in np.setdiff1d(np.unique(label), list(have)):
        ids = np.nonzero(label == piece)[0]
        extra.append(int(ids[np.argmin(z[ids])]))
    return np.concatenate([given, np.array(extra, dtype=np.int64)])


def choose_anchor(neutral: np.ndarray, frames: np.ndarray | None = None) -> int:
    """The vertex that moves least over ``frames`` (ties: farthest behind the face), for pinning.

    Args:
        neutral: (V, 3).
        frames: (N, V, 3) or None; without frames, the vertex with the smallest z (the back of a
            head facing +Z).
    """
    neutral = np.asarray(neutral)
    if frames is None or len(frames) == 0:
        return int(np.argmin(neutral[:, 2]))
    motion = np.zeros(len(neutral))
    for s in range(0, len(frames), 256):  # in chunks: no copy of a big performance
        motion = np.maximum(motion, np.linalg.norm(np.asarray(frames[s:s + 256]) - neutral[None], axis=2).max(0))
    z = neutral[:, 2]
    zn = (z - z.min()) / (np.ptp(z) + 1e-12)
    return int(np.argmin(motion + 1e-6 * (np.ptp(neutral) + 1e-12) * zn))
