"""Feature plugins: Deformation Representation (``dr``, the seed's) and plain offsets (``offsets``)."""
from __future__ import annotations

import numpy as np

from framework.interfaces import Features
from framework.registry import register


@register("features", "dr")
class DRFeatures(Features):
    """Deformation Representation: log R (3) and symmetric S (6) per vertex.

    Args:
        refine: least-squares solves of the inverse (0 = the seed's inverse alone; see
            framework/geometry/dr.py).
    """

    channels = 9

    def __init__(self, refine: int = 3):
        self.refine = refine

    def _fit(self, character, frames):
        from framework.geometry.dr import DeformationRepresentation, choose_anchor  # torch: only where DR runs

        anchor = choose_anchor(character.neutral, frames)
        self.dr_ = DeformationRepresentation(character.neutral, character.triangles, anchor=anchor)

    def _forward(self, frames):
        return self.dr_.forward(frames)

    def _inverse(self, features):
        return self.dr_.inverse(features, refine=self.refine)


@register("features", "offsets")
class OffsetFeatures(Features):
    """Offsets from the neutral, (N, V, 3): linear, exact, not rotation aware."""

    channels = 3

    def __init__(self):
        pass

    def _fit(self, character, frames):
        self.neutral_ = character.neutral.astype(np.float32)

    def _forward(self, frames):
        return frames - self.neutral_[None]

    def _inverse(self, features):
        return features + self.neutral_[None]
