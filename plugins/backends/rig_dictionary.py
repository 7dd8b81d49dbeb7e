"""Backend ``rig_dictionary``: a geometric transfer refined by the target's own animation.

The seed's premise is that the target's own animation carries its style. This backend uses it
without mined pairs: the target's frames are explained as sparse, non-negative combinations of
one atom per ARKit shape, the atoms starting from (and pulled towards) a geometric transfer
(deformation transfer by default). Alternating:

- codes: W = argmin_{W >= 0} |F - W D|^2 + alpha |W|_1 (FISTA, all frames at once);
- atoms: D = argmin |F - W D|^2 + mu |D - D0|^2 (one K x K solve for every vertex),
  then each atom's change is kept only where its geometric transfer moves (its support): the
  transfer says *where* a shape acts, the target's animation says *how* it moves there. A rig
  that ties left and right cannot then smear a one-sided shape onto the other side.
Frames fix an atom's shape but not its size (W D = (W / a)(a D)), so each atom finally takes the
geometric transfer's size.

It tells which case it is in without ground truth: atoms that the animation does not use, or
that explain too little of the frames, stay at the geometric transfer (``report_`` lists them).
"""
from __future__ import annotations

import numpy as np

from framework.dataset import character_frames
from framework.geometry.operators import vertex_adjacency
from framework.registry import check_name, create, load_plugins, register

from .wrap import WrapBackend


def nonneg_sparse_codes(F: np.ndarray, D: np.ndarray, alpha: float, iters: int = 150,
                        W0: np.ndarray | None = None) -> np.ndarray:
    """argmin_{W >= 0} 1/2 |F - W D|^2 + alpha sum W by FISTA. F (N, P), D (K, P) -> W (N, K)."""
    G = D @ D.T
    B = (F @ D.T.astype(F.dtype)).astype(np.float64)  # F may be float32 (big animations): no float64 copy of it
    L = float(np.linalg.eigvalsh(G).max()) + 1e-12
    W = np.zeros((len(F), len(D))) if W0 is None else W0.copy()
    Y, t = W.copy(), 1.0
    # in place, in the same order of operations (the same codes bit for bit): a fresh (N, K) array
    # per operation cost half the loop's time
    step, Wn = np.empty_like(W), np.empty_like(W)
    for _ in range(iters):
        np.matmul(Y, G, out=step)                 # Wn = max(Y - (Y G - B + alpha) / L, 0)
        step -= B
        step += alpha
        step /= L
        np.subtract(Y, step, out=Wn)
        np.maximum(Wn, 0.0, out=Wn)
        tn = (1 + np.sqrt(1 + 4 * t * t)) / 2
        np.subtract(Wn, W, out=Y)                 # Y = Wn + (t - 1) / tn (Wn - W)
        Y *= (t - 1) / tn
        Y += Wn
        W, Wn, t = Wn, W, tn
    return W


#: offsets of the frames are held in float64 up to this size, in float32 above it (a 26,719-vertex
#: head with 4,800 frames: 1.5 GB instead of 3 GB, and no float64 temporaries of that size)
FRAMES_FLOAT64_BYTES = 2**30


def frame_offsets(frames: np.ndarray, neutral: np.ndarray) -> np.ndarray:
    """(N, 3V) offsets of ``frames`` (N, V, 3) from ``neutral``, built in blocks (no full-size
    temporaries); float64 while that fits :data:`FRAMES_FLOAT64_BYTES`, float32 above it."""
    n = len(frames)
    dtype = np.float64 if 8 * frames[0].size * n <= FRAMES_FLOAT64_BYTES else np.float32
    out = np.empty((n, frames[0].size), dtype)
    N0 = np.asarray(neutral, np.float64).ravel()
    for i in range(0, n, 256):
        block = np.asarray(frames[i:i + 256], np.float64)
        out[i:i + len(block)] = block.reshape(len(block), -1) - N0
    return out


