"""Backend ``hybrid``: wrap and deformation transfer mixed at the share the target's rig explains best.

The two classical transfers err in opposite ways. Deformation transfer integrates the source's
deformation gradients: where the target's features are bigger than the source's (a stylized
character's eyes), the motions come out too small (a blink closes 0.4-0.8 of the way). The wrap
carries the source's offsets as they are: right where the two faces differ in shape but not in
how they move, wrong where the target's own geometry should change the motion (an artist's head).

Which one a target needs is evidence its own rig gives without ground truth: the rig's
controllers (or its animation's most different frames, or ARKit shapes it already has) are
mixes of its true ARKit motions, so the better set of 52 shapes is the one whose non-negative
mixes reproduce them best. The backend tries the mixes ``s * wrap + (1 - s) * transfer`` for
``s`` in ``shares`` and keeps the one whose shapes explain the most of the rig on average
(``report_["hybrid/explained"]`` per share). A target with neither rig nor animation gets
``default_share``.
"""
from __future__ import annotations

import numpy as np

from framework.registry import register

from .deformation_transfer import DeformationTransferBackend
from .rig_regions import gram_nnls, not_expressions, rig_atoms, screenable


def explained_share(shapes: np.ndarray, atoms: np.ndarray) -> np.ndarray:
    """(J,) share of each atom (J, V, 3) that a non-negative mix of ``shapes`` (K, V, 3) explains:
    1 - min_{c >= 0} |atom - sum_k c_k shape_k|^2 / |atom|^2.

    Solved on the K x K Gram matrix (:func:`gram_nnls`), so each atom costs a K-sized NNLS
    whatever the mesh's size.
    """
    return gram_nnls(shapes, atoms)[1]


@register("backend", "hybrid")
class HybridBackend(DeformationTransferBackend):
    """Wrap and deformation transfer, mixed at the share that best explains the target's own rig.

    Args:
        landmarks: landmark set used for the registration: "all" (68), "inner49" or a list of ids.
        stiffness: non-rigid ICP Laplacian weights, relaxed in this order.
        icp_iterations: ICP iterations at each stiffness.
        max_distance: ICP rejects closest points farther than this (share of the target diagonal).
        prior_weight: deformation transfer's pull towards the wrap result.
        shares: the wrap's shares tried (0: deformation transfer alone, 1: the wrap alone).
        default_share: the share for a target with no rig, animation or ARKit shapes of its own.
        max_frames: a target with only an animation is judged on at most this many of its most
            different frames.
        seed: seed of the frame sampling.
        motion_registration: slide the registration until the source's motions match the target's
            rig (see ``wrap``); off here, on where ``rig_regions`` starts from this backend.
    """

    def __init__(self, landmarks: str | list[int] = "all", stiffness: list[float] = (3.0, 1.0, 0.3, 0.1),
                 icp_iterations: int = 3, max_distance: float = 0.05, prior_weight: float = 1e-3,
                 shares: list[float] = (0.0, 0.25, 0.5, 0.75, 1.0), default_share: float = 0.25,
                 max_frames: int = 100, seed: int = 0, motion_registration: bool = False):
        super().__init__(landmarks, stiffness, icp_iterations, max_distance, prior_weight,
                         motion_registration=motion_registration)
        self.shares = [float(s) for s in shares]
        if not self.shares or any(not 0.0 <= s <= 1.0 for s in self.shares):
            raise ValueError(f"hybrid: shares must be values in [0, 1], got {list(shares)}")
        if not 0.0 <= float(default_share) <= 1.0:
            raise ValueError(f"hybrid: default_share must be in [0, 1], got {default_share}")
        self.default_share = float(default_share)
        self.max_frames = int(max_frames)
        self.seed = seed

    def members(self, source, target) -> tuple[list[str], np.ndarray, np.ndarray]:
        """(names, wrap offsets, deformation transfer offsets), both (K, V_t, 3), from one registration."""
        reg = self.registration(source, target)
        names, Dwrap = self.wrapped_offsets(source, target, reg)
        dt = self.gradient_solve(source, target, reg, names, Dwrap)
        N0 = target.neutral.astype(np.float64)
        return names, Dwrap, np.stack([dt[n] - N0 for n in names])

    def evidence(self, Dwrap: np.ndarray, Ddt: np.ndarray, atoms: np.ndarray,
                 screen: np.ndarray | None = None) -> dict[float, float]:
        """share -> mean share of ``atoms`` that the mix ``share * Dwrap + (1 - share) * Ddt`` explains;
        ``screen`` (J,) bool: the atoms that may be left out as no expressions
        (:func:`~plugins.backends.rig_regions.not_expressions`, judged on the members' even mix: a VRoid
        fang pulls every share down, but not alike; ``hybrid/left_out`` says how many)."""
        keep = np.ones(len(atoms), bool)
        if screen is not None:
            out = [j for j in not_expressions(explained_share(0.5 * (Dwrap + Ddt), atoms)) if screen[j]]
            keep[out] = False
            self.report_["hybrid/left_out"] = len(out)
        return {s: float(explained_share(s * Dwrap + (1 - s) * Ddt, atoms[keep]).mean()) for s in self.shares}

    def _transfer(self, source, target):
        names, Dwrap, Ddt = self.members(source, target)
        N0 = target.neutral.astype(np.float64)
        # the frames themselves (recovering a performance's controllers costs a minute on an ARKit-like
        # rig, whose animation rig_regions then leaves to the dictionary anyway)
        atom_names, atoms, kind = rig_atoms(target, self.max_frames, self.seed, recover=False)
        if len(atoms):
            scores = self.evidence(Dwrap, Ddt, atoms, screenable(atom_names, kind, target))
            share = max(scores, key=scores.get)
            self.report_["hybrid/explained"] = {f"{s:g}": round(v, 5) for s, v in scores.items()}
            out = self.report_.get("hybrid/left_out", 0)
            self.report_["hybrid/evidence"] = (f"{len(atoms) - out} {'frames' if kind == 'frames' else 'rig shapes'} of "
                                               f"the target" + (f", {out} left out as no expressions" if out else ""))
        else:
            share = self.default_share
            self.report_["hybrid/evidence"] = "none (no rig, animation or ARKit shapes): the default share"
        self.report_["hybrid/wrap_share"] = share
        # the other start a refining backend may weigh (rig_regions' dictionary): deformation transfer alone
        self.alternatives_ = ({"deformation_transfer": {n: (N0 + Ddt[k]).astype(np.float32) for k, n in enumerate(names)}}
                              if share > 0 else {})
        D = share * Dwrap + (1 - share) * Ddt
        return {n: N0 + D[k] for k, n in enumerate(names)}
