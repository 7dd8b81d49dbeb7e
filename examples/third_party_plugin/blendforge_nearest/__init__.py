"""Backend ``nearest_vertex``: each target vertex takes the mean offset of its k nearest source
vertices after a landmark similarity alignment. Crude, but a real transfer, and an example of a
plugin that lives outside blendforge."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from framework.geometry.registration import similarity_transform
from framework.interfaces import Backend
from framework.registry import register


@register("backend", "nearest_vertex")
class NearestVertexBackend(Backend):
    """Offsets of the k nearest similarity-aligned source vertices, inverse-distance weighted.

    Args:
        k: neighbours per target vertex.
    """

    needs_landmarks = True

    def __init__(self, k: int = 4):
        self.k = k

    def _transfer(self, source, target):
        if target.landmarks is None:
            raise ValueError("nearest_vertex needs landmarks on the target")
        ok = (source.landmarks >= 0) & (target.landmarks >= 0)
        s, R, t = similarity_transform(source.neutral[source.landmarks[ok]],
                                       target.neutral[target.landmarks[ok]])
        aligned = s * source.neutral @ R.T + t
        dist, idx = cKDTree(aligned).query(target.neutral, k=self.k)
        dist, idx = dist.reshape(len(idx), -1), idx.reshape(len(idx), -1)
        w = 1.0 / np.maximum(dist, 1e-9)
        w /= w.sum(1, keepdims=True)
        self.report_["mean_distance"] = float(dist.mean() / target.diagonal)
        out = {}
        for n, shape in source.blendshapes.items():
            d = s * (shape - source.neutral) @ R.T
            out[n] = target.neutral + (d[idx] * w[..., None]).sum(1)
        return out