def region_masks(D: np.ndarray, triangles: np.ndarray, support: float, rings: int = 1) -> np.ndarray:
    """(K, V) soft masks in [0, 1] where each offset field of D (K, V, 3) moves.

    A vertex is fully in when it moves at least ``support`` of the field's largest motion; the
    mask is then widened by ``rings`` rings of neighbours (the max with the ring mean).
    """
    import scipy.sparse as sp

    mag = np.linalg.norm(D, axis=2)
    m = np.clip(mag / np.maximum(mag.max(1, keepdims=True) * max(support, 1e-9), 1e-30), 0, 1)
    n = D.shape[1]
    A = vertex_adjacency(triangles, n) + sp.eye(n)
    A = sp.diags(1.0 / np.asarray(A.sum(1)).ravel()) @ A
    for _ in range(rings):
        m = np.maximum(m, (A @ m.T).T)
    return m


def geometric_starts(backend, source, target) -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
    """The shapes of ``backend.init`` (a geometric backend) with ``backend``'s registration
    settings, and the other starts that backend offers (``alternatives_``, name -> shapes: hybrid's
    deformation transfer alone); its report goes into ``backend.report_``."""
    load_plugins()
    more = {"motion_registration": True} if getattr(backend, "motion_registration", False) else {}
    geo = create("backend", backend.init, landmarks=backend.landmarks, stiffness=backend.stiffness,
                 icp_iterations=backend.icp_iterations, max_distance=backend.max_distance, **more)
    base = geo.transfer(source, target)
    backend.report_.update(geo.report_)
    return base, getattr(geo, "alternatives_", None) or {}


def geometric_transfer(backend, source, target) -> dict[str, np.ndarray]:
    """The shapes of ``backend.init`` (:func:`geometric_starts`' first): the start of the backends
    that refine."""
    return geometric_starts(backend, source, target)[0]


