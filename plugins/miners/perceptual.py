"""Miners that look at renders: ``emotion_landmark`` (the seed's section 4.1) and ``expression``.

Both render every frame of both characters (grey, frontal, cached by content hash), read each
render with a packaged face model, keep for every source frame the ``top_k`` target frames that
the model finds most alike, and among those pick the one whose normalised landmark motion is
closest (the 49 inner landmarks by default).

- ``emotion_landmark``: 7-class emotion probabilities (fer + facex through LiteRT), compared by
  Jensen-Shannon divergence.
- ``expression``: MediaPipe FaceLandmarker's 51 ARKit blendshape scores minus the scores of the
  character's own neutral render, compared by Euclidean distance.
"""
from __future__ import annotations

import numpy as np

from framework.cache import Cache
from framework.registry import register

from .landmark import LandmarkPairMiner, pairwise_distances


class _TopKLandmarkMiner(LandmarkPairMiner):
    """Top-k target frames by a perceptual distance, then the closest landmark motion."""

    #: what ``framework.perception.analyze_frames`` must compute
    outputs: tuple[str, ...] = ()

    def __init__(self, top_k: int = 30, landmarks: str = "inner49", normalize: str = "spread",
                 n_pairs: int = 900, threshold: float = 0.0, render_size: int = 256,
                 cache_dir: str | None = None):
        super().__init__(landmarks=landmarks, normalize=normalize, n_pairs=n_pairs, threshold=threshold)
        self.top_k = top_k
        self.render_size = render_size
        self.cache_dir = cache_dir

    def analyze(self, fs, side: str):
        """Model outputs of a FrameSet's frames, the character's own neutral first."""
        from framework.perception import analyze_frames

        frames = np.concatenate([fs.character.neutral[None].astype(np.float32), fs.frames], 0)
        return analyze_frames(fs.character, frames, self.outputs, size=self.render_size,
                              cache=Cache(self.cache_dir), desc=f"{side} {fs.character.name}")

    def perceptual(self, source, target) -> tuple[np.ndarray, dict]:
        """(N, M) perceptual distance (inf: not comparable) and what to report."""
        raise NotImplementedError

    def _mine(self, source, target):
        if self.top_k < 1:
            raise ValueError(f"top_k must be at least 1, got {self.top_k}")
        P, report = self.perceptual(source, target)
        ms, mt = self.motions(source, target)
        L = pairwise_distances(ms, mt)
        k = min(self.top_k, P.shape[1])
        cand = np.argpartition(P, k - 1, axis=1)[:, :k]                   # (N, k) most alike by the model
        comparable = np.isfinite(P).any(1)
        Lc = np.take_along_axis(L, cand, 1)
        Lc[~np.isfinite(np.take_along_axis(P, cand, 1))] = np.inf
        best = np.argmin(Lc, 1)
        j = cand[np.arange(len(cand)), best]
        i = np.nonzero(comparable)[0]
        j, d = j[i], L[i, j[i]]
        p = P[i, j]
        # how far the chosen pair is from the best landmark match anywhere (what the model vetoed)
        report.update({"source_frames": int(len(P)), "source_frames_comparable": int(comparable.sum()),
                       "top_k": int(k), "perceptual_median_chosen": float(np.median(p)) if len(p) else float("nan"),
                       "perceptual_histogram": np.histogram(p, bins=10)[0].tolist() if len(p) else [],
                       "landmark_distance_median_unconstrained": float(np.median(L.min(1)))})
        return self.select(i, j, d, report)


