"""Geometry: Deformation Representation, mesh operators, registration, resampling.

The DR (:mod:`.dr`) runs its element-wise work in torch; it is imported when first named, so the
registration and the mesh operators load without torch (a second or more of every run's start).
"""
from .operators import cotangent_weights, vertex_adjacency

__all__ = ["DeformationRepresentation", "choose_anchor", "cotangent_weights", "vertex_adjacency"]


def __getattr__(name: str):
    if name in ("DeformationRepresentation", "choose_anchor"):
        from . import dr

        return getattr(dr, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
