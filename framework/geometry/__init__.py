"""Geometry: Deformation Representation, mesh operators, registration, resampling."""
from .dr import DeformationRepresentation, choose_anchor, cotangent_weights

__all__ = ["DeformationRepresentation", "choose_anchor", "cotangent_weights"]
