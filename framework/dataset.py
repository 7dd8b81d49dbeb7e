"""A character's animation dataset, sampled from its blendshapes or rig controllers as the seed does.

Frames are mixtures of the character's own shapes (offsets from the neutral):
- frame 0 is the neutral;
- "emotion" frames: jittered combinations that read as the six basic emotions (needs ARKit
  names; a rig with other names gets none);
- "random" frames: a few controllers at random weights, and for a controller with a left/right
  partner the partner moves with it part of the time.
Everything is vectorised; the same seed gives the same frames.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .character import Character
from .errors import InputError
from .symmetry import find_mirror

#: ARKit weights of the six basic emotions (FACS action units read through ARKit's shapes).
EMOTIONS: dict[str, dict[str, float]] = {
    "happy": {"mouthSmileLeft": 0.85, "mouthSmileRight": 0.85, "cheekSquintLeft": 0.5,
              "cheekSquintRight": 0.5, "eyeSquintLeft": 0.3, "eyeSquintRight": 0.3,
              "mouthDimpleLeft": 0.2, "mouthDimpleRight": 0.2},
    "sad": {"browInnerUp": 0.8, "mouthFrownLeft": 0.7, "mouthFrownRight": 0.7,
            "mouthShrugLower": 0.35, "eyeLookDownLeft": 0.2, "eyeLookDownRight": 0.2,
            "mouthPressLeft": 0.2, "mouthPressRight": 0.2},
    "angry": {"browDownLeft": 0.9, "browDownRight": 0.9, "eyeSquintLeft": 0.4,
              "eyeSquintRight": 0.4, "noseSneerLeft": 0.4, "noseSneerRight": 0.4,
              "mouthPressLeft": 0.45, "mouthPressRight": 0.45, "mouthRollLower": 0.2},
    "surprised": {"browInnerUp": 0.8, "browOuterUpLeft": 0.8, "browOuterUpRight": 0.8,
                  "eyeWideLeft": 0.8, "eyeWideRight": 0.8, "jawOpen": 0.5, "mouthFunnel": 0.2},
    "fearful": {"browInnerUp": 0.85, "browOuterUpLeft": 0.4, "browOuterUpRight": 0.4,
                "eyeWideLeft": 0.7, "eyeWideRight": 0.7, "mouthStretchLeft": 0.6,
                "mouthStretchRight": 0.6, "jawOpen": 0.2},
    "disgusted": {"noseSneerLeft": 0.8, "noseSneerRight": 0.8, "mouthUpperUpLeft": 0.6,
                  "mouthUpperUpRight": 0.6, "browDownLeft": 0.4, "browDownRight": 0.4,
                  "cheekSquintLeft": 0.3, "cheekSquintRight": 0.3, "mouthFrownLeft": 0.2,
                  "mouthFrownRight": 0.2},
}


@dataclass
class RigDataset:
    """Sampled frames of one character.

    Attributes:
        names: the K controllers (or blendshapes) that were mixed.
        weights: (N, K) float32 controller weights of each frame.
        frames: (N, V, 3) float32 absolute positions.
        kinds: (N,) labels: "neutral", "emotion:<name>", "random".
    """

    names: list[str]
    weights: np.ndarray
    frames: np.ndarray
    kinds: np.ndarray


_SIDE = re.compile(r"^(.*?)([_.\-\s]?)(l|r|left|right)$", re.I)


def _name_partner(names: list[str]) -> dict[int, int]:
    """Pairs found by name: eyeBlinkLeft/eyeBlinkRight, lid_L/lid_R, ..."""
    keyed: dict[tuple[str, str], int] = {}
    for i, n in enumerate(names):
        m = _SIDE.match(n)
        if m and m.group(1) and (m.group(2) or len(m.group(3)) > 1):
            side = "l" if m.group(3).lower().startswith("l") else "r"
            keyed[(m.group(1).lower() + m.group(2), side)] = i
    out = {}
    for (base, side), i in keyed.items():
        j = keyed.get((base, "r" if side == "l" else "l"))
        if j is not None:
            out[i] = j
    return out


def find_mirror_partners(names: list[str], deltas: np.ndarray, neutral: np.ndarray,
                         min_corr: float = 0.8) -> dict[int, int]:
    """Left/right partners among controllers: by name first, then by mirrored geometry.

    A controller whose offsets, mirrored in x, correlate above ``min_corr`` with another
    controller's offsets is its partner (works for rigs with meaningless names).

    Args:
        names: K controller names.
        deltas: (K, V, 3) offsets from the neutral.
        neutral: (V, 3).

    Returns:
        index -> partner index (symmetric).
    """
    out = _name_partner(names)
    rest = [i for i in range(len(names)) if i not in out]
    if len(rest) < 2:
        return out
    mirror = find_mirror(neutral)
    mm, miss = mirror.partner, float(mirror.miss.mean())
    if miss > 0.02:  # not a symmetric head: geometry cannot tell partners
        return out
    D = deltas[rest]
    M = D[:, mm].copy()
    M[..., 0] *= -1
    a = D.reshape(len(rest), -1)
    b = M.reshape(len(rest), -1)
    na = np.linalg.norm(a, axis=1) + 1e-12
    corr = (a @ b.T) / (na[:, None] * na[None, :])
    self_sym = np.diag(corr).copy()
    for k in range(len(rest)):
        corr[k, k] = -1
    # a shape that is its own mirror (jawOpen, cheekPuff) has no partner
    corr[self_sym > 0.5] = -1
    corr[:, self_sym > 0.5] = -1
    for k in np.argsort(-corr.max(1)):
        j = int(np.argmax(corr[k]))
        if corr[k, j] >= min_corr and rest[k] not in out and rest[j] not in out and \
                int(np.argmax(corr[j])) == k:
            out[rest[k]] = rest[j]
            out[rest[j]] = rest[k]
    return out


def character_shapes(ch: Character, shapes: str = "auto") -> tuple[list[str], np.ndarray]:
    """The shapes to mix: ``"rig"``, ``"blendshapes"`` or ``"auto"`` (rig if any, else blendshapes).

    Returns:
        names and (K, V, 3) float32 offsets from the neutral.
    """
    if shapes not in ("auto", "rig", "blendshapes"):
        raise ValueError(f"shapes must be 'auto', 'rig' or 'blendshapes', got '{shapes}'")
    pick = ch.rig if (shapes == "rig" or (shapes == "auto" and ch.rig)) else ch.blendshapes
    if not pick:
        raise InputError(ch.source or ch.name, "has no rig shapes or blendshapes to sample an "
                                               "animation from; give it rig/<controller>.obj files "
                                               "or an animation.npz")
    names = list(pick)
    return names, np.stack([pick[n] - ch.neutral for n in names]).astype(np.float32)


def sample_weights(names: list[str], n_frames: int, seed: int = 0, partners: dict[int, int] | None = None,
                   emotion_fraction: float = 0.1, max_active: int = 4, symmetric_prob: float = 0.5,
                   jitter: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Controller weights of ``n_frames`` frames, (N, K) float32 in [0, 1], and their kinds."""
    rng = np.random.default_rng(seed)
    K = len(names)
    partners = partners or {}
    W = np.zeros((n_frames, K), np.float32)
    kinds = np.full(n_frames, "random", dtype=object)
    if n_frames == 0:
        return W, kinds.astype(str)
    kinds[0] = "neutral"
    index = {n: i for i, n in enumerate(names)}
    emotions = [(e, t) for e, t in EMOTIONS.items() if any(n in index for n in t)]
    n_emo = int(round(emotion_fraction * (n_frames - 1))) if emotions else 0
    rows = np.arange(1, n_frames)
    emo_rows, rand_rows = rows[:n_emo], rows[n_emo:]
    if n_emo:
        which = rng.integers(0, len(emotions), n_emo)
        intensity = rng.uniform(0.4, 1.0, n_emo).astype(np.float32)
        for e, (label, template) in enumerate(emotions):
            sel = emo_rows[which == e]
            for n, w in template.items():
                if n in index:
                    W[sel, index[n]] = w
            kinds[sel] = f"emotion:{label}"
        W[emo_rows] *= intensity[:, None]
        noise = rng.normal(0, jitter, (n_emo, K)).astype(np.float32)
        W[emo_rows] += np.where(W[emo_rows] > 0, noise, np.maximum(noise, 0) * 0.3)
    if len(rand_rows):
        n_active = rng.integers(1, max(1, max_active) + 1, len(rand_rows))
        scores = rng.random((len(rand_rows), K))
        ranks = np.argsort(np.argsort(scores, axis=1), axis=1)
        active = ranks < n_active[:, None]
        vals = rng.uniform(0.2, 1.0, (len(rand_rows), K)).astype(np.float32)
        Wr = np.where(active, vals, 0).astype(np.float32)
        if partners:
            # the partner of an active controller follows it, with a little jitter, part of the time
            pa = np.array([i for i in sorted(partners) if i < partners[i]], dtype=np.int64)
            pb = np.array([partners[i] for i in pa], dtype=np.int64)
            follow = rng.random((len(rand_rows), len(pa))) < symmetric_prob
            j = 1 + rng.normal(0, 0.05, (len(rand_rows), len(pa))).astype(np.float32)
            wa, wb = Wr[:, pa], Wr[:, pb]
            Wr[:, pb] = np.where(follow & (wa > 0), wa * j, wb)
            Wr[:, pa] = np.where(follow & (wa == 0) & (wb > 0), wb * j, wa)
        W[rand_rows] = Wr
    return np.clip(W, 0, 1).astype(np.float32), kinds.astype(str)


