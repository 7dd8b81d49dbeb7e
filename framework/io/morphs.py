"""What every writer of morph targets shares: which vertices a shape moves."""
from __future__ import annotations

import numpy as np


def moving_vertices(offsets) -> np.ndarray:
    """Ids of the vertices a shape moves: the rows of its offsets (V, 3) with a component other than
    zero (-0.0 is zero). The sparse forms keep only these: glTF's sparse accessors, UsdSkel's
    pointIndices, a PMX vertex morph's records."""
    d = np.asarray(offsets).reshape(-1, 3)
    return np.flatnonzero((d != 0).any(1))
