"""Backend ``deformation_transfer``: Sumner & Popovic 2004 on the landmark registration.

Per source triangle, the deformation gradient of each shape (with Sumner's fourth vertex along
the normal); each target triangle takes the gradient of the source triangle it lies on (rotated
into target space); the target positions solve the gradient-domain least squares
min_x sum_t area_t |grad_t x - Q_t grad_t x0|^2 + prior |x - x_wrap|^2_M, one factorisation for
all shapes, one solve per shape. The weak prior towards the wrap result fixes the translation
(nothing drifts) and keeps unmatched parts where the wrap puts them.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from framework.geometry.registration import face_normals, surface_map
from framework.registry import register

from .wrap import WrapBackend


def triangle_frames(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(..., T, 3, 3) columns v2-v1, v3-v1, n/sqrt(|n|) (Sumner's fourth vertex) of frames V (..., V, 3)."""
    a = V[..., F[:, 1], :] - V[..., F[:, 0], :]
    b = V[..., F[:, 2], :] - V[..., F[:, 0], :]
    n = np.cross(a, b)
    n = n / np.sqrt(np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30))
    return np.stack([a, b, n], -1)


def source_gradients(rest: np.ndarray, shapes: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Deformation gradients (K, T, 3, 3) of shapes (K, V, 3) relative to rest (V, 3)."""
    R = triangle_frames(rest.astype(np.float64), F)
    Rinv = np.linalg.pinv(R)
    return triangle_frames(shapes.astype(np.float64), F) @ Rinv[None]


@register("backend", "deformation_transfer")
class DeformationTransferBackend(WrapBackend):
    """Deformation transfer (Sumner & Popovic 2004) through the landmark registration.

    Args:
        landmarks: landmark set used for the registration: "all" (68), "inner49" or a list of ids.
        stiffness: non-rigid ICP Laplacian weights, relaxed in this order.
        icp_iterations: ICP iterations at each stiffness.
        max_distance: ICP rejects closest points farther than this (share of the target diagonal).
        prior_weight: weight of the pull towards the wrap result, relative to the gradient term.
        motion_registration: slide the registration until the source's motions match the target's
            rig (see ``wrap``); off: Sumner & Popovic's transfer on the landmark registration.
    """

    def __init__(self, landmarks: str | list[int] = "all", stiffness: list[float] = (3.0, 1.0, 0.3, 0.1),
                 icp_iterations: int = 3, max_distance: float = 0.05, prior_weight: float = 1e-3,
                 motion_registration: bool = False):
        super().__init__(landmarks, stiffness, icp_iterations, max_distance,
                         motion_registration=motion_registration)
        self.prior_weight = prior_weight

    def _transfer(self, source, target):
        reg = self.registration(source, target)
        names, Dwrap = self.wrapped_offsets(source, target, reg)
        return self.gradient_solve(source, target, reg, names, Dwrap)

    def gradient_solve(self, source, target, reg, names: list[str], Dwrap: np.ndarray) -> dict[str, np.ndarray]:
        """The shapes ``names`` solved from the source's deformation gradients, pulled weakly
        towards the wrapped offsets ``Dwrap`` (K, V_t, 3) of the same names."""
        import igl

        Fs, Ft = source.triangles.astype(np.int64), target.triangles.astype(np.int64)
        X0 = target.neutral.astype(np.float64)
        # which source triangle each target triangle lies on
        cent = X0[Ft].mean(1)
        skin = reg.source_faces if reg.source_faces is not None else np.arange(len(Fs))
        fmap = surface_map(cent, face_normals(X0, Ft), reg.registered, Fs[skin],
                           0.04 * target.diagonal, 0.0)
        fmap.face = skin[fmap.face]
        if reg.target_skin is not None:
            fmap.valid &= reg.target_skin[Ft].all(1)  # eyeballs, teeth ... stay still
        shapes = np.stack([source.blendshapes[n] for n in names])
        Q = source_gradients(source.neutral, shapes, Fs)[:, fmap.face]      # (K, Tt, 3, 3)
        Rm = reg.rotation
        Q = Rm[None, None] @ Q @ Rm.T[None, None]
        Q[:, ~fmap.valid] = np.eye(3)
        # zero-area triangles (common in artist meshes) have no gradient: leave them out
        area = 0.5 * igl.doublearea(X0, Ft)
        good = area > 1e-12 * target.diagonal ** 2
        Ft, Q, area = Ft[good], Q[:, good], area[good]
        G = igl.grad(X0, Ft)                                                # (3Tt, V)
        nt = len(Ft)
        A = sp.diags(np.tile(area, 3))
        GtA = (G.T @ A).tocsr()
        K = (GtA @ G).tocsr()
        M = sp.csr_matrix(igl.massmatrix(X0, Ft, igl.MASSMATRIX_TYPE_VORONOI))
        M.resize((len(X0), len(X0)))  # igl sizes it by the last referenced vertex
        # vertices on no (good) triangle have no mass: a little keeps them at the wrap result
        M = M + sp.eye(len(X0)) * (1e-6 * M.diagonal().mean())
        lam = self.prior_weight * K.diagonal().mean() / M.diagonal().mean()
        solve = spla.factorized((K + lam * M).tocsc())
        J0 = (G @ X0).reshape(3, nt, 3).transpose(1, 2, 0)   # J0[t, c, d] = d(coord c)/d(axis d)
        out = {}
        for k, n in enumerate(names):
            J = Q[k] @ J0                                     # target gradients of each coordinate
            g = J.transpose(2, 0, 1).reshape(3 * nt, 3)       # rows: axis d blocks, cols: coord c
            rhs = GtA @ g + lam * (M @ (X0 + Dwrap[k]))
            out[n] = solve(rhs)
        self.report_["dt/unmatched_triangles"] = float(1 - fmap.valid.mean())
        return out