def smooth_weights(n_frames: int, n_controllers: int, bumps: int = 3, seed: int = 5) -> np.ndarray:
    """Controller weights of a smooth performance, (N, K) float64 in [0, 1]: each controller rises
    and falls ``bumps`` times (a Gaussian bump 10-40 frames wide at a random frame, peak 0.3-1), as
    keys on an animator's timeline do; where bumps meet, weights add (clipped to 1). Unlike
    :func:`sample_weights`' independent frames, neighbouring frames are alike, and a controller is
    seen alone only where its bumps meet no other's (``examples/smooth_performances.py``)."""
    rng = np.random.default_rng(seed)
    W, t = np.zeros((n_frames, n_controllers)), np.arange(n_frames)
    for k in range(n_controllers):
        for _ in range(bumps):
            c, w, a = rng.integers(0, n_frames), rng.integers(10, 40), rng.uniform(0.3, 1)
            W[:, k] += a * np.exp(-0.5 * ((t - c) / (w / 3)) ** 2)
    return np.clip(W, 0, 1)


def sample_rig(ch: Character, n_frames: int = 4800, seed: int = 0, shapes: str = "auto",
               emotion_fraction: float = 0.1, max_active: int = 4, symmetric_prob: float = 0.5,
               jitter: float = 0.15) -> RigDataset:
    """Sample ``n_frames`` frames of ``ch`` from its rig controllers or blendshapes.

    Args:
        ch: the character.
        n_frames: N, including the neutral frame 0.
        seed: the random seed (same seed, same frames).
        shapes: which shapes to mix, see :func:`character_shapes`.
        emotion_fraction: share of frames made from the six emotion templates (the seed has 480
            of 4,800).
        max_active: at most this many controllers in a random frame.
        symmetric_prob: chance that a left/right partner moves with an active controller.
        jitter: standard deviation of the noise on emotion weights.

    Returns:
        A :class:`RigDataset`.
    """
    names, D = character_shapes(ch, shapes)
    partners = find_mirror_partners(names, D, ch.neutral)
    W, kinds = sample_weights(names, n_frames, seed, partners, emotion_fraction, max_active,
                              symmetric_prob, jitter)
    frames = (ch.neutral.reshape(1, -1) + W @ D.reshape(len(names), -1)).reshape(n_frames, -1, 3)
    return RigDataset(names, W, frames.astype(np.float32), kinds)


