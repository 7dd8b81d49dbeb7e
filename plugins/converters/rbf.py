"""Converter ``rbf``: radial basis interpolation between latent spaces."""
from __future__ import annotations

import numpy as np
from scipy.interpolate import RBFInterpolator

from framework.interfaces import Converter
from framework.registry import register


@register("converter", "rbf")
class RBFConverter(Converter):
    """Radial basis function regression from source codes to target codes (scipy).

    Codes are standardised first; ``smoothing`` > 0 turns interpolation into regression, which
    noisy mined pairs (and repeated source codes) need.

    Args:
        kernel: scipy kernel name ("thin_plate_spline", "gaussian", "multiquadric", "linear" ...).
        smoothing: regularisation (0 interpolates exactly).
        epsilon: shape parameter for the kernels that need one.
        neighbors: use only this many nearest pairs per query (0 = all).
        degree: degree of the polynomial tail (1 = affine).
    """

    def __init__(self, kernel: str = "thin_plate_spline", smoothing: float = 1.0, epsilon: float = 1.0,
                 neighbors: int = 0, degree: int = 1):
        self.kernel = kernel
        self.smoothing = smoothing
        self.epsilon = epsilon
        self.neighbors = neighbors
        self.degree = degree

    def _fit(self, zs, zt):
        self.in_ = (zs.mean(0), zs.std(0) + 1e-6)
        self.out_ = (zt.mean(0), zt.std(0) + 1e-6)
        X = (zs - self.in_[0]) / self.in_[1]
        Y = (zt - self.out_[0]) / self.out_[1]
        self.rbf_ = RBFInterpolator(X.astype(np.float64), Y.astype(np.float64), kernel=self.kernel,
                                    smoothing=self.smoothing, epsilon=self.epsilon,
                                    neighbors=self.neighbors or None, degree=self.degree)

    def _predict(self, zs):
        return self.rbf_((zs - self.in_[0]) / self.in_[1]) * self.out_[1] + self.out_[0]