class MixedExpressions:
    """For backends that refine the shapes together rather than one source shape at a time
    (a pose run through the refinement alone would be refined as if it were a shape set):
    ``_transfer`` stores its result with :meth:`_keep`, and a pose is transferred as the
    non-negative mix of the source's shapes that makes it, applied to those refined shapes."""

    def _keep(self, source, target, shapes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self.fitted_for_, self.shapes_ = (id(source), id(target)), shapes
        return shapes

    def _transfer_expressions(self, source, target, expressions):
        """A pose = a non-negative mix of the source's shapes (least squares), then the same
        mix of the refined target shapes; the part of the pose outside the mix is reported."""
        from scipy.optimize import nnls

        if getattr(self, "fitted_for_", None) != (id(source), id(target)):
            self._transfer(source, target)
        names = list(self.shapes_)
        B = np.stack([source.blendshapes[n] - source.neutral for n in names]).reshape(len(names), -1)
        T = np.stack([self.shapes_[n] - target.neutral for n in names])
        out, residuals = {}, []
        for e, pose in expressions.items():
            d = (pose - source.neutral).ravel().astype(np.float64)
            w, r = nnls(B.T.astype(np.float64), d)
            residuals.append(r / max(np.linalg.norm(d), 1e-12))
            out[e] = target.neutral + np.tensordot(w, T, 1)
        self.report_["expressions/unexplained_mean"] = float(np.mean(residuals)) if residuals else 0.0
        return out


@register("backend", "rig_dictionary")
class RigDictionaryBackend(MixedExpressions, WrapBackend):
    """Geometric transfer refined into a sparse dictionary of the target's own frames.

    Args:
        landmarks: landmark set used for the registration: "all" (68), "inner49" or a list of ids.
        stiffness: non-rigid ICP Laplacian weights, relaxed in this order.
        icp_iterations: ICP iterations at each stiffness.
        max_distance: ICP rejects closest points farther than this (share of the target diagonal).
        init: the geometric backend giving the starting atoms ("deformation_transfer" or "wrap").
        iterations: alternations of codes and atoms.
        sparsity: L1 weight of the codes, relative to the mean atom energy.
        prior: pull of each atom towards its geometric transfer, relative to the codes' energy.
        support: an atom may change only where its geometric transfer moves more than this share
            of its largest motion (smoothly widened by one ring).
        n_frames: frames sampled from the target's rig when it has no animation.
        min_usage: atoms used (in code energy) less than this share of the mean stay geometric.
        seed: seed of the frame sampling.
        motion_registration: slide the registration until the source's motions match the target's
            (see ``wrap``); off here, as this backend was measured; ``rig_regions`` turns it on.
    """

    def __init__(self, landmarks: str | list[int] = "all", stiffness: list[float] = (3.0, 1.0, 0.3, 0.1),
                 icp_iterations: int = 3, max_distance: float = 0.05,
                 init: str = "deformation_transfer", iterations: int = 8, sparsity: float = 0.05,
                 prior: float = 0.05, support: float = 0.05, n_frames: int = 1200,
                 min_usage: float = 0.05, seed: int = 0, motion_registration: bool = False):
        super().__init__(landmarks, stiffness, icp_iterations, max_distance,
                         motion_registration=motion_registration)
        self.init = check_name("backend.init", "backend", init)
        self.iterations = iterations
        self.sparsity = sparsity
        self.prior = prior
        self.support = support
        self.n_frames = n_frames
        self.min_usage = min_usage
        self.seed = seed

    def _support_masks(self, D0: np.ndarray, target) -> np.ndarray:
        """(K, V) soft masks where each geometric atom moves, widened by one ring."""
        return region_masks(D0, target.triangles, self.support)

    def _transfer(self, source, target):
        return self._keep(source, target, self.refine(geometric_transfer(self, source, target), target))

    def refine(self, base: dict[str, np.ndarray], target) -> dict[str, np.ndarray]:
        """The geometric transfers ``base`` (name -> (V, 3) absolute) refined into the dictionary
        of the target's frames (its animation, or frames sampled from its rig); ``base`` itself
        when the target has neither."""
        names = list(base)
        N0 = target.neutral.astype(np.float64)
        D0 = np.stack([base[n] - N0 for n in names])                  # (K, V, 3)
        if (target.animation is not None and len(target.animation)) or target.rig or target.blendshapes:
            frames = character_frames(target, self.n_frames, self.seed)
        else:
            self.report_["dictionary/used"] = False
            return base
        F = frame_offsets(frames, N0)
        del frames
        moving = np.linalg.norm(F, axis=1) > 1e-9 * target.diagonal    # the neutral frame says nothing
        if not moving.all():
            F = F[moving]
        F_norm2 = float(np.einsum("ij,ij->", F, F, dtype=np.float64))

        def residual(W, D):  # |F - W D| / |F| from small matrices: no (N, 3V) temporary
            FD = (F @ D.T.astype(F.dtype)).astype(np.float64)
            r2 = F_norm2 - 2 * float((W * FD).sum()) + float(((W.T @ W) * (D @ D.T)).sum())
            return float(np.sqrt(max(r2, 0.0) / max(F_norm2, 1e-300)))
        K = len(names)
        D0f = D0.reshape(K, -1)
        masks = np.repeat(self._support_masks(D0, target), 3, axis=1)  # (K, V*3)
        atom_energy = float((D0f ** 2).sum(1).mean())
        alpha = self.sparsity * atom_energy
        D = D0f.copy()
        W = None
        history = []
        for _ in range(self.iterations):
            W = nonneg_sparse_codes(F, D, alpha, W0=W)
            WtW = W.T @ W
            mu = self.prior * float(np.trace(WtW)) / K + 1e-12
            WtF = (W.T.astype(F.dtype) @ F).astype(np.float64)
            D_new = np.linalg.solve(WtW + mu * np.eye(K), WtF + mu * D0f)
            D = D0f + masks * (D_new - D0f)
            history.append(residual(W, D))
        # frames fix an atom's shape but not its size (W D = (W/a)(a D)): keep the geometric
        # transfer's size, the animation's shape
        D *= (np.linalg.norm(D0f, axis=1) / np.maximum(np.linalg.norm(D, axis=1), 1e-30))[:, None]
        usage = (W ** 2).sum(0)
        unused = usage < self.min_usage * usage.mean()
        D[unused] = D0f[unused]
        self.report_.update({
            "dictionary/frames": int(len(F)), "dictionary/fit_residual": history[-1],
            "dictionary/fit_residual_start": residual(nonneg_sparse_codes(F, D0f, alpha), D0f),
            "dictionary/atoms_kept_geometric": int(unused.sum()),
            "dictionary/mean_change": float(np.linalg.norm(D - D0f) / np.linalg.norm(D0f)),
        })
        self.report_["dictionary/geometric_only"] = [n for n, u in zip(names, unused) if u]
        self.report_["dictionary/used"] = True
        out = D.reshape(K, -1, 3)
        return {n: (N0 + out[k]).astype(np.float32) for k, n in enumerate(names)}
