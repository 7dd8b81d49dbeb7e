"""Miner ``landmark``: pairs of frames whose normalised landmark motion is closest."""
from __future__ import annotations

import numpy as np

from framework import landmarks as lm
from framework.errors import InputError
from framework.geometry.registration import similarity_transform
from framework.interfaces import Pairs, PairMiner
from framework.registry import register


def landmark_motion(frames: np.ndarray, neutral: np.ndarray, ids: np.ndarray, stable: np.ndarray,
                    normalize: str = "spread") -> np.ndarray:
    """Per-frame landmark displacement from the neutral, head pose removed, normalised.

    Args:
        frames: (N, V, 3).
        neutral: (V, 3).
        ids: (k,) landmark vertex ids.
        stable: positions (into ``ids``) of the landmarks used for the head pose.
        normalize: "scale" (displacements over the eye-corner distance) or "spread" (each
            landmark's displacement over its own RMS motion in these frames: each character
            moves like itself).

    Returns:
        (N, k, 3) float32.
    """
    L0 = neutral[ids].astype(np.float64)
    L = frames[:, ids].astype(np.float64)
    out = np.empty_like(L)
    for n in range(len(L)):
        s, R, t = similarity_transform(L[n, stable], L0[stable])
        out[n] = s * L[n] @ R.T + t - L0
    scale = float(np.linalg.norm(L0.max(0) - L0.min(0))) or 1.0
    out /= scale
    if normalize == "spread":
        spread = np.sqrt((out ** 2).sum(2).mean(0))              # (k,) RMS motion per landmark
        out /= (spread + 0.05 * spread.max() + 1e-12)[None, :, None]
    elif normalize != "scale":
        raise ValueError(f"normalize must be 'spread' or 'scale', got '{normalize}'")
    return out.astype(np.float32)


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RMS distance between every row of a (N, k, 3) and of b (M, k, 3) -> (N, M)."""
    A = a.reshape(len(a), -1).astype(np.float64)
    B = b.reshape(len(b), -1).astype(np.float64)
    d2 = (A ** 2).sum(1)[:, None] + (B ** 2).sum(1)[None] - 2 * A @ B.T
    return np.sqrt(np.maximum(d2, 0) / a.shape[1]).astype(np.float32)


def common_landmarks(source, target, subset: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Landmark vertex ids known on both characters (source ids, target ids, their 68-indices)."""
    for side, ch in (("source", source), ("target", target)):
        if ch.landmarks is None:
            raise InputError(ch.source or ch.name, f"the {side} has no landmarks.json; pair mining by "
                                                   f"landmarks needs the 68-point landmark vertices")
    keep = np.array(lm.subset(subset))
    ok = keep[(source.landmarks[keep] >= 0) & (target.landmarks[keep] >= 0)]
    if len(ok) < 6:
        raise InputError(target.source or target.name, f"only {len(ok)} landmarks known on both characters")
    return source.landmarks[ok], target.landmarks[ok], ok


@register("miner", "landmark")
class LandmarkPairMiner(PairMiner):
    """For each source frame, the target frame with the closest normalised landmark motion.

    Args:
        landmarks: "all" (68) or "inner49" (without the jaw contour and inner mouth corners).
        normalize: "spread" (per-landmark motion over the character's own spread) or "scale".
        n_pairs: keep at most this many pairs, the closest (900 in the seed); 0 = all.
        threshold: drop pairs farther than this (in the normalised units); 0 = no threshold.
    """

    def __init__(self, landmarks: str = "all", normalize: str = "spread", n_pairs: int = 900,
                 threshold: float = 0.0):
        self.landmarks = landmarks
        self.normalize = normalize
        self.n_pairs = n_pairs
        self.threshold = threshold

    def motions(self, source, target):
        si, ti, which = common_landmarks(source.character, target.character, self.landmarks)
        stable = np.array([k for k, w in enumerate(which) if w in lm.STABLE])
        if len(stable) < 4:
            stable = np.arange(len(which))
        ms = landmark_motion(source.frames, source.character.neutral, si, stable, self.normalize)
        mt = landmark_motion(target.frames, target.character.neutral, ti, stable, self.normalize)
        return ms, mt

    def _mine(self, source, target):
        ms, mt = self.motions(source, target)
        D = pairwise_distances(ms, mt)
        j = np.argmin(D, axis=1)
        return self.select(np.arange(len(j)), j, D[np.arange(len(j)), j], {"source_frames": int(len(j))})

    def select(self, i: np.ndarray, j: np.ndarray, d: np.ndarray, report: dict) -> Pairs:
        """Keep the candidate pairs (i, j) at landmark distance d under the threshold, at most
        ``n_pairs`` of them (the closest), and report what was kept."""
        keep = np.ones(len(i), bool)
        if self.threshold > 0:
            keep &= d <= self.threshold
        order = np.argsort(d[keep], kind="stable")
        idx = np.nonzero(keep)[0][order]
        if self.n_pairs:
            idx = idx[: self.n_pairs]
        idx = np.sort(idx)
        if len(idx) == 0:
            closest = f"closest {d.min():.3f}" if len(d) else "no candidate pair"
            raise RuntimeError(f"{type(self).__name__}: no pair under threshold {self.threshold} "
                               f"({closest}); raise miner.threshold")
        hist, edges = np.histogram(d, bins=10)
        report = dict(report)
        report.update({"pairs": int(len(idx)), "distinct_target_frames": int(len(np.unique(j[idx]))),
                       "distance_median_all": float(np.median(d)), "distance_median_kept": float(np.median(d[idx])),
                       "distance_max_kept": float(d[idx].max()),
                       "histogram_counts": hist.tolist(), "histogram_edges": edges.tolist()})
        return Pairs(i[idx], j[idx], d[idx], report)
