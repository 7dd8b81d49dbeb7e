"""Backend ``blend``: a weighted mean of the rig-based and the learned transfer, shape by shape.

``rig_regions`` (the target's own rig, where it holds) and ``latent`` (the seed's learned
pipeline, leaning on deformation transfer where the target's latent space does not hold a shape)
err in different places: the first where its unmixing of the rig is off, the second where its
converter is. Three quarters of the first and a quarter of the second (:data:`LATENT_WEIGHT`)
err less per shape than either member over each benchmark set (README *Benchmark*). Shapes the
target already has (ARKit-named shapes of its own) stay as the artist made them, as
``rig_regions`` keeps them. Where the learned member cannot run on a target (no rig or
animation to learn from, a latent space that collapsed, too little memory, or any other failure
of it) the run prints why, its report keeps it (``blend/latent_skipped``) and the rig-based
member's shapes are the result.

The learned member is left out too where the target's rig says that its artist moves the face
unlike the source's: where mixes of the transfers explain the rig less than ``rig_regions``'
``calibrate`` share (its ``rig/threshold_scale`` below 1). The learned member learns from pairs
made by the transfer (``miner=transfer``), so there its shapes are the source artist's motions
again and the mean pulls the rig's corrections back towards them: with the MakeHuman head as the
source of the held-out targets the blend was above ``rig_regions`` on all 16 viseme and VRoid
cases, and level with it over the artist head's four (README *Held-out cases*), at four times
the seconds. Full ARKit-like rigs (``rig_regions``' dictionary) keep the learned member: there
the blend is lower on every set, the artist head's too.
"""
from __future__ import annotations

import numpy as np

from framework.errors import InputError, TrainingError
from framework.interfaces import Backend
from framework.registry import create, register

from .latent import LatentBackend

#: The learned member's share of a shape, measured from the members' saved runs
#: (``examples/blend_from_members.py --out OUT --latent-weight W``). With the signed rig member
#: the plain mean (0.5) was above ``rig_regions`` alone per shape: default set 0.3039 vs 0.3044
#: over its 25 cases but 0.3159 vs 0.3137 on its realistic 20, fresh set 0.1793 vs 0.1747,
#: held-out set 0.2045 vs 0.2004. At 0.25 it is below on each: 0.2996 (realistic 0.3112), 0.1722,
#: 0.1974 (0.15-0.35 within 0.002 of that on every set). The learned member is the weaker one
#: (0.3755 over the default 25), so it corrects the rig member's errors at a quarter's weight.
LATENT_WEIGHT = 0.25


