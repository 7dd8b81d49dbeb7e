"""Backend ``rig_regions``: per ARKit shape, the target's own rig where it holds, the geometry where not.

Real characters carry rigs that are not ARKit in disguise: visemes and blinks, VRoid's
whole-face emotions and vowels, each controller mixing several ARKit motions, often on both
sides, at the artist's own size. The backend first asks which case it is in, without ground
truth: ``rig_dictionary``'s sparse dictionary of the target's frames is fitted, and when it uses
most of its atoms (``dictionary_min_used``; an animation of ARKit-like controllers uses 70-80%,
a viseme or VRoid rig 20-40%) its result is taken as it is. Otherwise the rig controllers are
unmixed: each controller's ARKit recipe is estimated by non-negative least squares on the
transfers, and the transfers are corrected (each only in its own region, at its own size) so
that the recipes reproduce the rig. Before that, where the transfers explain the rig as a source
of the target's own style does, they are restyled as the rig says the target moves: a smooth
per-vertex linear map of motion, learned from the controllers as mixes of the transfers
(:func:`style_map`, ``style_map``), so that a smile that curls higher on this face, or a jaw whose
every motion reaches farther, moves so in the shapes no controller makes too. Then, for each ARKit
shape:

1. takes the geometric transfer g (``hybrid`` by default: wrap and deformation transfer mixed
   as the rig says) and its region: a soft
   mask where g moves, widened by one ring;
2. splits the rig across the face's mid-plane when g is one-sided (eyeBlinkLeft out of a
   two-sided "Blink", as artists split shapes), with a smooth falloff across the middle;
3. fits g inside the region as a non-negative mix of the (split) rig shapes, weighted by the
   region, and measures how much of g the rig explains there: e = 1 - |g - mix|^2 / |g|^2;
   the mix that is used then moves from that fit's weights, with weights of either sign on all
   the (split) rig shapes, as far as it fits g better (``mix="signed"``): an artist's visemes
   carry the jaw in nearly every mouth shape, and the lips' stretch alone is "ss" less some of
   "aa", which no non-negative mix makes;
4. blends: inside the region the rig's mix (at the transfer's size: the rig fixes how the shape
   moves, not how far), outside the transfer; the blend weight rises from 0 to 1 as e goes from
   ``explained_low`` to ``explained_high``. Where the rig has nothing to offer (eyeLook* on a
   viseme rig, cheekPuff) e is low and the transfer is kept, with the unmixing's correction
   only in proportion to e / ``explained_low`` (``unmix_as_explained``). These thresholds and the
   controller-size test below are scaled by q / ``calibrate`` when the transfers explain only a
   share q of the rig (a target whose artist moves its face unlike the source: even a shape's
   own controller explains its transfer only about that far), and there a shape the rig does not
   make moves only q / ``calibrate`` as far as its transfer (``size_trust``: the transfer carries the
   source artist's sizes);
5. sizes: a shape that one controller makes alone (a blink out of "Fcl_EYE_Close_L") moves as far
   as that controller, each controller sizing only the shape it explains best, a shape and its
   mirror (eyeBlinkLeft, eyeBlinkRight) claiming controllers together; a shape that moves the
   same vertices as a grown one (eyeLookDown lowers the lid the blink closes, eyeLookOut moves it
   sideways) shares its growth in proportion (``share_growth``, ``share_by``): a transfer onto a
   bigger eye stops short for all of its motions; and a shape that a controller's recipe (the
   unmixing's) holds beyond the transfer's size grows to it (``recipe_size``: "Fcl_MTH_Joy" holds
   1.4 x the transferred smile), no controller moving a shape beyond its extreme. Sizes
   are shared only while the transfers explain the rig well (threshold scale above
   :data:`SHARE_FROM`): far from the rig, a transfer is not right up to its size.

A controller whose name says it closes the eyes (``Blink``, ``Blink_L``, ``Fcl_EYE_Close_R``:
``named_blinks``) is the target's blink as the artist made it, at the artist's size, where it
moves as the transfer does: with a source from another artist the transfer's blink can be half
or twice as big as the target's, and a controller's size alone never shrinks a shape. A
performance names no controller; where its recovered controllers are set aside for its frames
(another artist's source, below), one that closes one eye alone is that eye's blink at its size
(``recovered_blinks``).

When the dictionary is taken, its start is evidence too: it is also fitted from deformation
transfer alone, and the start whose dictionary reproduces the target's frames clearly better is
kept (``dictionary_start_margin``).

ARKit shapes the target already has (``target.blendshapes``: a GLB with eyeBlinkLeft among its
visemes) are kept exactly as the artist made them, and also serve as rig shapes for the others,
beside the controllers or beside the ones recovered from a performance; each claims the
controllers that make it alone, and a kept blink's size is shared as a named blink's
(:meth:`RigRegionsBackend._kept_evidence`).
A target with an animation but no rig controllers uses the controllers its performance was made
with, recovered from the frames (the extreme rays of their cone: :func:`performance_controllers`),
each at the largest weight a frame shows it alone with, and they size shapes as given controllers
do, while the transfers explain them as well as a source of the target's own style does (the
threshold scale above :data:`SHARE_FROM`). Otherwise, and for frames that are not a rig's mixes
(no hundred of them explain the rest), the frames are the rig, a sample of the most different ones. ``report_["sources"]`` says where each shape came from, e.g.
``eyeBlinkLeft: 0.96 from Fcl_EYE_Close_L (left half)``; ``report_["rig/grown"]`` lists the
shapes grown to their controller's size (``controller_size``) and by how much.
"""
from __future__ import annotations

import numpy as np

from framework import landmarks as lm
from framework.arkit import blink_controller, mirror_name
from framework.reach import REACH, face_unit
from framework.registry import check_name, register

from .rig_dictionary import (MixedExpressions, RigDictionaryBackend, frame_offsets, geometric_starts,
                             region_masks)
from .wrap import WrapBackend


#: the threshold scale (q / calibrate) at and below which sizes are not shared between shapes: a
#: transfer that explains the rig that poorly is not right up to its size (the artist head: 0.69
#: with VRoid's rig, 0.83 with VRChat's; the stylized heads 1)
SHARE_FROM = 0.85


#: the threshold scale below which the transfers are not restyled by the rig (:func:`style_map`):
#: the stylized heads' rigs are explained 0.966-0.990 by their transfers (scale 1), another
#: artist's 0.65-0.82 (scale 0.68-0.86); there the map learned measured worse, also just above
#: SHARE_FROM (the MakeHuman source onto held-out VRChat rigs at 0.855 and 0.861: 0.718 -> 0.723
#: and 0.714 -> 0.729 per shape, the transfers changed 36-39%, against 8-12% on the stylized heads)
STYLE_FROM = 0.95


#: a rig shape is not an expression (:func:`not_expressions`) where the rig's median share explained
#: is at least OUTLIER_FROM and it lies OUTLIER_SIGMAS robust deviations and OUTLIER_GAP below that
#: median, such shapes being at most OUTLIER_MOST of the rig. The ICT-style heads' rigs have medians
#: 0.97-0.985 (shares 0.94-0.99: up to 4.8 deviations below, but within 0.04), three fang bumps added
#: to them 0.03-0.30 (50-80 deviations below); another artist's rigs have medians 0.64-0.83 (the
#: artist head 0.64 / 0.83, the MakeHuman source's onto the held-out heads 0.75-0.82), and there,
#: without the median's test, a brow or a viseme 0.22-0.46 was taken on 6 of 16 cases, 4 worse, none better
OUTLIER_FROM, OUTLIER_SIGMAS, OUTLIER_GAP, OUTLIER_MOST = 0.9, 4.0, 0.3, 0.25

#: the scaled controller-size test never goes below this share: a controller that explains less of a
#: shape's transfer is not that motion alone (a vowel explains 0.6 of the lower lip's transfer on
#: the artist head, and would grow it 9.6 x)
ALONE_AT_LEAST = 0.7


def alone_at(controller_size: float, kappa: float) -> float:
    """The share of a shape's transfer one controller must explain to size it: ``controller_size``
    scaled by the thresholds' scale ``kappa`` (as the explained thresholds), never below
    ALONE_AT_LEAST unless ``controller_size`` itself is."""
    return min(controller_size, max(kappa * controller_size, ALONE_AT_LEAST))


def mid_plane(target) -> tuple[float, float]:
    """x of the face's mid-plane and the face's width unit (heads face +Z with Y up).

    The mid-plane is the mean x of the mid-line landmarks (:data:`framework.landmarks.MIDLINE`)
    when at least three are known, else the median x of the mesh; the unit is
    :func:`framework.reach.face_unit` (the distance between the outer eye corners, else half the
    mesh's width).
    """
    V, lmk = target.neutral, target.landmarks
    x0 = float(np.median(V[:, 0]))
    if lmk is not None:
        ids = [i for i in lm.MIDLINE if lmk[i] >= 0]
        if len(ids) >= 3:
            x0 = float(V[lmk[ids], 0].mean())
    return x0, face_unit(V, lmk)


def half_weights(x: np.ndarray, x0: float, width: float) -> np.ndarray:
    """(V,) weight of the +x half: a smooth step across x0 over ``width`` (the other half is 1 - it)."""
    return 0.5 * (1.0 + np.tanh((np.asarray(x, np.float64) - x0) / max(width, 1e-12) * 2.0))


def nonneg_fit(A: np.ndarray, b: np.ndarray, ridge: float = 1e-6) -> np.ndarray:
    """argmin_{c >= 0} |A c - b|^2 + ridge |A|_F^2/K |c|^2 by NNLS. A (P, K), b (P,) -> (K,)."""
    from scipy.optimize import nnls

    K = A.shape[1]
    if K == 0:
        return np.zeros(0)
    if ridge > 0:
        lam = np.sqrt(ridge * float((A ** 2).sum()) / K)
        A, b = np.vstack([A, lam * np.eye(K)]), np.concatenate([b, np.zeros(K)])
    return nnls(A, b, maxiter=50 * K)[0]


def signed_fit(A: np.ndarray, b: np.ndarray, ridge: float = 1.0, start: np.ndarray | None = None) -> np.ndarray:
    """argmin_c |A c - b|^2 + ridge sum_k |A_k|^2 (c_k - start_k)^2, weights of either sign.

    A (P, K), b (P,), start (K,) (None: zeros) -> (K,). The pull is each column's own (the fit is
    that of the columns scaled to unit size), so a controller made 100 x too big takes 1/100 of
    the weight and changes nothing else, and two nearly equal columns (an eye close and a smiling
    eye close) do not cancel each other at large weights of opposite sign. A column of zeros
    keeps its start."""
    return signed_gram_fit(A.T @ A, A.T @ b, ridge, start)