@register("miner", "emotion_landmark")
class EmotionLandmarkMiner(_TopKLandmarkMiner):
    """The seed's miner: top-k target frames by emotion (Jensen-Shannon divergence of 7-class
    probabilities from fer + facex on renders), then the closest normalised landmark motion.

    Args:
        top_k: target frames kept per source frame by emotion (30 in the seed).
        landmarks: landmark set for the second step ("inner49": the seed's 49 inner points).
        normalize: landmark motion normalisation ("spread" or "scale").
        n_pairs: keep at most this many pairs, the closest by landmarks; 0 = all.
        threshold: drop pairs with a landmark distance above this; 0 = no threshold.
        render_size: render size in pixels.
        cache_dir: cache of renders and model outputs (None: the default cache; "off": none).
        reference: "none" (the seed: the classifier's probabilities as they are) or "neutral":
            each frame's probabilities divided by those of its character's own neutral render and
            renormalised, so a class the classifier sees in every render of that character (a
            grey head without eyes reads as sad) stops dominating.
    """

    outputs = ("emotion",)

    def __init__(self, top_k: int = 30, landmarks: str = "inner49", normalize: str = "spread",
                 n_pairs: int = 900, threshold: float = 0.0, render_size: int = 256,
                 cache_dir: str | None = None, reference: str = "none"):
        super().__init__(top_k=top_k, landmarks=landmarks, normalize=normalize, n_pairs=n_pairs,
                         threshold=threshold, render_size=render_size, cache_dir=cache_dir)
        if reference not in ("none", "neutral"):
            raise ValueError(f"reference must be 'none' or 'neutral', got '{reference}'")
        self.reference = reference

    def _emotions(self, x) -> np.ndarray:
        p = x.emotion[1:]
        if self.reference == "neutral":
            p = p / np.clip(x.emotion[0], 1e-6, None)
            p = p / p.sum(1, keepdims=True)
        return p

    def perceptual(self, source, target):
        from framework.perception import jensen_shannon

        a, b = self.analyze(source, "source"), self.analyze(target, "target")
        P = jensen_shannon(self._emotions(a), self._emotions(b))
        no_face = {s: int((~x.emotion_face_found[1:]).sum()) for s, x in (("source", a), ("target", b))}
        top = lambda x: np.bincount(x.emotion[1:].argmax(1), minlength=7).tolist()  # noqa: E731
        return P, {"emotion_no_face_source": no_face["source"], "emotion_no_face_target": no_face["target"],
                   "emotion_top_class_counts_source": top(a), "emotion_top_class_counts_target": top(b),
                   "renders_cached": bool(a.cached.get("emotion") and b.cached.get("emotion"))}


@register("miner", "expression")
class ExpressionMiner(_TopKLandmarkMiner):
    """Top-k target frames by MediaPipe FaceLandmarker's 51 ARKit blendshape scores (each relative to
    its character's own neutral render), then the closest normalised landmark motion.

    Args:
        top_k: target frames kept per source frame by expression scores.
        landmarks: landmark set for the second step ("inner49" or "all").
        normalize: landmark motion normalisation ("spread" or "scale").
        n_pairs: keep at most this many pairs, the closest by landmarks; 0 = all.
        threshold: drop pairs with a landmark distance above this; 0 = no threshold.
        render_size: render size in pixels.
        cache_dir: cache of renders and model outputs (None: the default cache; "off": none).
    """

    outputs = ("blendshapes",)

    def perceptual(self, source, target):
        a, b = self.analyze(source, "source"), self.analyze(target, "target")
        for side, x, fs in (("source", a, source), ("target", b, target)):
            if not x.landmarker_face_found[0]:
                from framework.errors import InputError

                ch = fs.character
                raise InputError(ch.source or ch.name, f"MediaPipe finds no face on the {side}'s neutral render, so its "
                                                       f"expression scores have no reference; use miner=landmark")
        S = a.blendshapes[1:] - a.blendshapes[0]
        T = b.blendshapes[1:] - b.blendshapes[0]
        P = pairwise_distances(np.nan_to_num(S)[:, :, None], np.nan_to_num(T)[:, :, None]) * np.sqrt(S.shape[1])
        P = P.astype(np.float64)
        P[~a.landmarker_face_found[1:]] = np.inf
        P[:, ~b.landmarker_face_found[1:]] = np.inf
        return P, {"landmarker_no_face_source": int((~a.landmarker_face_found[1:]).sum()),
                   "landmarker_no_face_target": int((~b.landmarker_face_found[1:]).sum()),
                   "renders_cached": bool(a.cached.get("blendshapes") and b.cached.get("blendshapes"))}
