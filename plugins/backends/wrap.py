"""Backend ``wrap``: source offsets carried to the target through the registration.

What a user gets from a wrap / surface-deform tool: each target vertex takes the offset of the
point of the registered source surface it lies on, rotated and scaled by the similarity that
took the source into target space.
"""
from __future__ import annotations

import numpy as np

from framework.geometry.registration import harmonic_fill
from framework.interfaces import Backend
from framework.registry import register

from .correspondence import register_pair


@register("backend", "wrap")
class WrapBackend(Backend):
    """Surface wrap of the source's shapes onto the target.

    Args:
        landmarks: landmark set used for the registration: "all" (68), "inner49" or a list of ids.
        stiffness: non-rigid ICP Laplacian weights, relaxed in this order.
        icp_iterations: ICP iterations at each stiffness.
        max_distance: ICP rejects closest points farther than this (share of the target diagonal).
        fill_distance: a skin vertex whose closest registered point faces away, this close to the
            surface (share of the diagonal), moves as its neighbours do.
        motion_registration: slide the registration along the target's surface until the source's
            motions match the target's rig or animation, where they are its own
            (:func:`~plugins.backends.correspondence.motion_refined`). Off here: the classical
            transfers stay as the literature makes them; the rig backends turn it on.
    """

    needs_landmarks = True

    def __init__(self, landmarks: str | list[int] = "all", stiffness: list[float] = (3.0, 1.0, 0.3, 0.1),
                 icp_iterations: int = 3, max_distance: float = 0.05, fill_distance: float = 0.01,
                 motion_registration: bool = False):
        self.landmarks = landmarks
        self.motion_registration = bool(motion_registration)
        self.fill_distance = fill_distance
        self.stiffness = stiffness
        self.icp_iterations = icp_iterations
        self.max_distance = max_distance

    def registration(self, source, target):
        reg = register_pair(source, target, self.landmarks, tuple(self.stiffness),
                            self.icp_iterations, self.max_distance, motion=self.motion_registration)
        self.report_.update({f"registration/{k}": v for k, v in reg.report.items()
                             if not isinstance(v, list)})
        self.report_["registration/residual"] = reg.residual
        return reg

    def wrapped_offsets(self, source, target, reg) -> tuple[list[str], np.ndarray]:
        """(names, (K, V_t, 3)) source offsets carried onto the target vertices."""
        names = list(source.blendshapes)
        D = np.stack([source.blendshapes[n] - source.neutral for n in names]).astype(np.float64)
        m = reg.target_on_source
        Dt = m.apply(D, source.triangles)
        Dt = reg.scale * Dt @ reg.rotation.T
        Dt[:, ~m.valid] = 0.0
        # a back-facing closest point is no counterpart, but a vertex right on the surface has one
        # nearby: zero offsets there kept every lid rim open in a blink (0.29 -> 0.18 mean error)
        near = ~m.valid & (m.distance <= self.fill_distance * target.diagonal)
        if reg.target_skin is not None:
            near &= reg.target_skin
        if near.any():
            Dt = harmonic_fill(Dt, ~near, target.triangles)
        self.report_["wrap/filled_vertices"] = int(near.sum())
        return names, Dt

    def _transfer(self, source, target):
        reg = self.registration(source, target)
        names, Dt = self.wrapped_offsets(source, target, reg)
        return {n: target.neutral + Dt[k] for k, n in enumerate(names)}
