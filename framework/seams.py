"""Seams: vertices that an exporter split into coincident copies, welded for the work.

A glTF mesh (VRoid, Ready Player Me, any game export) repeats a vertex wherever its UVs or
normals change: along every texture seam the surface is cut into pieces that touch without
sharing a vertex. To the work that is a different surface: the landmark-carrying skin falls
apart into pieces (those with few landmarks are left out of the registration), the gradient
solve lets the pieces drift apart, regions stop at the cut, a symmetric head finds no mirror.
Measured (per-shape mean / cosine, heads cut into four pieces along two cuts): the demo target
(205 copies) ``deformation_transfer`` 0.274 / 0.973 uncut, 0.513 / 0.718 cut; the artist head's
VRoid case (343 copies of 4,409 vertices) ``rig_regions`` 0.785 / 0.797 uncut, 0.997 / 0.664 cut.
Welded: 0.275 / 0.973 and 0.782 / 0.796.

So the run welds the copies for the backend (and the symmetry stage) and gives every copy its
vertex's shapes afterwards: outputs keep the vertices as they came. Copies are welded only where
they coincide in the neutral and in every shape the character carries (its ARKit shapes, rig
controllers, animation frames), so lips that touch in the neutral but part in a shape stay apart;
and copies that no shape moves (a bare head: nothing says they move together) are left apart at
the openings, along the lips' and the lids' lines of its landmarks, where a closed mouth or eye
may be modelled as two surfaces that touch.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .character import Character

__all__ = ["Weld", "find_weld", "near_openings", "weld", "unweld"]

#: copies lie within this share of the bounding-box diagonal of each other, in every pose
TOLERANCE = 1e-6
#: unmoved copies this close to a lip or lid line (a share of the mouth's or the eye's width) stay apart
OPENING = 0.2
#: the landmark loops of the openings: the inner lips, each eye's lids
OPENINGS = (tuple(range(60, 68)), tuple(range(36, 42)), tuple(range(42, 48)))


@dataclass
class Weld:
    """``index[i]``: the welded vertex of vertex i; ``first``: a vertex of each welded one;
    ``kept_apart``: pairs of copies left apart at the openings (no shape moves them)."""

    index: np.ndarray
    first: np.ndarray
    kept_apart: int = 0

    @property
    def copies(self) -> int:
        return int(len(self.index) - len(self.first))

    def take(self, X) -> np.ndarray:
        """Positions (..., V, 3) on the vertices as they came -> on the welded vertices."""
        return np.asarray(X)[..., self.first, :]

    def welded_ids(self, ids) -> np.ndarray:
        """Vertex ids as they came (-1 unknown) -> welded ids."""
        ids = np.asarray(ids)
        return np.where(ids >= 0, self.index[np.maximum(ids, 0)], -1).astype(ids.dtype)

    def vertex_ids(self, ids) -> np.ndarray:
        """Welded ids (-1 unknown) -> ids of a vertex as it came (each welded one's first copy)."""
        ids = np.asarray(ids)
        return np.where(ids >= 0, self.first[np.maximum(ids, 0)], -1).astype(ids.dtype)


def _poses(ch: Character):
    yield from ch.blendshapes.values()
    yield from ch.rig.values()
    if ch.animation is not None:
        yield from ch.animation


def find_weld(ch: Character, tolerance: float = TOLERANCE) -> Weld | None:
    """The character's coincident copies (None when it has none)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    V = np.asarray(ch.neutral, np.float64)
    tol = tolerance * (float(np.linalg.norm(V.max(0) - V.min(0))) or 1.0)
    pairs = cKDTree(V).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0:
        return None
    keep = np.ones(len(pairs), bool)     # together in every pose
    moves = np.zeros(len(pairs), bool)   # and some pose moves them: evidence that they are one vertex
    for X in _poses(ch):
        a, b = np.asarray(X, np.float64)[pairs[:, 0]], np.asarray(X, np.float64)[pairs[:, 1]]
        keep &= np.linalg.norm(a - b, axis=1) <= 10 * tol
        moves |= np.linalg.norm(a - V[pairs[:, 0]], axis=1) > 1e3 * tol
    apart = 0
    if ch.landmarks is not None:
        opening = keep & ~moves & near_openings(V[pairs[:, 0]], V, ch.landmarks)
        apart, keep = int(opening.sum()), keep & ~opening
    pairs = pairs[keep]
    if len(pairs) == 0:
        return None
    n = len(V)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    # welded ids in order of each group's first vertex: a vertex without copies keeps its order
    _, first, index = np.unique(label, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return Weld(index=rank[index.ravel()].astype(np.int64), first=first[order].astype(np.int64), kept_apart=apart)


def near_openings(points: np.ndarray, V: np.ndarray, landmarks: np.ndarray, share: float = OPENING) -> np.ndarray:
    """(n,) bool: points within ``share`` of an opening's width of its landmark loop (the inner
    lips' 60-67, each eye's 36-41 / 42-47), for the loops whose landmarks are all known."""
    P = np.asarray(points, np.float64)
    out = np.zeros(len(P), bool)
    lm = np.asarray(landmarks)
    for loop in OPENINGS:
        ids = lm[list(loop)]
        if (ids < 0).any():
            continue
        C = np.asarray(V, np.float64)[ids]
        width = float(np.linalg.norm(C.max(0) - C.min(0))) or 1.0
        A, B = C, np.roll(C, -1, axis=0)                                 # the loop's segments
        AB = B - A
        t = np.clip(np.einsum("nkc,kc->nk", P[:, None] - A[None], AB) / np.maximum((AB * AB).sum(1), 1e-30), 0, 1)
        d = np.linalg.norm(P[:, None] - (A[None] + t[..., None] * AB[None]), axis=2).min(1)
        out |= d < share * width
    return out


def weld(ch: Character, tolerance: float = TOLERANCE) -> tuple[Character, Weld | None]:
    """(the character with its copies welded, the weld), or (``ch`` itself, None) when it has none.

    Polygons that a weld leaves with a repeated corner (zero-area slivers between copies) are
    dropped, with their UV rows; OBJ groups keep their polygons.
    """
    w = find_weld(ch, tolerance)
    if w is None:
        return ch, None
    P = np.asarray(ch.polygons)
    Q = np.where(P >= 0, w.index[np.maximum(P, 0)], -1)
    valid = Q >= 0
    srt = np.sort(np.where(valid, Q, -1 - np.arange(Q.shape[1])[None, :]), axis=1)
    ok = ~(srt[:, 1:] == srt[:, :-1]).any(1)
    groups = getattr(ch, "groups", None)
    changes = dict(neutral=w.take(ch.neutral), polygons=Q[ok].astype(np.int32),
                   blendshapes={k: w.take(x) for k, x in ch.blendshapes.items()},
                   rig={k: w.take(x) for k, x in ch.rig.items()},
                   animation=None if ch.animation is None else w.take(ch.animation),
                   landmarks=None if ch.landmarks is None else w.welded_ids(ch.landmarks).astype(np.int32))
    if ch.face_texcoords is not None and len(ch.face_texcoords) == len(P):
        changes["face_texcoords"] = np.asarray(ch.face_texcoords)[ok]
    if groups:
        before = np.concatenate([[0], np.cumsum(ok)])
        changes["groups"] = [(name, int(before[min(start, len(ok))])) for name, start in groups]
    return ch.replace(**changes), w


def unweld(shapes: dict[str, np.ndarray], w: Weld | None) -> dict[str, np.ndarray]:
    """Shapes on the welded vertices -> on the vertices as they came (each copy its vertex's)."""
    if w is None:
        return shapes
    return {k: np.asarray(x)[w.index] for k, x in shapes.items()}
