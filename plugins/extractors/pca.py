"""Extractor ``pca``: a linear latent space of a character's features."""
from __future__ import annotations

import numpy as np

from framework.interfaces import Extractor
from framework.registry import register


def feature_scaling(F: np.ndarray) -> tuple[np.ndarray, float]:
    """Mean (V, C) and one global scale of features (N, V, C): static vertices keep their small
    weight instead of being blown up by a per-dimension standardisation."""
    mean = F.mean(0)
    scale = float((F - mean).std()) or 1.0
    return mean.astype(np.float32), scale


@register("extractor", "pca")
class PCAExtractor(Extractor):
    """Linear latent space of a character's expressions (principal components of its features).

    Exact (up to the features' own round trip) when ``latent_dim`` reaches the rank of the
    frames, e.g. the number of rig controllers with offset features.

    Args:
        latent_dim: size of a code (capped by the number of frames).
    """

    def __init__(self, latent_dim: int = 25):
        self.latent_dim = latent_dim

    def memory_estimate(self, n_frames, n_vertices, channels):
        """Bytes of the features (float32), their normalised float64 copy and the SVD's
        factors and workspace (about three more of it)."""
        return int((4 + 4 * 8) * n_frames * n_vertices * channels)

    def _fit(self, F, character):
        self.mean_, self.scale_ = feature_scaling(F)
        X = ((F - self.mean_) / self.scale_).reshape(len(F), -1).astype(np.float64)
        _, S, Vt = np.linalg.svd(X, full_matrices=False)
        d = int(min(self.latent_dim, len(S)))
        self.components_ = Vt[:d].astype(np.float32)
        self.explained_ = float((S[:d] ** 2).sum() / max((S ** 2).sum(), 1e-30))
        self.latent_dim_ = d
        self.log("pca/explained_variance", self.explained_)

    def _encode(self, F):
        X = ((F - self.mean_) / self.scale_).reshape(len(F), -1)
        return X @ self.components_.T

    def _decode(self, z):
        X = z @ self.components_
        return X.reshape(len(z), *self.mean_.shape) * self.scale_ + self.mean_
