"""Mesh operators on plain arrays (numpy / scipy / libigl, no torch): edge adjacency, boundary loops,
cotangent weights.

They are the registration's and the DR's alike; kept out of :mod:`framework.geometry.dr` so that a
run that never computes DR features (every backend but the learned one) does not import torch.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def vertex_adjacency(triangles: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) symmetric 0/1 matrix of the mesh's edges (a degenerate triangle's repeated vertex
    gives a 1 on the diagonal)."""
    T = np.asarray(triangles, np.int64)
    i = np.concatenate([T[:, 0], T[:, 1], T[:, 2]])
    j = np.concatenate([T[:, 1], T[:, 2], T[:, 0]])
    A = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return ((A + A.T) > 0).astype(np.float64).tocsr()


def boundary_loops(triangles: np.ndarray) -> list[np.ndarray]:
    """The mesh's holes: each closed chain of boundary edges (edges of one triangle only) as its
    vertex ids in order around the hole. A boundary vertex where two holes touch (a bow tie) ends
    its chain: such a chain is not returned."""
    T = np.asarray(triangles, np.int64)
    e = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    b = e[counts[inv.ravel()] == 1]                       # boundary edges, as the triangles orient them
    if not len(b):
        return []
    nxt: dict[int, list[int]] = {}
    for a, c in b:
        nxt.setdefault(int(a), []).append(int(c))
    loops, used = [], set()
    for start in list(nxt):
        if start in used or len(nxt[start]) != 1:
            continue
        chain, v = [start], nxt[start][0]
        while v != start and v in nxt and len(nxt[v]) == 1 and v not in used and len(chain) <= len(b):
            chain.append(v)
            v = nxt[v][0]
        used.update(chain)
        if v == start and len(chain) >= 3:
            loops.append(np.asarray(chain, np.int64))
    return loops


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