def signed_gram_fit(gram: np.ndarray, b: np.ndarray, ridge: float = 1.0,
                    start: np.ndarray | None = None) -> np.ndarray:
    """:func:`signed_fit` from the normal equations: given only A^T A (``gram``, (K, K)) and A^T b
    (``b``), as :func:`sparse_gram_fit` takes them (one Gram matrix serves both fits)."""
    K = len(gram)
    c = np.zeros(K) if start is None else np.asarray(start, np.float64).copy()
    if K == 0:
        return c
    size = np.sqrt(np.maximum(np.diag(gram), 0.0))
    ok = size > 1e-30 * max(float(size.max()), 1e-300)
    if ok.any():
        s, c0 = size[ok], c[ok] * size[ok]
        g = gram[np.ix_(ok, ok)] / np.outer(s, s)
        c[ok] = np.linalg.solve(g + ridge * np.eye(int(ok.sum())), b[ok] / s + ridge * c0) / s
    return c


def gram_nnls(A: np.ndarray, B: np.ndarray, maxiter: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """argmin_{c >= 0} |A^T c - b|^2 for each row b of B, and the share of b it explains.

    Solved on the K x K Gram matrix (|A^T c - b|^2 = |R c - y|^2 + |b|^2 - |y|^2 with R^T R = A A^T,
    R^T y = A b), so each row costs a K-sized NNLS whatever P is (a mesh's 3V coordinates: on a
    4,409-vertex head 13,227 rows per NNLS otherwise). A ridge of 1e-10 of the mean diagonal keeps
    shapes that do not move solvable.

    Args:
        A: (K, P) the shapes mixed.
        B: (J, P) the rows fitted.
        maxiter: NNLS iterations per shape.

    Returns:
        (J, K) coefficients c >= 0 and (J,) shares 1 - |A^T c - b|^2 / |b|^2 (0 for a row that is zero).
    """
    from scipy.linalg import solve_triangular

    A = np.asarray(A, np.float64).reshape(len(A), -1)
    B = np.asarray(B, np.float64).reshape(len(B), -1)
    K = len(A)
    out, share = np.zeros((len(B), K)), np.zeros(len(B))
    if K == 0 or not len(B):
        return out, share
    R = _gram_factor(A)
    Y = solve_triangular(R, A @ B.T, trans="T")                              # (K, J)
    bb = np.einsum("ij,ij->i", B, B)
    for j in np.nonzero(bb > 0)[0]:
        out[j], res = _gram_fit(R, Y[:, j], bb[j], maxiter)
        share[j] = 1.0 - res / bb[j]
    return out, share


def _gram_factor(A: np.ndarray) -> np.ndarray:
    """R (K, K), upper triangular, with R^T R = A A^T + a ridge of 1e-10 of its mean diagonal."""
    from scipy.linalg import cholesky

    G = A @ A.T
    G += max(1e-10 * np.trace(G) / len(A), 1e-300) * np.eye(len(A))
    return cholesky(G, lower=False)


def _gram_fit(R: np.ndarray, y: np.ndarray, bb: float, maxiter: int) -> tuple[np.ndarray, float]:
    """One row of :func:`gram_nnls`: c >= 0 minimising |R c - y|^2 (y = R^-T A b) and the residual
    |A^T c - b|^2 = |b|^2 - |y|^2 + |R c - y|^2 (``bb`` = |b|^2), clipped at 0."""
    from scipy.optimize import nnls

    c = nnls(R, y, maxiter=maxiter * len(R))[0]
    return c, max(bb - float(y @ y) + float(((R @ c - y) ** 2).sum()), 0.0)


def greedy_select(K: int, max_atoms: int, fit, min_gain: float = 0.01) -> np.ndarray:
    """Greedy forward selection of at most ``max_atoms`` of K columns: ``fit(ids)`` gives the share
    explained and the coefficients of the columns ``ids`` refitted together; the column that most
    raises the share joins, until ``max_atoms`` or a gain below ``min_gain``. Returns c (K,)."""
    c = np.zeros(K)
    chosen: list[int] = []
    best_e = 0.0
    for _ in range(min(max_atoms, K)):
        trial = None
        for k in range(K):
            if k in chosen:
                continue
            e, ck = fit(chosen + [k])
            if trial is None or e > trial[0]:
                trial = (e, chosen + [k], ck)
        if trial is None or trial[0] - best_e < min_gain:
            break
        best_e, chosen, cc = trial
        c[:] = 0
        c[chosen] = cc
    return c


def sparse_nonneg_fit(A: np.ndarray, b: np.ndarray, max_atoms: int, min_gain: float = 0.01) -> np.ndarray:
    """Greedy forward selection: add the column of A (P, K) that most raises the share of b
    explained, refit the chosen ones by NNLS, stop at ``max_atoms`` or when a column adds less
    than ``min_gain``. Returns c (K,) >= 0 with at most ``max_atoms`` non-zeros."""
    return sparse_gram_fit(A.T @ A, A.T @ b, float(b @ b), max_atoms, min_gain)


def sparse_gram_fit(gram: np.ndarray, b: np.ndarray, bb: float, max_atoms: int,
                    min_gain: float = 0.01) -> np.ndarray:
    """:func:`sparse_nonneg_fit` from the normal equations: the same selection of at most
    ``max_atoms`` columns of A for b, given only A^T A (``gram``, (K, K)), A^T b (``b``) and |b|^2
    (``bb``); each chosen set refitted by NNLS. Returns c (K,) >= 0."""
    from scipy.optimize import nnls

    scale = 1e-12 * max(float(np.trace(gram)), 1e-30)

    def fit(ids):
        g = gram[np.ix_(ids, ids)] + scale * np.eye(len(ids))
        L = np.linalg.cholesky(g)                        # |L^T x - L^-1 b|^2 = x'gx - 2b'x + const
        x = nnls(L.T, np.linalg.solve(L, b[ids]))[0]
        return float(2 * b[ids] @ x - x @ g @ x) / max(bb, 1e-30), x

    return greedy_select(len(b), max_atoms, fit, min_gain)


def unmix_rig(G: np.ndarray, R: np.ndarray, masks: np.ndarray, prior: float = 0.01,
              iterations: int = 3, max_shapes: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Correct shapes G so that non-negative mixes of them reproduce the rig shapes R.

    Alternating: W = argmin_{W >= 0} |R - W T|^2 (one NNLS per rig shape), then
    T = argmin |R - W T|^2 + mu |T - G|^2 (one K x K solve for every coordinate), each shape's
    change kept only inside its mask; finally each shape takes G's size.

    Args:
        G: (K, V, 3) offsets of the geometric transfers.
        R: (J, V, 3) offsets of the rig shapes.
        masks: (K, V) soft regions of the shapes.
        prior: mu relative to trace(W^T W) / K.
        iterations: alternations.
        max_shapes: each recipe mixes at most this many shapes (greedy selection,
            :func:`sparse_gram_fit`); 0: any number (plain NNLS, the default: sparse recipes
            measured worse, see README).

    Returns:
        T (K, V, 3) and the recipes W (J, K).
    """
    K = len(G)
    Gf, Rf = G.reshape(K, -1), R.reshape(len(R), -1)
    M = np.repeat(masks, 3, axis=1)
    T = Gf.copy()
    W = np.zeros((len(R), K))
    for _ in range(iterations):
        if max_shapes > 0:
            gram = T @ T.T
            W = np.stack([sparse_gram_fit(gram, T @ r, float(r @ r), max_shapes) for r in Rf])
        else:
            W = gram_nnls(T, Rf, maxiter=40)[0]
        WtW = W.T @ W
        mu = prior * float(np.trace(WtW)) / K + 1e-12
        T = Gf + M * (np.linalg.solve(WtW + mu * np.eye(K), W.T @ Rf + mu * Gf) - Gf)
    f = np.linalg.norm(Gf, axis=1) / np.maximum(np.linalg.norm(T, axis=1), 1e-30)
    return (T * f[:, None]).reshape(G.shape), W / np.maximum(f, 1e-30)[None, :]


def style_map(G: np.ndarray, R: np.ndarray, triangles: np.ndarray, smooth: float = 0.3, ridge: float = 0.02,
              rounds: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The target's style as a smooth per-vertex linear map of motion, learned from its rig.

    A controller is a non-negative mix of the target's motions, R_j = sum_k W_jk d_k; where the
    transfers g_k miss the target's style by a local linear map, d_k(v) = (I + L(v)) g_k(v),
    the rig holds (I + L(v)) sum_k W_jk g_k(v) at every vertex. Alternating: W by NNLS of the rig
    on the mapped transfers, then L by least squares, min sum_v sum_j |L_v p_jv - e_jv|^2 +
    smooth sum_edges |L_u - L_v|^2 + ridge sum_v |L_v|^2 (p_jv = sum_k W_jk g_kv, e_jv = R_jv - p_jv;
    smooth and ridge relative to the mean per-vertex |p|^2), so a vertex where the rig moves in
    one direction only maps that direction and a vertex where it does not move keeps its
    neighbours' map, fading.

    Args:
        G: (K, V, 3) transfers' offsets.
        R: (J, V, 3) rig shapes' offsets.
        triangles: (F, 3) the target's triangles (the smoothness graph).
        smooth, ridge: the weights above (chosen on two default benchmark cases, 0.3 and 0.02;
            checked on the held-out and fresh sets, see README *Realistic rigs*).
        rounds: alternations of W and L.

    Returns:
        The mapped transfers (K, V, 3) and L (V, 3, 3).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    from framework.geometry.operators import vertex_adjacency

    K, V = G.shape[:2]
    adj = vertex_adjacency(triangles, V)
    lap3 = sp.kron(sp.diags(np.asarray(adj.sum(1)).ravel()) - adj, sp.eye(3))   # per row of L
    eye3 = sp.eye(3 * V)
    rows = np.repeat(np.arange(3 * V).reshape(V, 3), 3, axis=1).ravel()        # the 3 x 3 blocks A_v
    cols = np.tile(np.arange(3 * V).reshape(V, 3), (1, 3)).ravel()
    Rf = R.reshape(len(R), -1)
    L = np.zeros((V, 3, 3))
    Gm = G
    for _ in range(rounds):
        W = gram_nnls(Gm.reshape(K, -1), Rf, maxiter=40)[0]                  # (J, K)
        P = np.tensordot(W, G, 1)                                           # (J, V, 3)
        E = R - P
        A = np.einsum("jva,jvb->vab", P, P)                                 # (V, 3, 3)
        B = np.einsum("jva,jvb->vab", E, P)                                 # rows: L_v A_v = B_v
        scale = float(np.trace(A, axis1=1, axis2=2).mean()) / 3 + 1e-30
        M = (sp.coo_matrix((A.ravel(), (rows, cols)), shape=(3 * V, 3 * V))
             + smooth * scale * lap3 + ridge * scale * eye3).tocsc()
        solve = spl.factorized(M)
        L = np.stack([solve(B[:, r, :].ravel()).reshape(V, 3) for r in range(3)], axis=1)
        Gm = G + np.einsum("vab,kvb->kva", L, G)
    return Gm, L


def limit_change(G0: np.ndarray, G: np.ndarray, max_change: float) -> tuple[np.ndarray, np.ndarray]:
    """Each shape of G (K, V, 3) changed from G0 by at most ``max_change`` of G0's size: a larger
    change is shrunk to that (a trust region); returns the shapes and each one's relative change."""
    n0 = np.maximum(np.linalg.norm(G0.reshape(len(G0), -1), axis=1), 1e-30)
    change = np.linalg.norm((G - G0).reshape(len(G), -1), axis=1) / n0
    if max_change > 0:
        f = np.minimum(1.0, max_change / np.maximum(change, 1e-30))
        G = G0 + f[:, None, None] * (G - G0)
        change = np.minimum(change, max_change)
    return G, change


def half_label(side: str | None) -> str:
    """" (left half)" for "+x", " (right half)" for "-x" (heads face +Z with Y up: the character's
    left is +x), "" for None."""
    return "" if side is None else f" ({'left' if side == '+x' else 'right'} half)"


#: each blink, the side its controller's name gives, and the face's half it lies on (+x: the left)
BLINK_HALVES = (("eyeBlinkLeft", "Left", "+x"), ("eyeBlinkRight", "Right", "-x"))
BLINKS = frozenset(n for n, _, _ in BLINK_HALVES)


def named_blinks(atom_names: list[str]) -> dict[str, list[tuple[int, str | None]]]:
    """ARKit blink -> [(index into ``atom_names``, the half of it to use: "+x", "-x" or None for
    all of it)] for the controllers whose names say they are blinks (:func:`framework.arkit.
    blink_controller`): eyeBlinkLeft is made of every ``Blink_L`` as it is and the left (+x) half
    of every two-eyed ``Blink``."""
    out: dict[str, list[tuple[int, str | None]]] = {}
    for j, n in enumerate(atom_names):
        side = blink_controller(n)
        for shape, s, half in BLINK_HALVES:
            if side == s:
                out.setdefault(shape, []).append((j, None))
            elif side == "both":
                out.setdefault(shape, []).append((j, half))
    return out


def distinct_frames(F: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """Ids of ``count`` frames (rows of F (N, P)) whose directions differ most (farthest-point
    sampling on unit vectors, from the largest frame)."""
    n = np.linalg.norm(F, axis=1)
    keep = np.nonzero(n > 1e-9 * max(n.max(), 1e-30))[0]
    if len(keep) <= count:
        return keep
    U = F[keep] / n[keep, None]
    chosen = [int(np.argmax(n[keep]))]
    dmin = 1.0 - U @ U[chosen[0]]
    for _ in range(count - 1):
        k = int(np.argmax(dmin))
        chosen.append(k)
        dmin = np.minimum(dmin, 1.0 - U @ U[k])
    return keep[np.array(chosen)]


def performance_controllers(F: np.ndarray, tol: float = 0.05, max_atoms: int = 100, pool: int = 2000,
                            sketch: int = 512, seed: int = 0, most: float = 0.5,
                            per_rank: float = 3.0) -> tuple[np.ndarray, np.ndarray] | None:
    """The controllers a performance was made with, out of its frames F (N, P) (offsets).

    A performance of a rig is non-negative mixes of its controllers, so the controllers are the
    extreme rays of the cone of its frames, and every controller that some frame shows alone is
    such a frame. Greedily: start from the largest frame; add the frame that non-negative mixes of
    the chosen ones explain worst (relative NNLS residual), until every frame is explained to
    ``tol``; drop a chosen frame that the others explain (a mix chosen early). A controller that
    is a sum of others (VRoid's ``Fcl_ALL_Joy`` of its brow, eye and mouth parts; both eyes'
    close of the left and right ones) is not a ray and is not recovered: its parts are. Each
    chosen frame is then sized to the largest weight any frame shows it with *alone* (at least
    97% of that frame): a frame mixing it with others says nothing about its own extreme.

    Directions are compared in a random projection to ``sketch`` dimensions, among at most
    ``pool`` most different frames (:func:`distinct_frames`); sizes are fitted on every frame.

    Returns:
        (ids of the chosen frames, each one's size: the controller is ``size * F[id]``), or None
        when ``max_atoms`` frames do not explain the performance to ``tol``, or when more than
        ``most`` of its (moving) frames are needed and more than ``per_rank`` times the frames'
        rank (singular values above 1e-3 of the largest): not a rig's mixes but a short
        performance where many controllers move at once, each frame its own extreme (the demo
        target's VRoid rig, rank 22, 120 frames of 12 controllers at once: 86 "controllers", sized
        by frames that show none alone, 0.343 per shape, against 0.252 with the frames themselves as
        the rig). A range of motion, each controller alone in a frame of its own, needs every frame
        but no more than its rank, and is recovered. (On the anime head's VRoid rig, rank about 30,
        the recovery measured better than the frames with up to 63 "controllers", 2.1 x, of 1,200
        frames; see ``examples/smooth_performances.py``.)
    """
    import heapq

    from scipy.linalg import solve_triangular

    n = np.linalg.norm(F, axis=1)
    if not len(n) or n.max() <= 0:
        return None
    keep = np.nonzero(n > 0.02 * n.max())[0]
    rng = np.random.default_rng(seed)
    if F.shape[1] > sketch:
        S = rng.normal(size=(F.shape[1], sketch)).astype(F.dtype) / np.sqrt(sketch)
        Y = np.asarray(F[keep] @ S, np.float64)
    else:
        Y = np.asarray(F[keep], np.float64)
    yn = np.linalg.norm(Y, axis=1)
    U = Y / yn[:, None]
    cand = distinct_frames(Y, pool, seed) if len(Y) > pool else np.arange(len(Y))
    Uc = U[cand]

    def residuals(chosen, X):
        """Relative NNLS residuals of the unit rows X from the chosen frames (on their Gram matrix)."""
        return np.sqrt(np.clip(1.0 - gram_nnls(U[chosen], X)[1], 0.0, None))

    # Lazy greedy: a candidate's residual only falls as frames join (a larger cone explains it
    # better), so its last residual bounds its current one: only candidates whose bound reaches
    # the worst residual found so far are refitted, a few NNLS a round instead of every candidate.
    # Residuals within ``TIE`` of the worst count as equal, and the first candidate among them joins
    # (many frames are explained by none of the first few, residual 1).
    TIE = 1e-9
    chosen = [int(np.argmax(yn))]
    heap = [(-np.inf, i) for i in range(len(cand))]        # (-bound, candidate); -inf: never fitted
    while True:
        C = U[chosen]
        R = _gram_factor(C)
        worst, seen = -1.0, []
        while heap and -heap[0][0] >= max(tol, worst - TIE):
            _, i = heapq.heappop(heap)
            r = float(np.sqrt(_gram_fit(R, solve_triangular(R, C @ Uc[i], trans="T"), 1.0, 50)[1]))
            if r >= tol:                                    # an explained candidate never comes back
                seen.append((r, i))
                worst = max(worst, r)
        if not seen:
            break
        if len(chosen) >= max_atoms:
            return None
        pick = min(i for r, i in seen if r >= worst - TIE)
        for r, i in seen:
            if i != pick:
                heapq.heappush(heap, (-r, i))
        chosen.append(int(cand[pick]))
    pruned = True
    while pruned and len(chosen) > 1:
        pruned = False
        for j in list(chosen):
            others = [k for k in chosen if k != j]
            if residuals(others, U[[j]])[0] < tol:
                chosen, pruned = others, True
                break
    if len(chosen) > most * len(keep):
        sv = np.linalg.svd(Y, compute_uv=False)
        if len(chosen) > per_rank * int((sv > 1e-3 * sv[0]).sum()):
            return None
    Cw = gram_nnls(Y[chosen], Y)[0]                         # (frames, chosen): every frame's mix
    alone = Cw * yn[chosen][None, :] >= 0.97 * yn[:, None]
    size = np.maximum(1.0, np.where(alone, Cw, 1.0).max(0))
    return keep[np.array(chosen)], size


def not_expressions(share: np.ndarray, median_from: float = OUTLIER_FROM, sigmas: float = OUTLIER_SIGMAS,
                    gap: float = OUTLIER_GAP, most: float = OUTLIER_MOST) -> list[int]:
    """The rig shapes that are not the character's expressions, by the shares ``share`` (J,) of
    them that mixes of the transfers explain: where the rig's median share is at least
    ``median_from`` (the source's motions are the target's style), those far below the rest (at
    least ``sigmas`` robust deviations, the median's absolute deviation x 1.4826, and ``gap``
    below the median), when they are at most a share ``most`` of the rig. A VRoid face carries
    such controllers beside its expressions (``Fcl_MTH_SkinFung``: a fang's bump under the lip), a
    VRChat avatar its face-shape sliders; no mix of ARKit shapes makes them, and counted with the
    expressions they read as another artist's rig (the threshold scale), and the unmixing and the
    restyling bend the transfers towards them. Another artist's rig cannot be told from them: its
    expressions are explained less, some as little as a fang (the MakeHuman source's onto the
    held-out heads' brows down to 0.22, 5 deviations below medians of 0.75-0.82; fangs on the
    ICT-style heads 0.03-0.30), so nothing is taken there, and there the fangs cost nothing (the
    artist head's VRoid rig with them 0.682 -> 0.675 per shape)."""
    share = np.asarray(share, np.float64)
    if len(share) < 4:
        return []
    med = float(np.median(share))
    if med < median_from:
        return []
    spread = 1.4826 * float(np.median(np.abs(share - med)))
    below = min(med - sigmas * spread, med - gap)
    out = np.nonzero(share < below)[0]
    return [int(j) for j in out] if len(out) <= most * len(share) else []


def screenable(names: list[str], kind: str, target) -> np.ndarray:
    """(J,) bool: which of :func:`rig_atoms`' shapes ``names`` (of that ``kind``) may be left out as no
    expressions (:func:`not_expressions`): controllers, given or recovered; never a performance's
    frames (they mix its controllers: the artist head's VRoid performance has frames explained 0.09
    where its median is 0.66) or the target's own ARKit shapes (the artist's, kept as they are)."""
    return np.array([kind != "frames" and n not in target.blendshapes for n in names], bool)


def rig_atoms(target, max_frames: int = 200, seed: int = 0,
              recover: bool = True) -> tuple[list[str], np.ndarray, str]:
    """(names, (K, V, 3) offsets, kind): the target's rig controllers and its own ARKit shapes
    (kind "controllers"); without controllers but with an animation, the controllers recovered
    from it (:func:`performance_controllers`, kind "recovered", named ``controller 3 (frame
    812)``) or, when that fails or ``recover`` is False, its ``max_frames`` most different frames
    (kind "frames"), each followed by its own ARKit shapes; else those shapes alone
    ("controllers") or none ("none"). (A performance beside two ARKit blinks of its own was
    dropped for the blinks alone: the anime head's VRoid performance 0.236 -> 0.307.)"""
    N0 = target.neutral.astype(np.float64)
    names, shapes = [], []
    for n, s in list(target.rig.items()) + list(target.blendshapes.items()):
        d = s.astype(np.float64) - N0
        if np.linalg.norm(d) > 1e-9 * target.diagonal:
            names.append(n)
            shapes.append(d)
    if not target.rig and target.animation is not None and len(target.animation):
        F = frame_offsets(target.animation, N0)
        found = performance_controllers(F, max_atoms=min(max_frames, 100), seed=seed) if recover else None
        if found is not None:
            ids, size = found
            got = ([f"controller {k + 1} (frame {i})" for k, i in enumerate(ids)],
                   (F[ids] * size[:, None]).reshape(len(ids), -1, 3).astype(np.float64), "recovered")
        else:
            ids = distinct_frames(F, max_frames, seed)
            got = [f"frame {i}" for i in ids], np.asarray(target.animation[ids], np.float64) - N0, "frames"
        del F
        if not shapes:
            return got
        return got[0] + names, np.concatenate([got[1], np.stack(shapes)]), got[2]
    if not names:
        return [], np.zeros((0, target.n_vertices, 3)), "none"
    return names, np.stack(shapes), "controllers"


@register("backend", "rig_regions")
class RigRegionsBackend(MixedExpressions, WrapBackend):
    """Per ARKit shape, the target's own rig where it explains the transfer, the transfer elsewhere.

    Args:
        landmarks: landmark set used for the registration: "all" (68), "inner49" or a list of ids.
        stiffness: non-rigid ICP Laplacian weights, relaxed in this order.
        icp_iterations: ICP iterations at each stiffness.
        max_distance: ICP rejects closest points farther than this (share of the target diagonal).
        init: the geometric backend giving each shape's transfer ("hybrid": wrap and deformation
            transfer at the mix the rig explains best; "deformation_transfer", "wrap").
        support: a vertex is in a shape's region when its transfer moves more than this share of
            the shape's largest motion (smoothly below, widened by one ring).
        one_sided: a transfer with more than this share of its motion on one side of the
            mid-plane is one-sided: the rig is split and only that side's half is used.
        split_width: width of the falloff across the mid-plane, a share of the distance between
            the outer eye corners (or of the mesh's width without landmarks).
        explained_low: at or below this share of the transfer explained, the transfer is kept.
        explained_high: at or above it, the rig's mix is taken in the region.
        dictionary_min_used: take ``rig_dictionary``'s result when its dictionary uses at least
            this share of its atoms (the target's motions are ARKit-like); 1.1 never, 0 always.
        unmix_prior: pull of the unmixed shapes towards their transfers (0: no unmixing).
        unmix_max_change: unmixing changes a shape by at most this share of its transfer's size
            (a larger change is shrunk to it); 0: no limit.
        unmix_max_shapes: each controller's recipe mixes at most this many shapes (0: any number,
            the default; a sparse recipe, 6 shapes, measured worse on every case it was tried on).
        unmix_as_explained: a shape that keeps its transfer (the rig explains less of it than
            ``explained_low``, scaled as the thresholds) takes the unmixing's change only in
            proportion to the share e the rig explains, e / low: the recipes that lean on a shape
            the rig cannot make (an eye turn on a VRoid rig, unmixed 80-94% with another artist's
            source) say little about it. False: the whole change.
        rescale: give the rig's mix the transfer's size in the region (the rig says how a shape
            moves; its controllers' sizes are the artist's, not this shape's).
        controller_size: a shape that rig controllers make alone (one controller, or one half of
            it, explains at least this share of it, as a "Blink" or "Fcl_EYE_Close_L" an
            eyeBlinkLeft; scaled as the explained thresholds, never below ALONE_AT_LEAST) moves at
            least as far as the largest of them, a controller (its halves with it) sizing only the
            shape it explains best or one Left/Right pair, the share of a Left/Right shape counted
            as the mean of its own and its mirror's best, a blink's (named) measured against the
            artist's blink, not its transfer (above 1: never; with ``rescale``, which sets the mix's size): ARKit's
            weight 1 is the motion's extreme, so a controller of that motion alone does not go
            beyond it, while a transfer onto a stylized eye often stops half-way. Only ever grows
            a shape (a controller smaller than the transfer says nothing about the extreme).
            Controllers only, given or recovered from a performance (``recover_controllers``): a frame
            of a performance can mix several controllers that each close the eye (Fcl_EYE_Close with
            Fcl_ALL_Joy), beyond a whole blink.
        max_atoms: at most this many rig shapes make one ARKit shape (few controllers that
            explain a shape are evidence; a dense mix of many explains anything a little);
            0: any number (one NNLS mix of all).
        max_frames: a target with only an animation uses at most this many of its most
            different frames as its rig.
        n_frames: frames sampled from the rig for the animation-only path (unused with a rig).
        seed: seed of any sampling.
        calibrate: the share of the rig that transfers close to the target's style explain (the
            stylized benchmark heads: 0.95-0.98); when they explain less, q, the explained
            thresholds and the controller-size test are scaled by q / calibrate (never raised),
            and below q / calibrate = SHARE_FROM no size is shared. 0: never scaled.
        share_growth: a shape no controller sizes takes 1 + c (f - 1) of the growth f of a grown
            shape it moves with (c: see ``share_by``, times (k - SHARE_FROM) / (1 - SHARE_FROM) for
            the threshold scale k), the largest such.
        share_by: what c measures. "region": how much the two shapes move the same vertices, in
            any direction (the cosine^2 of their motions' magnitudes in its region): a transfer onto
            a bigger eye stops short for the lid's every motion, sideways (eyeLookOut) as well as
            down (the blink); shapes that one controller makes alone keep its size and share none.
            "motion": the cosine^2 of the motions themselves (same direction only). Controllers
            recovered from a performance always share by motion (their sizes are estimates).
        recipe_size: a shape no controller makes alone grows to the largest weight a given
            controller's recipe (the unmixing's) gives it, the smaller of its own and its mirror's,
            where the rig makes it (explained at least ``explained_low``, scaled),
            scaled as ``share_growth`` by the threshold scale: no controller moves a shape beyond
            its extreme (``rig/grown_by_recipe``). Controllers, given or recovered from a performance (not
            the frames of one). ``rig/recipe_most`` reports every shape's largest weight, its
            controller, its explained share and whether the rig makes it, whatever the trust;
            shrinking the shapes the rig makes to it measured worse (examples/size_evidence.py).
        dictionary_start_margin: when the dictionary is taken and ``init`` is a mix (hybrid), the
            dictionary is also fitted from deformation transfer alone, and that start is kept
            when its dictionary reproduces the target's frames better by more than this share
            (the artist head: 12% better, the stylized heads: within 1-2% either way); above 1:
            never.
        named_blinks: a rig controller whose name says it closes the eyes (``Blink``, ``Blink_L``,
            ``Fcl_EYE_Close_R``, ``まばたき``: :func:`framework.arkit.blink_controller`) is the
            target's blink as the artist made it: eyeBlinkLeft is ``Blink_L`` as it is and the
            left half of ``Blink`` (their mean when there are both), at the controllers' size.
            Only the ones that move as the transfer does in the blink's region (cosine at least
            ``named_min_cos``); controllers only (not the frames of a performance).
        named_min_cos: see ``named_blinks``.
        recover_controllers: a target with only an animation: recover the controllers its
            performance was made with (:func:`performance_controllers`) and use them as its rig,
            sizing shapes as given controllers do (``controller_size``, ``share_growth``), when the
            threshold scale they give is above SHARE_FROM. False, below it, or frames no hundred
            controllers make: its most different frames, which never size a shape.
        recovered_blinks: where the recovered controllers were set aside for the frames (threshold
            scale at or below SHARE_FROM: another artist's source, whose transferred blink can be
            half the target's), a recovered controller that closes one eye alone (at least
            ``blink_alone`` of its motion, on that eye's half, inside the blink's region) and moves
            as the transfer does there (cosine at least ``named_min_cos``) is that eye's blink at
            its own size, as a named one is (the best such by cosine); nothing names it, its
            geometry does. With a source of the target's own style the recovered controllers size
            the blinks already, and their sizes, estimates from the frames, are no better than
            the transfer's there (0.6-1.9 x the truth's on the synthetic performances).
        blink_alone: see ``recovered_blinks``.
        size_trust: where the transfers explain the rig less than ``calibrate`` (threshold scale
            k < 1: another artist made the target's rig, and the source's sizes are not its), a
            shape the rig does not make (its mix unused, beta 0) moves k as far as its transfer, one
            it makes in part k + (1 - k) beta as far; shapes the rig makes and those a controller
            sizes keep their size. Where neither the size nor the direction is known, the smaller
            motion errs less (an undershoot of the right direction errs at most its own size, an
            overshoot without bound): the artist head (ICT source) 0.839 / 0.517 -> 0.737 / 0.484
            per-shape mean / global over its four realistic rigs, the MakeHuman source onto the
            held-out stylized heads 0.692 / 0.524 -> 0.684 / 0.539 (its big mouth and jaw
            transfers are short already); cosines unchanged. Shrinking the shapes the rig makes too
            measured worse on both. ``rig/size_trust`` reports k (1 on every case whose transfers
            explain the rig: all ICT-source stylized ones), ``rig/sized_down`` each factor. False:
            the transfer's size.
        size_trust_power: the trust is k to this power (1: k). Measured at 2: the artist head's
            four realistic rigs (ICT source) 0.737 / 0.484 -> 0.693 / 0.497 per-shape mean /
            global (its eye turns and sneers, 2-2.7 x the truth's size at k, shrink; its smiles,
            jaw sideways and frowns, short already, grow worse), but the MakeHuman source onto the
            held-out stylized heads 0.6845 / 0.5395 -> 0.6923 / 0.5610, worse on all 16: k is
            kept; k^2 on the shapes with beta 0 only (a throwaway change; the others at k + (1 - k) beta): the same, 0.694 /
            0.497 and 0.6913 / 0.5596. With the truth (examples/size_gaps.py, ``not made x``), the
            shapes the rig does not make want x0.55-0.62 more on the artist head (k 0.68-0.83) and
            x0.91-1.22 on the held-out heads (k 0.67-0.86): k fits the held-out heads, no power of
            it both.
        motion_registration: before any transfer, slide the landmark registration along the
            target's surface until the wrapped source shapes' mixes move as the target's rig
            controllers (or its performance's most different frames) do
            (:func:`~plugins.backends.correspondence.motion_refined`); only where the source's
            motions explain the rig at least 0.85 (not another artist's rig), and only as far as
            the rig is explained better (``registration/motion/*`` in the report).
        style_map: restyle the transfers by :func:`style_map` before the unmixing, a smooth
            per-vertex linear map of motion that makes the controllers' recipes (non-negative
            mixes of the transfers) reproduce the rig: the target's style where it is a change of
            how motions move at a place (a smile curling up, a lip moving farther), carried to
            every shape that moves there, those no controller makes included. Only where the
            threshold scale is at least STYLE_FROM (another artist's rig: its map measured worse, the
            artist head's four realistic rigs 0.737 -> 0.796 per shape); ``rig/style/*`` in the
            report (explained before and after, mean and largest change), "restyled by the rig
            (changed 9%)" in a shape's source.
        style_smooth: the map's smoothness between neighbouring vertices, relative to the mean
            per-vertex motion of the rig's recipes.
        style_ridge: the map's pull towards no change, relative as ``style_smooth``.
        drop_outliers: leave out the rig shapes that are not expressions (:func:`not_expressions`:
            the transfers explain them far less than the rest of the rig), reported in
            ``rig/not_expressions``; the target's own ARKit shapes always stay. (The registration's
            slide, ``motion_registration``, and ``hybrid``'s wrap share leave them out whatever
            this says.)
        mix: the weights of a shape's mix of the rig. "signed" (:func:`signed_fit`): the sparse
            non-negative fit's weights (at most ``max_atoms`` rig shapes), moved with weights of
            either sign on all the (split) rig shapes in the shape's region as far as that fits the
            transfer better than it moves from them (``mix_ridge``); the share explained that gates
            the blend (e, step 3) is still the non-negative fit's, so the rig is used for the same
            shapes and as far as before. "nonneg": the non-negative fit's own mix (before). Measured
            (``python examples/benchmark.py --variants rig_regions``, per-shape mean / global /
            cosine, realistic rigs): the default set's 20 0.3184 / 0.2666 / 0.9420 -> 0.3137 /
            0.2616 / 0.9439, lower on all 20 (the artist head's four 0.737 -> 0.727); the held-out
            16 0.2151 -> 0.2108 and the fresh 16 0.1908 -> 0.1875, lower on all; the MakeHuman
            source onto the held-out heads level, 0.6845 / 0.5395 -> 0.6847 / 0.5400 (8 of 16
            higher, by at most 0.0055).
        mix_ridge: how hard the signed weights are pulled back to the non-negative fit's, relative
            to each rig shape's own squared size in the region (so a controller's scale changes
            nothing). 1: the default. Pulled to zero instead (the plain least-squares mix, ridge
            1e-3), the default set went to 0.3112 but the MakeHuman-source VRoid cases up by
            0.007-0.016 (their transfers are another artist's, and a free signed fit follows
            their flaws: eyeWide, browDown, the frowns, which one controller makes nearly alone);
            pulled to the fit's weights at 0.1 and 0.3, on 12 cases of the three sets, those four
            went up 0.0037 and 0.0017 on average, at 1 not at all.
    """

    def __init__(self, landmarks: str | list[int] = "all", stiffness: list[float] = (3.0, 1.0, 0.3, 0.1),
                 icp_iterations: int = 3, max_distance: float = 0.05,
                 init: str = "hybrid", support: float = 0.1, one_sided: float = 0.7,
                 split_width: float = 0.15, explained_low: float = 0.85, explained_high: float = 0.95,
                 dictionary_min_used: float = 0.5, unmix_prior: float = 0.01, unmix_max_change: float = 0.0,
                 unmix_max_shapes: int = 0,
                 rescale: bool = True, controller_size: float = 0.95, max_atoms: int = 2, max_frames: int = 200, n_frames: int = 1200, seed: int = 0,
                 calibrate: float = 0.95, share_growth: bool = True, dictionary_start_margin: float = 0.05,
                 named_blinks: bool = True, named_min_cos: float = 0.5, unmix_as_explained: bool = True,
                 recover_controllers: bool = True, share_by: str = "region", recipe_size: bool = True,
                 recovered_blinks: bool = True, blink_alone: float = 0.8, size_trust: bool = True,
                 size_trust_power: float = 1.0,
                 motion_registration: bool = True, style_map: bool = True, style_smooth: float = 0.3,
                 style_ridge: float = 0.02, drop_outliers: bool = True, mix: str = "signed",
                 mix_ridge: float = 1.0):
        super().__init__(landmarks, stiffness, icp_iterations, max_distance,
                         motion_registration=motion_registration)
        self.init = check_name("backend.init", "backend", init)
        self.support = support
        self.one_sided = one_sided
        self.split_width = split_width
        self.explained_low = explained_low
        self.explained_high = explained_high
        self.dictionary_min_used = dictionary_min_used
        self.unmix_prior = unmix_prior
        self.unmix_max_change = float(unmix_max_change)
        self.unmix_max_shapes = int(unmix_max_shapes)
        self.rescale = rescale
        self.controller_size = float(controller_size)
        self.max_atoms = max_atoms
        self.max_frames = max_frames
        self.n_frames = n_frames
        self.seed = seed
        self.calibrate = float(calibrate)
        self.share_growth = bool(share_growth)
        self.dictionary_start_margin = float(dictionary_start_margin)
        self.named_blinks = bool(named_blinks)
        self.named_min_cos = float(named_min_cos)
        self.unmix_as_explained = bool(unmix_as_explained)
        self.recover_controllers = bool(recover_controllers)
        if share_by not in ("motion", "region"):
            raise ValueError(f"backend.share_by must be 'motion' or 'region', got '{share_by}'")
        self.share_by = share_by
        self.recipe_size = bool(recipe_size)
        self.recovered_blinks = bool(recovered_blinks)
        self.blink_alone = float(blink_alone)
        self.size_trust = bool(size_trust)
        if not size_trust_power > 0:
            raise ValueError(f"backend.size_trust_power must be above 0, got {size_trust_power}")
        self.size_trust_power = float(size_trust_power)
        self.style_map = bool(style_map)
        self.style_smooth = float(style_smooth)
        self.style_ridge = float(style_ridge)
        self.drop_outliers = bool(drop_outliers)
        if mix not in ("signed", "nonneg"):
            raise ValueError(f"backend.mix must be 'signed' or 'nonneg', got '{mix}'")
        self.mix = mix
        if not mix_ridge >= 0:
            raise ValueError(f"backend.mix_ridge must be at least 0, got {mix_ridge}")
        self.mix_ridge = float(mix_ridge)

    def _transfer(self, source, target):
        from framework.processes import Timer

        self.timer_ = Timer()   # seconds and peak memory per stage: the run's timings.json, memory.json
        try:
            with self._stage("geometric"):
                base, starts = geometric_starts(self, source, target)
            shapes = self.refine(base, target, starts)
        finally:
            timer, self.timer_ = self.timer_, None
        self.report_.update(timer.as_report())
        return self._keep(source, target, shapes)

    def _stage(self, name: str):
        """A stage of :meth:`_transfer`'s timer (none where :meth:`refine` is called on its own)."""
        from contextlib import nullcontext

        timer = getattr(self, "timer_", None)
        return nullcontext() if timer is None else timer(name)

    def refine(self, base: dict[str, np.ndarray], target,
               starts: dict[str, dict[str, np.ndarray]] | None = None) -> dict[str, np.ndarray]:
        """Each geometric transfer in ``base`` (name -> (V, 3) absolute) refined by the rig;
        ``starts``: other geometric transfers (name -> shapes) the dictionary may start from."""
        dictionary = self._dictionary(base, target, starts or {})
        with self._stage("regions"):
            return self._regions(base, target, dictionary)

    def _regions(self, base: dict[str, np.ndarray], target, dictionary) -> dict[str, np.ndarray]:
        """:meth:`refine` after the dictionary's test (``dictionary``: its shapes and the ones left
        geometric, where it is taken, else None): the target's own ARKit shapes kept, the
        dictionary's shapes where it is taken, else the rig's mixes region by region."""
        names = list(base)
        N0 = target.neutral.astype(np.float64)
        sources: dict[str, str] = {}
        explained: dict[str, float] = {}
        out: dict[str, np.ndarray] = {}
        kept = [n for n in names if n in target.blendshapes]
        for n in kept:
            out[n] = target.blendshapes[n].astype(np.float32)
            sources[n] = f"the target's own {n} (kept as the artist made it)"
            explained[n] = 1.0
        if dictionary is not None:
            shapes, geometric = dictionary
            for n in names:
                if n not in out:
                    out[n] = shapes[n]
                    sources[n] = ("geometric transfer (the animation does not use it)" if n in geometric
                                  else "dictionary of the target's frames")
            self.report_["sources"] = sources
            return out
        G0 = np.stack([base[n].astype(np.float64) - N0 for n in names])         # (K, V, 3)
        atom_names, A, kind = rig_atoms(target, self.max_frames, self.seed, self.recover_controllers)
        atom_names, A = self._expressions(G0, atom_names, A, screenable(atom_names, kind, target))
        kappa = self._threshold_scale(G0, A)
        recovered = None
        if kind == "recovered" and kappa <= SHARE_FROM:
            # the transfers explain the recovered controllers only as another artist's source does:
            # they would size no shape, and as mere atoms they did worse than the frames (the MakeHuman
            # head as source: 0.725 vs 0.720 over 8 performances), so the frames are the rig
            self.report_["rig/recovered_threshold_scale"] = kappa
            self.report_["rig/recovered_controllers"] = len(A)
            recovered = (atom_names, A)
            atom_names, A, kind = rig_atoms(target, self.max_frames, self.seed, recover=False)
            kappa = self._threshold_scale(G0, A)
        x0, unit = mid_plane(target)
        # a controller out of scale (a vertex moved beyond a face's reach, REACH) sizes no shape, and
        # neither restyles nor unmixes the transfers: least squares would fit it before every other
        in_scale = (np.linalg.norm(A, axis=2).max(1) <= REACH * unit) if len(A) else np.zeros(0, bool)
        if not in_scale.all():
            self.report_["rig/out_of_scale"] = [atom_names[j] for j in np.nonzero(~in_scale)[0]]
        A_in = A[in_scale]
        restyled = None
        if self.style_map and len(A_in):
            restyled = self._restyle(G0, A_in, target.triangles, kappa,
                                     [n for n, ok in zip(atom_names, in_scale) if ok], names)
        restyle_change = None                                   # per shape, where the transfers were restyled
        if restyled is not None:
            G0, restyle_change = restyled
        masks = region_masks(G0, target.triangles, self.support)
        G, unmixed, recipes = G0, np.zeros(len(names)), None
        if self.unmix_prior > 0 and len(A_in):
            G, got = unmix_rig(G0, A_in, masks, self.unmix_prior, max_shapes=self.unmix_max_shapes)
            recipes = np.zeros((len(A), len(names)))            # (controllers, shapes): none out of scale
            recipes[in_scale] = got
            G, unmixed = limit_change(G0, G, self.unmix_max_change)
            self.report_["rig/unmix_mean_change"] = float(unmixed.mean())
        hp = half_weights(target.neutral[:, 0], x0, self.split_width * unit)    # +x half
        halves = {"+x": hp, "-x": 1.0 - hp}
        controllers = kind == "controllers"
        low, high = kappa * self.explained_low, kappa * self.explained_high
        at = alone_at(self.controller_size, kappa)
        # controllers recovered from a performance size shapes as given ones do; they are kept only
        # while the transfers explain them as a source of the target's own style does (above): with
        # another artist's source a recovered eye close sized the eye turn it explains best (no name
        # says it is the blink): the artist head's VRoid performance 0.829 -> 0.865
        sized = controllers or kind == "recovered"
        fits: dict[str, dict] = {}
        for k, n in enumerate(names):
            if n in out:
                continue
            g = G[k]
            if not len(A):
                out[n] = base[n]
                sources[n] = "geometric transfer (the target has no rig)"
                continue
            m = masks[k]
            side = self._side(g, hp)
            atoms = A if side is None else A * halves[side][None, :, None]
            w = np.sqrt(m)[:, None]
            P = self._columns(atoms, w)
            b = (g * w).ravel()
            gram, Pb, gb = P.T @ P, P.T @ b, float(b @ b)         # the normal equations of both fits
            c = sparse_gram_fit(gram, Pb, gb, self.max_atoms) if self.max_atoms else nonneg_fit(P, b)
            e = 1.0 - float(((P @ c - b) ** 2).sum()) / max(gb, 1e-30)
            if self.mix == "signed":
                # e (the blend's gate) stays the sparse non-negative fit's; the mix taken starts from
                # that fit's and moves, with weights of either sign, as far as it fits g better
                c = signed_gram_fit(gram, Pb, self.mix_ridge, start=c)
            explained[n] = e
            alone = (self._alone(P, b, e, at) if self.rescale and sized else {})
            alone = {j: v for j, v in alone.items() if in_scale[j]}
            fits[n] = dict(k=k, m=m, w=w, atoms=atoms, c=c, gb=gb, side=side, alone=alone)
        named = self._named(fits, atom_names, A, halves, G) if controllers and self.named_blinks else {}
        if recovered is not None and self.recovered_blinks:
            named = self._recovered_blink(fits, *recovered, halves, G)
        for n, (_, part, _, _) in named.items():
            # the artist's own blink, not its transfer, is what a controller that closes the eye is
            # measured against for owning it: against the transfer, Fcl_EYE_Joy (a blink and a cheek)
            # explained the artist head's eyeLookDownLeft as well and grew it 1.95 x
            fits[n]["alone"] = {j: v for j, v in self._claims(fits[n], part, at).items() if in_scale[j]}
        evidence = self._kept_evidence(fits, kept, out, N0, names, masks, G, A, halves,
                                       at if self.rescale and sized else None) if len(A) else {}
        grown = self._exclusive_growth(fits)
        grown.update({n: along for n, (_, _, _, along) in named.items()})
        grown.update(evidence)
        far: dict[str, list] = {}                       # growths not taken: beyond a face's reach
        grown = self._within_reach(grown, G0, fits, unit, far)
        for n in far:
            named.pop(n, None)                          # an artist's blink out of scale: fitted as any shape
        trust = float(np.clip((kappa - SHARE_FROM) / (1.0 - SHARE_FROM), 0.0, 1.0))
        # a recovered controller's size is an estimate from the frames (ict_cartoon_vroid_anim's left eye
        # close 2.39 x the transfer, the given rig's 1.38): shared across a whole region it spread to a
        # dozen shapes (0.231 -> 0.271 there), so those share by motion only
        by = self.share_by if controllers else "motion"
        shared = self._shared_growth(fits, grown, G, trust, by=by) if self.share_growth and trust > 0 else {}
        # controllers, given or recovered (the recovered ones' recipes, unlike their growth shared by
        # region, measured lower: the 16 synthetic performances 0.243 -> 0.242, global 0.235 -> 0.231)
        made = {n for n in fits if explained[n] >= low}                    # the shapes the rig makes
        if recipes is not None:
            # how much of each shape a controller holds at most: the evidence recipe_size grows by
            # (examples/size_evidence.py reads it against the truth on another artist's rigs too)
            self.report_["rig/recipe_most"] = {
                n: [round(w, 4), by, round(float(explained[n]), 4), n in made]
                for n, (w, by) in self._recipe_most(fits, recipes, atom_names).items()}
        by_recipe = (self._recipe_growth(fits, grown, recipes, atom_names, trust, made)
                     if self.recipe_size and sized and recipes is not None and trust > 0 else {})
        by_recipe = {n: v for n, v in by_recipe.items() if v[0] > shared.get(n, (1.0, ""))[0]}
        shared = {n: v for n, v in shared.items() if n not in by_recipe}
        growth = self._within_reach({n: v for n, (v, _) in {**shared, **by_recipe}.items()}, G0, fits,
                                    unit, far)
        shared = {n: v for n, v in shared.items() if n in growth}
        by_recipe = {n: v for n, v in by_recipe.items() if n in growth}
        # another artist's rig: what the rig does not make moves as far as the transfers are trusted (the
        # shapes it makes keep the transfer's size, measured better; a controller's size is the artist's)
        trusted = kappa ** self.size_trust_power if self.size_trust else 1.0
        self.report_["rig/size_trust"] = trusted
        sized_down: dict[str, float] = {}
        for n, f in fits.items():
            if n in evidence:
                continue                                    # the artist's own shape, kept as it is
            if n in named:
                what, part, cos, _ = named[n]
                out[n] = (N0 + part).astype(np.float32)
                why = ("as the artist made it (its name says it closes the eye)" if recovered is None else
                       "recovered from the performance (it closes that eye alone)")
                sources[n] = f"{cos * cos:.2f} from {what} {why}, at its size ({grown[n]:.2f} x the transfer's)"
                continue
            k, m, w, atoms, c, gb, side = (f[x] for x in ("k", "m", "w", "atoms", "c", "gb", "side"))
            e, grow_shared = explained[n], growth.get(n, 1.0)
            # the unmixing's correction as far as the rig explains the shape: all of it where the rig's
            # mix is used (e >= low), less below, none where the rig explains nothing (eyeLook* on a VRoid rig)
            t = min(1.0, max(e, 0.0) / max(low, 1e-9)) if self.unmix_as_explained else 1.0
            g = (G0[k] + t * (G[k] - G0[k])) * grow_shared
            how_g = "geometric transfer"
            if restyle_change is not None and restyle_change[k] > 0.01:
                how_g += f", restyled by the rig (changed {restyle_change[k]:.0%})"
            if t * unmixed[k] > 0.01:
                how_g += f", unmixed from the rig (changed {t * unmixed[k]:.0%})"
            mix = np.tensordot(c, atoms, 1)                                     # (V, 3)
            if self.rescale:
                grow = grown.get(n, 1.0) * grow_shared
                nm = float(np.linalg.norm(mix * w))
                if nm > 1e-30:
                    mix = mix * (np.sqrt(gb) * grow / nm)
            beta = float(np.clip((e - low) / max(high - low, 1e-9), 0, 1))
            d = g + beta * m[:, None] * (mix - g)
            # the transfer's share of the shape (1 - beta) moves as far as it is trusted
            size = 1.0 if n in grown else trusted + (1.0 - trusted) * beta
            sources[n] = self._describe(e, beta, c, atoms, w, atom_names, side, how_g)
            if size < 1.0:
                d = size * d
                sized_down[n] = round(size, 4)
                made_by = "does not make it" if beta <= 0 else "makes it only in part"
                sources[n] += (f", at {size:.2f} x its size (the rig {made_by}, and the transfers "
                               f"explain {self.report_.get('rig/transfer_explains_rig', 0.0):.2f} of the rig: "
                               f"another artist's motions)")
            out[n] = (N0 + d).astype(np.float32)
            if n in grown:
                sources[n] += f", at its controller's size ({grown[n]:.2f} x the transfer's)"
            elif n in shared:
                sources[n] += f", grown {shared[n][0]:.2f} x as {shared[n][1]} (it moves like it)"
            elif n in by_recipe:
                sources[n] += (f", grown {by_recipe[n][0]:.2f} x: {by_recipe[n][1]} uses it that far "
                               f"(no controller moves a shape beyond its extreme)")
            if n in far:
                sources[n] += (f", not grown {far[n][0]:.2f} x (that would move it {far[n][1]:.2f} x the "
                               f"distance between the eye corners: a controller out of scale)")
        self.report_.update({
            "rig/atoms": len(A), "rig/kind": {"recovered": "controllers recovered from the animation",
                                              "frames": "animation frames"}.get(kind, kind),
            "rig/sized_by_controllers": bool(sized) if len(A) else False,
            "rig/shapes_from_rig": int(sum(1 for n in names if explained.get(n, 0) >= high)),
            "rig/shapes_blended": int(sum(1 for n in names if low < explained.get(n, 0) < high)),
            "rig/shapes_geometric": int(sum(1 for n in names if explained.get(n, 0) <= low)),
            "rig/explained_mean": float(np.mean(list(explained.values()))) if explained else 0.0,
            "rig/grown": {n: round(v, 4) for n, v in grown.items() if n not in evidence},
            "rig/kept_size": {n: round(v, 4) for n, v in evidence.items()},
            "rig/named": {n: what for n, (what, *_) in named.items()},
            "rig/blinks_from": ("" if not named else "names" if recovered is None else
                                "recovered controllers that close one eye alone"),
            "rig/grown_shared": {n: [round(v, 4), p] for n, (v, p) in shared.items()},
            "rig/grown_by_recipe": {n: [round(v, 4), p] for n, (v, p) in by_recipe.items()},
            "rig/sized_down": sized_down,
            "rig/out_of_reach": far,
            "rig/mix": self.mix,
            "sources": sources,
        })
        return out

    def _named(self, fits: dict[str, dict], atom_names: list[str], A: np.ndarray, halves: dict[str, np.ndarray],
               G: np.ndarray) -> dict[str, tuple[str, np.ndarray, float, float]]:
        """Blink -> (what it is made of, its (V, 3) offsets, cosine with the transfer in the
        shape's region, how far along the transfer it moves there) for the blinks that
        controllers' names give (:func:`named_blinks`): the mean of those parts (a ``Blink_L``
        and the left half of a ``Blink`` are two versions of the artist's one closed eye) that
        move as the transfer does there (cosine at least ``named_min_cos``), at the artist's own
        size. A transfer from another artist's source can be twice as big as the target's blink,
        or half: no geometric test sizes it as the name does."""
        out = {}
        for n, parts in named_blinks(atom_names).items():
            if n not in fits:
                continue
            f = fits[n]
            kept = [(A[j] * (halves[half][:, None] if half else 1.0), atom_names[j] + half_label(half))
                    for j, half in parts]
            kept = [(part, what) for part, what in kept
                    if self._against_transfer(f, G, part)[0] >= self.named_min_cos]
            if kept:
                part = np.mean([p for p, _ in kept], axis=0)
                words = [w for _, w in kept]
                cos, along, _ = self._against_transfer(f, G, part)
                what = words[0] if len(words) < 2 else "the mean of " + " and ".join(words)
                out[n] = (what, part, cos, along)
        return out

    def _kept_evidence(self, fits: dict[str, dict], kept: list[str], out: dict[str, np.ndarray], N0: np.ndarray,
                       names: list[str], masks: np.ndarray, G: np.ndarray, A: np.ndarray, halves: dict[str, np.ndarray],
                       at: float | None) -> dict[str, float]:
        """The target's own ARKit shapes (kept as they are) as evidence of its style: each joins
        ``fits``, so that it claims, against itself, the controllers that make it alone (``at``: the
        controller-size test; None, a rig that sizes nothing: it claims none) and no other shape
        takes their size. Unclaimed, a kept eyeBlinkLeft left its lid's close to size
        eyeLookDownLeft: on the artist head's VRoid rig 3.2 x its truth (error 2.5). Comes back
        as each one's growth to share: a kept blink's size along its transfer in its region, as
        a named blink's (where it moves as the transfer does, cosine at least ``named_min_cos``);
        1 for the others: a kept jawOpen's or smile's size, shared with the shapes that move like
        it, measured worse (the demo's other shapes 0.192 -> 0.233 shared by region; by motion
        +0.011 to -0.006 over four heads), each shape having a size of its own."""
        evidence = {}
        for n in kept:
            k = names.index(n)
            part = out[n].astype(np.float64) - N0
            side = self._side(part, halves["+x"])
            atoms = A if side is None else A * halves[side][None, :, None]
            w = np.sqrt(masks[k])[:, None]
            b = G[k] * w
            f = dict(k=k, w=w, atoms=atoms, gb=float((b * b).sum()), alone={})     # what the size rules read
            if at is not None:
                f["alone"] = self._claims(f, part, at)
            fits[n] = f
            cos, along, _ = self._against_transfer(f, G, part)
            evidence[n] = along if at is not None and n in BLINKS and cos >= self.named_min_cos else 1.0
        return evidence

    @staticmethod
    def _columns(atoms: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Rig parts (K, V, 3) weighted per vertex by ``w`` (V, 1), as the columns (3V, K) of a fit."""
        return (atoms * w[None]).reshape(len(atoms), -1).T

    def _claims(self, f: dict, part: np.ndarray, at: float) -> dict[int, tuple[float, float]]:
        """The controllers that make ``part`` (V, 3), the artist's own shape, alone, in the region
        of the fit ``f`` (:meth:`_alone` against the part instead of the transfer)."""
        return self._alone(self._columns(f["atoms"], f["w"]), (part * f["w"]).ravel(), 1.0, at)

    def _side(self, d: np.ndarray, hp: np.ndarray) -> str | None:
        """The half of the face (+x: the left, weights ``hp``) that offsets ``d`` (V, 3) move, when
        more than ``one_sided`` of their motion lies there; None for a two-sided shape."""
        e = np.linalg.norm(d, axis=1) ** 2
        share = float((e * hp).sum() / max(e.sum(), 1e-30))
        return "+x" if share > self.one_sided else "-x" if share < 1 - self.one_sided else None

    @staticmethod
    def _against_transfer(f: dict, G: np.ndarray, part: np.ndarray) -> tuple[float, float, float]:
        """A rig part (V, 3) against the transfer G[f["k"]] in that shape's region (weights
        f["w"]): (their cosine there, how far along the transfer it moves there, the share of the
        part's motion that lies there)."""
        b = (G[f["k"]] * f["w"]).ravel()
        a = (part * f["w"]).ravel()
        na, whole = float(np.linalg.norm(a)), float(np.linalg.norm(part))
        ab = float(a @ b)
        return (ab / max(na * float(np.linalg.norm(b)), 1e-30), ab / max(f["gb"], 1e-30),
                na * na / (whole * whole) if whole > 1e-30 else 0.0)

    def _recovered_blink(self, fits: dict[str, dict], rec_names: list[str], R: np.ndarray,
                         halves: dict[str, np.ndarray], G: np.ndarray) -> dict[str, tuple[str, np.ndarray, float, float]]:
        """Blink -> (what, its (V, 3) offsets, cosine with the transfer in the blink's region, how
        far along the transfer it moves there), as :meth:`_named` gives, for the controllers
        recovered from a performance (``R``, named ``rec_names``) that close one eye alone: on
        that eye's half, at least ``blink_alone`` of the controller's motion lies inside the
        blink's region, and it moves as the transfer does there (cosine at least
        ``named_min_cos``); the one with the highest cosine, at its own size."""
        out = {}
        for n, _, half in BLINK_HALVES:
            if n not in fits:
                continue
            best = None
            for j, r in enumerate(R):
                part = r * halves[half][:, None]
                cos, along, inside = self._against_transfer(fits[n], G, part)
                if inside >= self.blink_alone and cos >= self.named_min_cos and (best is None or cos > best[2]):
                    best = (rec_names[j] + half_label(half), part, cos, along)
            if best is not None:
                out[n] = best
        return out

    def _restyle(self, G0: np.ndarray, A: np.ndarray, triangles: np.ndarray, kappa: float,
                 atom_names: list[str], names: list[str]):
        """The transfers G0 (K, V, 3) moved as the rig A says the target moves (:func:`style_map`),
        and each one's relative change; None (reported why) where the transfers explain the rig only
        as another artist's does (threshold scale below STYLE_FROM), or where the rig is blinks alone
        (``rig/style/blinks_only``): a transferred blink stops short because the target's eye is
        another shape, not because its artist moves otherwise, and the map learned from the lids
        alone bends every other motion around them (the anime head's VRChat rig cut to ``Blink``:
        0.279 per shape without the map, 0.358 with it, where ``hybrid``, using no rig, gives 0.317;
        the blinks' size reaches the eye's other shapes by ``share_growth`` already). Beside any
        other rig shape they stay in: left out there, 6 of the default set's 8 synthetic given rigs
        erred 0.001-0.005 more, none less. Blinks alone by their motion count as by their names: a
        rig or a performance whose every shape moves at least ``blink_alone`` of its motion inside
        the transferred blinks' regions (an idle animation that only blinks, a controller named
        ``Shape1``): the anime head's VRoid performance cut to one eye-close frame was 0.375 per
        shape with the map, 0.303 without (``tests/test_rig_regions.py``)."""
        from .hybrid import explained_share

        self.report_["rig/style/threshold_scale"] = kappa
        self.report_["rig/style/min_scale"] = STYLE_FROM
        blinks = {j for parts in named_blinks(atom_names).values() for j, _ in parts}
        if len(blinks) == len(A) or self._lids_alone(G0, A, triangles, names):
            self.report_["rig/style/applied"] = False
            self.report_["rig/style/blinks_only"] = True
            return None
        if kappa < STYLE_FROM:
            # another artist's rig: its motions differ from the source's by more than a smooth map of
            # them, and the map learned from it measured worse (the artist head's four realistic rigs
            # 0.737 -> 0.796 per shape; see STYLE_FROM)
            self.report_["rig/style/applied"] = False
            return None
        G, L = style_map(G0, A, triangles, self.style_smooth, self.style_ridge)
        _, change = limit_change(G0, G, 0.0)                                # each one's relative change
        self.report_.update({
            "rig/style/applied": True,
            "rig/style/explained_before": self.report_.get("rig/transfer_explains_rig",
                                                           float(np.mean(explained_share(G0, A)))),
            "rig/style/explained_after": float(np.mean(explained_share(G, A))),
            "rig/style/mean_change": float(change.mean()),
            "rig/style/max_change": float(change.max()),
            "rig/style/map_mean": float(np.linalg.norm(L, axis=(1, 2)).mean()),
        })
        return G, change

    def _lids_alone(self, G0: np.ndarray, A: np.ndarray, triangles: np.ndarray, names: list[str]) -> bool:
        """Whether every rig shape A (J, V, 3) moves at least ``blink_alone`` of its motion (squared)
        inside the regions of the transferred blinks (G0's eyeBlinkLeft / eyeBlinkRight, ``names``
        their order; the soft masks the per-shape fits weigh by): a rig of blinks, whatever their
        names. False without a transferred blink."""
        ks = [names.index(n) for n, _, _ in BLINK_HALVES if n in names]
        if not ks or not len(A):
            return False
        w = np.sqrt(region_masks(G0[ks], triangles, self.support).max(0))[None, :, None]   # (1, V, 1)
        whole = (A ** 2).sum((1, 2))
        inside = ((A * w) ** 2).sum((1, 2)) / np.maximum(whole, 1e-30)
        return bool(np.all((inside >= self.blink_alone) & (whole > 0)))

    def _expressions(self, G0: np.ndarray, atom_names: list[str], A: np.ndarray,
                     screen: np.ndarray) -> tuple[list[str], np.ndarray]:
        """The rig without the shapes that are not expressions (:func:`not_expressions`: a VRoid
        fang under the lip, a face-shape slider) among those ``screen`` marks (:func:`screenable`),
        reported in ``rig/not_expressions``."""
        if not self.drop_outliers or not screen.any():
            return atom_names, A
        from .hybrid import explained_share

        share = explained_share(G0, A)
        out = [j for j in not_expressions(share) if screen[j]]
        self.report_["rig/not_expressions"] = {atom_names[j]: round(float(share[j]), 4) for j in out}
        if not out:
            return atom_names, A
        keep = np.setdiff1d(np.arange(len(A)), out)
        return [atom_names[j] for j in keep], A[keep]

    def _threshold_scale(self, G0: np.ndarray, A: np.ndarray) -> float:
        """kappa = min(1, q / calibrate), q the mean share of the rig shapes A that non-negative
        mixes of the transfers G0 explain (reported); 1 without a rig or with ``calibrate`` 0."""
        if self.calibrate <= 0 or not len(A):
            return 1.0
        from .hybrid import explained_share

        q = float(np.mean(explained_share(G0, A)))
        kappa = min(1.0, q / self.calibrate)
        self.report_["rig/transfer_explains_rig"] = q
        self.report_["rig/threshold_scale"] = kappa
        return kappa

    @staticmethod
    def _alone(P: np.ndarray, b: np.ndarray, e: float, at: float) -> dict[int, tuple[float, float]]:
        """The controllers (columns of P) that explain the transfer b alone to at least ``at``
        (when the rig's mix explains it that far, ``e``): {column: (share explained, how far
        along b it moves, in b's units)}."""
        if e < at:
            return {}
        ab = P.T @ b                                   # (K,)
        aa = np.maximum((P ** 2).sum(0), 1e-30)
        bb = max(float(b @ b), 1e-30)
        cos2 = np.where(ab > 0, ab ** 2 / (aa * bb), 0.0)
        return {int(j): (float(cos2[j]), float(ab[j] / bb)) for j in np.nonzero(cos2 >= at)[0]}

    @staticmethod
    def _recipe_most(fits: dict[str, dict], recipes: np.ndarray,
                     atom_names: list[str]) -> dict[str, tuple[float, str]]:
        """Shape -> (the largest weight any controller's recipe gives it, that controller)."""
        return {n: (float(recipes[:, f["k"]].max()), atom_names[int(np.argmax(recipes[:, f["k"]]))])
                for n, f in fits.items()}

    @staticmethod
    def _recipe_growth(fits: dict[str, dict], grown: dict[str, float], recipes: np.ndarray,
                       atom_names: list[str], trust: float = 1.0, made: set | None = None,
                       least: float = 1.01) -> dict[str, tuple[float, str]]:
        """Shape -> (growth, the controller that needs it) for the shapes in ``made`` (those the
        rig makes, explained at least ``explained_low``: a recipe also leans on shapes the rig
        cannot make, with weights that say nothing, as a viseme on an eye turn; None: all of
        ``fits``) that no controller makes alone:
        the unmixing's recipes (``recipes``: (controllers, shapes), each controller a non-negative
        mix of the shapes at their final size) say how much of each shape a controller holds, and
        no controller moves a shape beyond its extreme (ARKit's weight 1), so a shape is at least
        as big as the largest weight any controller gives it: ``Fcl_MTH_Joy`` holding 1.4 x the
        transferred smile says the smile is short. A Left/Right shape takes the smaller of its own
        and its mirror's (left and right are made alike, and a weight inflated by a correlated
        partner often is on one side only: ``ict_anime_vroid``'s ``Fcl_MTH_A`` gives the left lower
        lip 1.87, the right 1.10, beside the jaw). 1 + trust (w - 1),
        only ever above ``least``."""
        most = RigRegionsBackend._recipe_most(fits, recipes, atom_names)
        out = {}
        for n in fits:
            if n in grown or (made is not None and n not in made):
                continue
            w, by = most[n]
            m = mirror_name(n)
            if m != n and m in most:
                w = min(w, most[m][0])
            r = 1.0 + trust * (w - 1.0)
            if r >= least:
                out[n] = (r, by)
        return out

    @staticmethod
    def _shared_growth(fits: dict[str, dict], grown: dict[str, float], G: np.ndarray, trust: float = 1.0,
                       least: float = 1.01, by: str = "motion") -> dict[str, tuple[float, str]]:
        """Shape -> (growth, from which grown shape) for the shapes no controller sizes: a
        transfer short of its controller's size in a region (a blink onto a bigger eye) is short
        there for the shapes that move with it (eyeLookDown lowers the same lid, eyeLookOut moves
        it sideways), so a shape takes 1 + c (f - 1) of a grown shape's growth f, times ``trust``
        (how far the transfers are right up to their size); the largest such growth, only ever
        above 1. ``by="motion"``: c is the share of its motion along that shape's (cos^2 in its
        own region); ``by="region"``: the cos^2 of the two motions' per-vertex magnitudes there
        (how much they move the same vertices), and a shape a controller makes alone (``alone``:
        at that controller's size, no larger than the transfer) takes none."""
        out = {}
        for n, f in fits.items():
            if n in grown or (by == "region" and f["alone"]):
                continue
            b = G[f["k"]] * f["w"]
            b = np.linalg.norm(b, axis=1) if by == "region" else b.ravel()
            bb = max(float(b @ b), 1e-30)
            best = (1.0, "")
            for p, fp in grown.items():
                a = G[fits[p]["k"]] * f["w"]
                a = np.linalg.norm(a, axis=1) if by == "region" else a.ravel()
                ab = float(a @ b)
                if ab <= 0:
                    continue
                grow = 1.0 + trust * ab * ab / (bb * max(float(a @ a), 1e-30)) * (fp - 1.0)
                if grow > best[0]:
                    best = (grow, p)
            if best[0] >= least:
                out[n] = best
        return out

    @staticmethod
    def _within_reach(growth: dict[str, float], G: np.ndarray, fits: dict[str, dict], unit: float,
                      far: dict[str, list]) -> dict[str, float]:
        """``growth`` (shape -> factor) less the factors that would move a shape's transfer (its
        largest vertex motion in G) farther than :data:`REACH` face width units ``unit``: those go
        to ``far`` (shape -> [factor, the motion it would reach, in width units]). Shapes not
        fitted (the target's own, kept as they are) are left."""
        out = {}
        for n, f in growth.items():
            top = f * float(np.linalg.norm(G[fits[n]["k"]], axis=1).max()) if n in fits else 0.0
            if top > REACH * unit:
                far[n] = [round(f, 4), round(top / unit, 3)]
            else:
                out[n] = f
        return out

    @staticmethod
    def _exclusive_growth(fits: dict[str, dict]) -> dict[str, float]:
        """Shape -> growth to its controller's size. A controller sizes only one shape, the one it
        explains best, or one Left/Right pair, each side from its own half: a lid's "close" can
        explain eyeBlinkLeft and eyeLookDownLeft (both lower the lid); only one of them is made of it.
        A controller and its halves are one controller: the left half of a vowel that opens the jaw
        explained 0.7 of the artist head's transferred mouthLowerDownLeft and grew it 7.9 x, while
        the whole vowel is jawOpen's."""
        owner: dict[int, tuple[frozenset, float]] = {}
        best = {n: max((c for c, _ in f["alone"].values()), default=0.0) for n, f in fits.items()}
        for n, f in fits.items():
            m = mirror_name(n)
            claim = frozenset({n, m} if m != n and m in fits else {n})
            for j, (cos2, _) in f["alone"].items():
                if m != n and m in best:
                    cos2 = 0.5 * (cos2 + best[m])
                if j not in owner or cos2 > owner[j][1]:
                    owner[j] = (claim, cos2)
        grown = {}
        for n, f in fits.items():
            along = [a for j, (_, a) in f["alone"].items() if n in owner[j][0]]
            if along and max(along) > 1.0:
                grown[n] = max(along)
        return grown

    def _dictionary(self, base, target, starts: dict[str, dict[str, np.ndarray]]):
        """``rig_dictionary``'s refinement and its unused atoms when its premise holds (it uses
        at least ``dictionary_min_used`` of its atoms), else None. Reported either way. When it
        holds, the dictionary is also fitted from each of ``starts`` (deformation transfer alone,
        beside hybrid's mix), and a start is kept when its dictionary reproduces the target's
        frames better by more than ``dictionary_start_margin``: the animation is the evidence of
        how the target moves, and a start far from it refines into a poorer dictionary."""
        if self.dictionary_min_used > 1:
            return None

        def fit(shapes):
            rd = RigDictionaryBackend(n_frames=self.n_frames, seed=self.seed)
            rd.report_ = {}
            out = rd.refine(shapes, target)
            return out, rd.report_

        with self._stage(f"dictionary_from_{self.init}"):
            shapes, rep = fit(base)
        if not rep.get("dictionary/used"):  # no animation and no rig
            return None
        geometric = rep.get("dictionary/geometric_only", [])
        used = 1.0 - len(geometric) / max(len(base), 1)
        take = used >= self.dictionary_min_used
        residual = float(rep.get("dictionary/fit_residual"))
        self.report_.update({"dictionary/atoms_used": used, "dictionary/taken": take,
                             "dictionary/fit_residual": residual, "dictionary/start": self.init,
                             "dictionary/start_default": self.init, f"dictionary/fit_residual_from/{self.init}": residual})
        if not take:
            return None
        for name, alt in starts.items():
            with self._stage(f"dictionary_from_{name}"):
                a_shapes, a_rep = fit(alt)
            r = float(a_rep.get("dictionary/fit_residual"))
            self.report_[f"dictionary/fit_residual_from/{name}"] = r
            if r < (1.0 - self.dictionary_start_margin) * residual:
                shapes, geometric, residual = a_shapes, a_rep.get("dictionary/geometric_only", []), r
                self.report_.update({"dictionary/start": name, "dictionary/fit_residual": r})
        return shapes, set(geometric)

    def _describe(self, e: float, beta: float, c, atoms, w, atom_names, side, how_g: str) -> str:
        """``0.96 from Fcl_EYE_Close_L (left half)``, or why the transfer was kept."""
        if beta <= 0:
            return f"{how_g} ({e:.2f} explained by the rig)"
        energy = np.array([float(np.linalg.norm(ci * a * w)) for ci, a in zip(c, atoms)])
        order = [i for i in np.argsort(-energy) if energy[i] > 0.1 * energy.max()][:3]
        order = sorted(order, key=lambda i: c[i] < 0)              # what is added first, then what is taken out
        parts = "".join(("" if j == 0 else " - " if c[i] < 0 else " + ") + ("-" if j == 0 and c[i] < 0 else "")
                        + atom_names[i] for j, i in enumerate(order))
        how = "from" if beta >= 1 else f"{beta:.0%} from"
        return f"{e:.2f} {how} {parts}{half_label(side)}" + ("" if beta >= 1 else f", rest {how_g}")