def character_frames(ch: Character, n_frames: int = 4800, seed: int = 0, shapes: str = "auto",
                     emotion_fraction: float = 0.1, cap_animation: bool = False) -> np.ndarray:
    """A character's training frames: its own animation if it has one, else sampled from its rig.

    Args:
        ch: the character.
        n_frames, seed, shapes, emotion_fraction: passed to :func:`sample_rig` when sampling.
        cap_animation: an animation longer than ``n_frames`` gives ``n_frames`` evenly spaced
            frames of it (first and last included) instead of all.

    Returns:
        (N, V, 3) float32; frame 0 is the neutral when sampled.
    """
    if ch.animation is not None and len(ch.animation):
        if cap_animation and len(ch.animation) > n_frames:
            return np.asarray(ch.animation[animation_frame_ids(len(ch.animation), n_frames)], np.float32)
        return np.asarray(ch.animation, dtype=np.float32)
    return sample_rig(ch, n_frames, seed, shapes=shapes, emotion_fraction=emotion_fraction).frames


def animation_frame_ids(n_animation: int, n_frames: int) -> np.ndarray:
    """``n_frames`` evenly spaced ids of an animation of ``n_animation`` frames (all if fewer)."""
    if n_animation <= n_frames:
        return np.arange(n_animation)
    return np.unique(np.linspace(0, n_animation - 1, max(1, n_frames)).round().astype(np.int64))
