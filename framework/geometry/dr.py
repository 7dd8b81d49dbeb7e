"""Deformation Representation (DR) features: 9 numbers per vertex, forward and inverse.

For vertex i with one-ring neighbours j and cotangent weights c_ij (clamped >= 0), the local
deformation gradient T_i = argmin sum_j c_ij |e'_ij - T_i e_ij|^2 (e_ij = p_i - p_j at rest,
e'_ij deformed) is split by polar decomposition T_i = R_i S_i; the feature is log R_i (3, axis *
angle) and the upper triangle of the symmetric S_i (6). The rest pose maps to (0, I).

The inverse rebuilds T_i = exp(log R_i) S_i and solves L p = b with
b_i = 1/2 sum_j c_ij (T_i + T_j) e_ij, L the c-weighted graph Laplacian, prefactored once per mesh,
with one anchor vertex pinned to its rest position to fix the translation.

Everything is vectorised over a batch of frames: sparse products (scipy) for the one-rings and
the solves, element-wise work in torch on a "structure of arrays" (each 3x3 entry one (V, N)
tensor), which runs on every core; no Python loop over vertices. ``examples/bench_dr.py``
measures it (11k vertices, 2 cores: forward about 100 frames/s, inverse about 50).
"""
from __future__ import annotations

import contextlib
import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from ..errors import ShapeError
from .operators import cotangent_weights, vertex_adjacency

#: index pairs of the 6 stored entries of S (upper triangle, row major)
_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
FEATURE_DIM = 9


@contextlib.contextmanager
def _threads():
    """Run torch's element-wise work on every core torch may use (at least 2 where there are 2)."""
    before = torch.get_num_threads()
    torch.set_num_threads(max(before, min(os.cpu_count() or 1, 8)))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _cofactor(x):
    """The cofactor matrix (det X times X^{-T}) of 3x3 matrices stored as a grid of tensors."""
    return [[x[(a + 1) % 3][(b + 1) % 3] * x[(a + 2) % 3][(b + 2) % 3]
             - x[(a + 1) % 3][(b + 2) % 3] * x[(a + 2) % 3][(b + 1) % 3] for b in range(3)] for a in range(3)]


def _polar_step(x, eps):
    """One scaled Newton step X <- (g X + X^{-T} / g) / 2 on a 3x3 grid of tensors; returns the
    new grid, det X and the largest entry change."""
    c = _cofactor(x)
    det = x[0][0] * c[0][0] + x[0][1] * c[0][1] + x[0][2] * c[0][2]
    det = torch.where(det.abs() < eps, torch.full_like(det, eps), det)
    g = det.abs().pow(-1.0 / 3.0)
    h = 0.5 / (g * det)
    g = 0.5 * g
    new = [[g * x[a][b] + h * c[a][b] for b in range(3)] for a in range(3)]
    delta = max(float((new[a][b] - x[a][b]).abs().max()) for a in range(3) for b in range(3))
    return new, det, delta


def _polar_soa(T, iters: int = 20, tol: float = 1e-9):
    """Rotation factor of the polar decomposition of 3x3 matrices stored as a grid T[r][c] of
    equal-shape float64 tensors, by scaled Newton iteration (Higham's determinant scaling
    g = |det X|^{-1/3}; X^{-T} is the cofactor matrix over the determinant).

    The iteration converges quadratically and corrects itself, so it runs in float32 (half the
    memory traffic) until the entries settle to 1e-5, then in float64 to ``tol``: one or two
    double steps give full precision. Returns the R grid (float64) and the determinant of the
    last step's input, whose sign is det T's (< 0 where T is locally inverted)."""
    x = [[T[a][b].float() for b in range(3)] for a in range(3)]
    det = None
    for _ in range(iters):
        x, det, delta = _polar_step(x, 1e-30)
        if delta < 1e-5:
            break
    x = [[v.double() for v in row] for row in x]
    for _ in range(iters):
        x, det, delta = _polar_step(x, 1e-30)
        if delta < tol:
            break
    return x, det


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


def _log_rotation_soa(R):
    """Axis-angle components (3 tensors) of rotations stored as a grid R[r][c] of tensors."""
    tr = ((R[0][0] + R[1][1] + R[2][2] - 1.0) * 0.5).clamp(-1.0, 1.0)
    theta = torch.arccos(tr)
    w = [R[2][1] - R[1][2], R[0][2] - R[2][0], R[1][0] - R[0][1]]
    s = torch.sin(theta)
    small = s < 1e-6
    factor = torch.where(small, 0.5 + theta ** 2 / 12.0, theta / (2.0 * torch.where(small, torch.ones_like(s), s)))
    out = [wk * factor for wk in w]
    nearpi = small & (theta > 3.0)   # near pi the skew part vanishes: take the axis from R + I
    if bool(nearpi.any()):
        B = np.stack([np.stack([((R[a][b][nearpi] + (a == b)) * 0.5).numpy() for b in range(3)], -1)
                      for a in range(3)], -2)                              # (m, 3, 3)
        k = np.argmax(np.einsum("mii->mi", B), axis=1)
        axis = B[np.arange(len(k)), :, k]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        axis = torch.from_numpy(axis * theta[nearpi].numpy()[:, None])
        for a in range(3):
            out[a] = out[a].clone()
            out[a][nearpi] = axis[:, a].to(out[a].dtype)
    return out