@register("backend", "blend")
class BlendBackend(Backend):
    """Weighted mean of ``rig_regions`` and ``latent`` (its parts: the ``features``,
    ``extractor``, ``converter`` and ``miner`` config groups, as for ``backend=latent``).

    Args:
        latent_weight: the learned member's share of each shape (0: ``rig_regions`` alone, 1:
            ``latent`` alone, but for the target's own ARKit shapes, which are kept; 0.5 the
            plain mean). Default :data:`LATENT_WEIGHT`, 0.25.
        trust_rig: a shape the rig member grew to its controller's size (``rig/grown``:
            eyeBlinkLeft as far as "Fcl_EYE_Close_L" closes the lid) is the rig member's alone:
            the learned member's is at the transfer's size, and the mean would undo half of the
            growth. Elsewhere the weighted mean (the members err in different places).
        rig: arguments of the ``rig_regions`` member (its defaults when empty).
        latent: arguments of the ``latent`` member (configs/budget/backend/<experiment>_blend.yaml
            sets the budget's, as ``<experiment>_latent.yaml`` does for ``backend=latent``).
        latent_min_scale: the learned member runs only where the rig member's threshold scale
            (``rig/threshold_scale``: q / calibrate, at most 1, q the share of the target's rig
            that mixes of the transfers explain) is at least this; 1: only where the transfers
            explain the rig as a source of the target's own style does; 0: always. Targets
            without that scale (no rig; an ARKit-like animation, which ``rig_regions`` fits with
            its dictionary) always take the mean.
        seed: seed of both members.
    """

    components = LatentBackend.components
    needs_landmarks = True

    def __init__(self, latent_weight: float = LATENT_WEIGHT, trust_rig: bool = True, rig: dict = {},  # noqa: B006
                 latent: dict = {}, latent_min_scale: float = 1.0, seed: int = 0):  # noqa: B006
        if not 0.0 <= float(latent_weight) <= 1.0:
            raise ValueError(f"backend.latent_weight must lie in [0, 1], got {latent_weight}")
        if not 0.0 <= float(latent_min_scale) <= 1.0:
            raise ValueError(f"backend.latent_min_scale must lie in [0, 1], got {latent_min_scale}")
        self.latent_min_scale = float(latent_min_scale)
        self.latent_weight = float(latent_weight)
        self.trust_rig = bool(trust_rig)
        self.rig = dict(rig or {})
        self.latent = dict(latent or {})
        self.seed = seed
        for key, name in (("rig", "rig_regions"), ("latent", "latent")):
            self._member(key, name)  # a misspelt member setting: said now, not after the inputs have loaded

    def _member(self, key: str, name: str) -> Backend:
        try:
            return create("backend", name, **{"seed": self.seed, **getattr(self, key)})
        except (TypeError, ValueError) as e:
            raise ValueError(f"backend.{key} holds the {name} member's settings: {e}") from None

    def _members(self):
        rig, lat = self._member("rig", "rig_regions"), self._member("latent", "latent")
        lat.use_components({k: getattr(self, k) for k in self.components if getattr(self, k, None) is not None})
        for m in (rig, lat):
            m.log = self.log
        return rig, lat

    def _transfer(self, source, target):
        rig, lat = self._members()
        a = rig.transfer(source, target)
        self.report_.update(self._member_report(rig.report_, "rig"))
        b, why = None, self.another_artist(rig.report_)
        if self.latent_weight > 0 and why is None:
            try:
                b = lat.transfer(source, target)
            except (InputError, TrainingError, MemoryError) as e:   # it cannot learn this target
                why = str(e)
            except Exception as e:  # noqa: BLE001  the rig member's shapes stand; the run says why
                why = f"{type(e).__name__}: {e}"
        self.members_ = (rig, lat if b is not None else None)
        if b is not None:
            self.report_.update(self._member_report(lat.report_, "latent", others="latent/"))
        own = set(target.blendshapes)
        if b is None:
            self.report_["blend/latent_weight"] = 0.0
            self.report_["blend/latent_skipped"] = why or "latent_weight is 0"
            return a
        self.report_["blend/latent_weight"] = self.latent_weight
        wts = self.weights(a, b, own, set(self.report_.get("rig/grown") or ()))
        self.report_["blend/latent_weights"] = {n: round(v, 4) for n, v in wts.items()}
        src = self.report_.get("sources")
        if isinstance(src, dict):
            def learned(n):   # how much of the learned member's shape is its own (the rest: the transfer)
                share = self.report_.get(f"latent/learned_share/{n}")
                geo = self.report_.get("latent/geometric/backend") or "the geometric transfer"
                return "" if share is None else f" ({share:.2f} learned, the rest {geo})"

            self.report_["sources"] = {n: s if wts.get(n, 0.0) <= 0 else
                                       f"{1 - wts[n]:.2f} x ({s}) + {wts[n]:.2f} x the learned pipeline's{learned(n)}"
                                       for n, s in src.items()}
        return self._mix(a, b, wts)

    @staticmethod
    def _member_report(report: dict, member: str, others: str = "") -> dict:
        """A member's report for blend's: its stages' seconds and memory named by the member
        (``time/geometric`` -> ``time/rig_geometric``: timings.json's ``transfer/rig_geometric``),
        every other key after ``others``."""
        def key(k: str) -> str:
            kind, slash, rest = k.partition("/")
            return f"{kind}/{member}_{rest}" if slash and kind in ("time", "memory") else others + k
        return {key(k): v for k, v in report.items()}

    def another_artist(self, rig_report: dict) -> str | None:
        """Why the learned member is left out on this target, from the rig member's report (None
        where it runs): the transfers explain the target's rig below ``latent_min_scale``."""
        scale = rig_report.get("rig/threshold_scale")
        if scale is None or float(scale) >= self.latent_min_scale:
            return None
        q = rig_report.get("rig/transfer_explains_rig")
        how = f"{q:.2f} of" if q is not None else "only part of"
        return (f"mixes of the transfers explain {how} the target's rig (threshold scale {scale:.2f} < "
                f"{self.latent_min_scale:g}): its artist moves the face unlike the source's, and the "
                f"learned member learns from the transfer")

    def weights(self, a: dict, b: dict, keep: set, grown: set) -> dict[str, float]:
        """The learned member's weight per shape of ``a``: 0 where ``b`` has none, the name is in
        ``keep`` (the target's own shapes) or, with ``trust_rig``, in ``grown`` (shapes at their
        controller's size); ``latent_weight`` elsewhere."""
        return {n: 0.0 if n in keep or n not in b or (self.trust_rig and n in grown) else self.latent_weight
                for n in a}

    @staticmethod
    def _mix(a: dict, b: dict | None, weights: dict[str, float]) -> dict:
        """Per shape (1 - w) a + w b with w from ``weights`` (``a``'s where w is 0 or absent)."""
        if b is None:
            return a
        return {n: x if weights.get(n, 0.0) <= 0 else
                ((1.0 - weights[n]) * np.asarray(x, np.float64) + weights[n] * np.asarray(b[n], np.float64)
                 ).astype(np.float32)
                for n, x in a.items()}

    def _transfer_expressions(self, source, target, expressions):
        if getattr(self, "members_", None) is None:
            self._transfer(source, target)
        rig, lat = self.members_
        a = rig.transfer_expressions(source, target, expressions)
        b = lat.transfer_expressions(source, target, expressions) if lat is not None else None
        return self._mix(a, b, dict.fromkeys(b or (), self.latent_weight))