def _exp_rotation_soa(wx, wy, wz):
    """Rotations (a 3x3 grid of tensors) of axis-angle components wx, wy, wz (Rodrigues)."""
    theta = torch.sqrt(wx * wx + wy * wy + wz * wz)
    small = theta < 1e-8
    safe = torch.where(small, torch.ones_like(theta), theta)
    a = torch.where(small, 1.0 - theta ** 2 / 6.0, torch.sin(theta) / safe)
    b = torch.where(small, 0.5 - theta ** 2 / 24.0, (1.0 - torch.cos(theta)) / safe ** 2)
    w = (wx, wy, wz)
    K = [[None, -wz, wy], [wz, None, -wx], [-wy, wx, None]]
    R = [[None] * 3 for _ in range(3)]
    for r in range(3):
        for c in range(3):
            kk = w[r] * w[c] - (theta * theta if r == c else 0.0)          # (K K)_rc = w_r w_c - |w|^2 d_rc
            R[r][c] = b * kk + (1.0 if r == c else a * K[r][c])
    return R


def _log_rotation(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (M, 3) of rotations (M, 3, 3)."""
    Rt = torch.from_numpy(np.asarray(R, np.float64))
    return torch.stack(_log_rotation_soa([[Rt[:, a, b] for b in range(3)] for a in range(3)]), 1).numpy()


def _exp_rotation(w: np.ndarray) -> np.ndarray:
    """Rotations (M, 3, 3) of axis-angle vectors (M, 3) (Rodrigues)."""
    wt = torch.from_numpy(np.asarray(w, np.float64))
    R = _exp_rotation_soa(wt[:, 0], wt[:, 1], wt[:, 2])
    return torch.stack([torch.stack(row, -1) for row in R], -2).numpy()


def _factor(A: sp.spmatrix, dtype=np.float64):
    """Solver of a symmetric positive definite sparse system: SuperLU with a minimum-degree
    ordering of A + A^T (a third less fill than its default column ordering on a face mesh,
    and solves of many right-hand sides that are as much faster)."""
    lu = spla.splu(sp.csc_matrix(A, dtype=dtype), permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True))
    return lambda b: lu.solve(np.asarray(b, dtype))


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
        self._faces_t = torch.from_numpy(np.asarray(triangles, dtype=np.int64))
        self._n0 = self._normals(V0[None])[0]
        self._wn = np.trace(Bs, axis1=1, axis2=2) / 3.0
        Bs += self._wn[:, None, None] * np.einsum("va,vb->vab", self._n0, self._n0)
        Binv = np.linalg.inv(Bs)

        def column(a):  # a per-vertex (V,) quantity as a (V, 1) tensor that broadcasts over frames
            return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))[:, None]

        self._Binv_t = [[column(Binv[:, k, c]) for c in range(3)] for k in range(3)]
        self._B_t = [[column(Bs[:, k, c]) for c in range(3)] for k in range(3)]
        self._n0_t = [column(self._n0[:, k]) for k in range(3)]
        self._wn_n0 = [column(self._wn * self._n0[:, k]) for k in range(3)]
        # refinement operator: min_p sum_i |A_i(p) - A_i^target|^2 / tr(B_i), A linear in p
        wts = sp.diags(1.0 / np.maximum(np.trace(Bs, axis1=1, axis2=2), 1e-30))
        self._WTw = [(W.T @ wts).tocsr() for W in self._W]
        M = sum(WTw @ W for WTw, W in zip(self._WTw, self._W))
        # inverse: b_i = 1/2 (T_i h_i + sum_j c_ij T_j e_ij), h_i = sum_j c_ij e_ij
        h = np.zeros((n, 3))
        np.add.at(h, i, c[:, None] * e)
        self._h_t = [column(h[:, k]) for k in range(3)]
        self._Ck = [sp.csr_matrix((c * e[:, k], (i, j)), shape=(n, n)) for k in range(3)]
        L = (sp.diags(np.asarray(self.C.sum(1)).ravel()) - self.C).tocsc()
        free = np.setdiff1d(np.arange(n), self.anchors)
        self._free = free
        self._L_fa = L[free][:, self.anchors]
        self._solve = _factor(L[free][:, free])
        M = M.tocsc()
        self._M_fa = M[free][:, self.anchors]
        self._solve_M = _factor(M[free][:, free])
        # the refinement's intermediate solves only feed the next normals: single precision
        # (6e-6 of the mesh size on ICT's head), a third faster; the last solve is double
        self._solve_M32 = _factor(M[free][:, free], np.float32)

    def _normals_v(self, Pv: torch.Tensor) -> torch.Tensor:
        """Unit area-weighted vertex normals (V, N, 3) of frames in vertex-major layout (V, N, 3)."""
        F = self._faces_t
        p0 = Pv[F[:, 0]]
        fn = torch.linalg.cross(Pv[F[:, 1]] - p0, Pv[F[:, 2]] - p0, dim=2)   # (T, N, 3)
        vn = torch.zeros_like(Pv)
        for k in range(3):
            vn.index_add_(0, F[:, k], fn)
        return vn / vn.norm(dim=2, keepdim=True).clamp_min(1e-30)

    def _normals(self, P: np.ndarray) -> np.ndarray:
        """Unit area-weighted vertex normals (N, V, 3) of frames (N, V, 3)."""
        Pv = torch.from_numpy(np.ascontiguousarray(np.asarray(P, np.float64).transpose(1, 0, 2)))
        return self._normals_v(Pv).permute(1, 0, 2).numpy()

    # ------------------------------------------------------------------ forward
    def _check(self, frames: np.ndarray, what: str) -> np.ndarray:
        frames = np.asarray(frames)
        if frames.ndim == 2:
            frames = frames[None]
        if frames.ndim != 3 or frames.shape[1:] != (self.n_vertices, 3):
            raise ShapeError(f"DeformationRepresentation.{what} expects frames (N, {self.n_vertices}, 3), "
                             f"got {frames.shape}")
        return frames

    def _gradients_soa(self, frames: np.ndarray) -> list[list[torch.Tensor]]:
        """T_i of a chunk of frames as a 3x3 grid of (V, N) float64 tensors (entry [r][c])."""
        n, N = self.n_vertices, len(frames)
        Pv = torch.from_numpy(np.ascontiguousarray(np.asarray(frames, np.float64).transpose(1, 0, 2)))
        flat = Pv.reshape(n, N * 3).numpy()
        G = [torch.from_numpy(W @ flat).view(n, N, 3) for W in self._W]     # G[k][:, :, r] = A_rk
        nrm = self._normals_v(Pv)
        A = [[G[k][:, :, r] + self._wn_n0[k] * nrm[:, :, r] for k in range(3)] for r in range(3)]
        return [[A[r][0] * self._Binv_t[0][c] + A[r][1] * self._Binv_t[1][c] + A[r][2] * self._Binv_t[2][c]
                 for c in range(3)] for r in range(3)]

    def gradients(self, frames: np.ndarray) -> np.ndarray:
        """Per-vertex deformation gradients T_i, (N, V, 3, 3) float64."""
        P = self._check(frames, "gradients")
        T = self._gradients_soa(P)
        return torch.stack([torch.stack(row, -1) for row in T], -2).permute(1, 0, 2, 3).numpy()

    def forward(self, frames: np.ndarray) -> np.ndarray:
        """DR features of frames.

        Args:
            frames: (N, V, 3) or (V, 3) absolute positions.

        Returns:
            (N, V, 9) float32: log R (3) and S's upper triangle (6) per vertex.
        """
        frames = self._check(frames, "forward")
        out = np.empty((len(frames), self.n_vertices, FEATURE_DIM), np.float32)
        with _threads():
            for s in range(0, len(frames), self.chunk):
                T = self._gradients_soa(frames[s:s + self.chunk])
                R, det = _polar_soa(T)
                S = [[sum(R[r][a] * T[r][b] for r in range(3)) for b in range(3)] for a in range(3)]
                f = [None] * FEATURE_DIM
                for k, (a, b) in enumerate(_SYM):
                    f[3 + k] = S[a][b] if a == b else 0.5 * (S[a][b] + S[b][a])
                f[:3] = _log_rotation_soa(R)
                feat = torch.stack(f, -1)                                   # (V, N, 9)
                neg = torch.nonzero(det < 0)
                if len(neg):                                                # locally inverted: see _fold_reflections
                    v, i = neg[:, 0], neg[:, 1]
                    Rn = torch.stack([torch.stack([R[a][b][v, i] for b in range(3)], -1) for a in range(3)], -2).numpy()
                    Sn = np.empty((len(v), 3, 3))
                    for k, (a, b) in enumerate(_SYM):
                        Sn[:, a, b] = Sn[:, b, a] = feat[v, i, 3 + k].numpy()
                    _fold_reflections(Rn, Sn)
                    feat[v, i, :3] = torch.from_numpy(_log_rotation(Rn))
                    for k, (a, b) in enumerate(_SYM):
                        feat[v, i, 3 + k] = torch.from_numpy(Sn[:, a, b])
                out[s:s + feat.shape[1]] = feat.permute(1, 0, 2).numpy()
        return out

    def identity_feature(self) -> np.ndarray:
        """The feature of the rest pose, (V, 9): zero rotation, S = I."""
        f = np.zeros((self.n_vertices, FEATURE_DIM), np.float32)
        f[:, 3], f[:, 6], f[:, 8] = 1.0, 1.0, 1.0
        return f

    # ------------------------------------------------------------------ inverse
    def inverse(self, features: np.ndarray, refine: int = 3) -> np.ndarray:
        """Vertex positions from DR features (prefactored sparse solves for the whole batch).

        ``refine=0`` is the seed's solve: L p = b, b_i = 1/2 sum_j c_ij (T_i + T_j) e_ij. That
        solve is not exact: at very short edges that stretch (lip corners opening) it leaves
        errors of a few 1e-3 of the mesh size. ``refine >= 1`` instead solves, ``refine`` times, the
        linear least squares min_p sum_i |A_i(p) - T_i B_i + w_i n_i n0_i^T|^2 / tr B_i, where
        A_i(p) = sum_j c_ij (p_i - p_j) e_ij^T is linear in p and only the deformed normal n_i is
        held fixed: at the first solve it is the rest normal carried by the gradient (as a linear
        map carries normals: cofactor(T_i) n0_i, normalised), then the normal of the previous
        solve. Features of a real mesh are
        its fixed point, so a round trip becomes exact.

        Args:
            features: (N, V, 9) or (V, 9).
            refine: least-squares solves (0 = the seed's inverse alone).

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
        with _threads():
            for s in range(0, len(feats), self.chunk):
                fv = torch.from_numpy(np.ascontiguousarray(feats[s:s + self.chunk].transpose(1, 0, 2))).double()
                n_f = fv.shape[1]
                f = [fv[:, :, k] for k in range(FEATURE_DIM)]
                Sg = [[None] * 3 for _ in range(3)]
                for k, (a, b) in enumerate(_SYM):
                    Sg[a][b] = Sg[b][a] = f[3 + k]
                Rg = _exp_rotation_soa(f[0], f[1], f[2])
                T = [[sum(Rg[r][k] * Sg[k][c] for k in range(3)) for c in range(3)] for r in range(3)]
                anchor_pos = np.tile(self.rest[self.anchors], (1, n_f))  # (A, N*3)
                sol = np.empty((n, n_f * 3))
                sol[self.anchors] = anchor_pos

                def column_major(Y, k):   # (V, N*3) with column k of each 3x3, row r innermost
                    return torch.stack([Y[0][k], Y[1][k], Y[2][k]], -1).reshape(n, n_f * 3).numpy()

                if refine <= 0:
                    b = torch.stack([sum(T[r][c] * self._h_t[c] for c in range(3)) for r in range(3)], -1)
                    b = b.reshape(n, n_f * 3).numpy()
                    for k in range(3):
                        b = b + self._Ck[k] @ column_major(T, k)
                    rhs_f = 0.5 * b[self._free] - self._L_fa @ anchor_pos
                    sol[self._free] = self._solve(rhs_f)
                    out[s:s + n_f] = sol.reshape(n, n_f, 3).transpose(1, 0, 2)
                    continue
                TB = [[sum(T[r][k] * self._B_t[k][c] for k in range(3)) for c in range(3)] for r in range(3)]
                cof = _cofactor(T)
                nrm = torch.stack([sum(cof[r][c] * self._n0_t[c] for c in range(3)) for r in range(3)], -1)
                nrm = nrm / nrm.norm(dim=2, keepdim=True).clamp_min(1e-30)
                for step in range(refine):
                    Y = [[TB[r][k] - self._wn_n0[k] * nrm[:, :, r] for k in range(3)] for r in range(3)]
                    rhs = sum(self._WTw[k] @ column_major(Y, k) for k in range(3))
                    rhs_f = rhs[self._free] - self._M_fa @ anchor_pos
                    last = step + 1 == refine
                    sol[self._free] = (self._solve_M if last else self._solve_M32)(rhs_f)
                    if not last:
                        nrm = self._normals_v(torch.from_numpy(sol).view(n, n_f, 3).float()).double()
                out[s:s + n_f] = sol.reshape(n, n_f, 3).transpose(1, 0, 2)
        return out


def piece_anchors(vertices: np.ndarray, triangles: np.ndarray, anchor=0) -> np.ndarray:
    """The anchors given, plus the least-z vertex of every connected piece (isolated vertices
    included) that has none: one pinned vertex per piece keeps every solve non-singular."""
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    given = np.unique(np.atleast_1d(np.asarray(anchor, dtype=np.int64)))
    _, label = connected_components(vertex_adjacency(triangles, n), directed=False)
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
