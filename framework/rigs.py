"""Rigs like the ones real characters ship with, made from a character's ARKit shapes.

Characters in the wild do not carry ARKit in disguise: a VRChat avatar has the 15 Oculus
visemes and blinks, a VRoid model its ``Fcl_*`` expressions (whole-face emotions, vowels, eye
close both / left / right). Each controller mixes several ARKit motions, often on both sides, at
the artist's own size. The benchmark builds such rigs from a target's true ARKit shapes so that
a backend meets the real case while the truth stays known:

- :data:`RIG_RECIPES` says, per rig kind, which ARKit motions each controller mixes (a recipe
  an animator would follow: a vowel opens the jaw and shapes the lips, "Joy" closes the eyes,
  lifts the cheeks and smiles);
- :func:`style_shapes` gives a synthetic target a style of its own first (its jaw opens wider
  and its smile curls higher than the source's would on that face), so that a transfer that
  copies the source's motions misses it and the rig carries it;
- :func:`realistic_rig` jitters each recipe's weights (the artist's sizes) and returns the rig
  and the key (controller -> ARKit weights) that only the benchmark knows.
"""
from __future__ import annotations

import numpy as np

from .character import Character

_B = ("Left", "Right")


def _both(**w: float) -> dict[str, float]:
    """ARKit weights with ``name_`` keys meaning both sides (``mouthSmile_=0.5``)."""
    out: dict[str, float] = {}
    for k, v in w.items():
        if k.endswith("_"):
            for side in _B:
                out[k[:-1] + side] = v
        else:
            out[k] = v
    return out


#: VRChat: the 15 Oculus visemes as an animator builds them from jaw and lip motions, and blinks.
VRCHAT: dict[str, dict[str, float]] = {
    "vrc.v_sil": _both(mouthPress_=0.1, mouthClose=0.05),
    "vrc.v_pp": _both(mouthPress_=0.5, mouthRollLower=0.35, mouthRollUpper=0.3, mouthClose=0.2),
    "vrc.v_ff": _both(mouthRollLower=0.6, mouthUpperUp_=0.25, jawOpen=0.08),
    "vrc.v_th": _both(jawOpen=0.2, mouthLowerDown_=0.2, mouthFunnel=0.1),
    "vrc.v_dd": _both(jawOpen=0.25, mouthStretch_=0.2, mouthLowerDown_=0.15),
    "vrc.v_kk": _both(jawOpen=0.3, mouthStretch_=0.3, mouthUpperUp_=0.1),
    "vrc.v_ch": _both(mouthFunnel=0.45, mouthShrugUpper=0.3, jawOpen=0.18, mouthPucker=0.2),
    "vrc.v_ss": _both(mouthStretch_=0.4, mouthSmile_=0.2, jawOpen=0.1),
    "vrc.v_nn": _both(jawOpen=0.2, mouthClose=0.1, mouthUpperUp_=0.1),
    "vrc.v_rr": _both(mouthPucker=0.45, mouthFunnel=0.3, jawOpen=0.15),
    "vrc.v_aa": _both(jawOpen=0.65, mouthLowerDown_=0.3, mouthUpperUp_=0.1),
    "vrc.v_e": _both(jawOpen=0.35, mouthStretch_=0.4, mouthSmile_=0.15),
    "vrc.v_ih": _both(jawOpen=0.2, mouthSmile_=0.45, mouthStretch_=0.3),
    "vrc.v_oh": _both(jawOpen=0.45, mouthFunnel=0.6, mouthPucker=0.2),
    "vrc.v_ou": _both(mouthPucker=0.8, mouthFunnel=0.3, jawOpen=0.12),
    "Blink": _both(eyeBlink_=1.0),
    "Blink_Left_Eye": {"eyeBlinkLeft": 1.0},
    "Blink_Right_Eye": {"eyeBlinkRight": 1.0},
}

#: VRoid: whole-face emotions, brow / eye / mouth shapes per emotion, eye close, vowels, mouth size.
VROID: dict[str, dict[str, float]] = {
    "Fcl_ALL_Joy": _both(mouthSmile_=0.8, cheekSquint_=0.6, eyeBlink_=0.7, jawOpen=0.25, browOuterUp_=0.2),
    "Fcl_ALL_Angry": _both(browDown_=0.9, eyeSquint_=0.5, noseSneer_=0.3, mouthFrown_=0.5, mouthPress_=0.3),
    "Fcl_ALL_Sorrow": _both(browInnerUp=0.9, mouthFrown_=0.6, eyeBlink_=0.3, mouthShrugLower=0.3),
    "Fcl_ALL_Fun": _both(mouthSmile_=0.6, cheekSquint_=0.4, eyeSquint_=0.4, jawOpen=0.15, mouthDimple_=0.3),
    "Fcl_ALL_Surprised": _both(browInnerUp=0.8, browOuterUp_=0.8, eyeWide_=0.8, jawOpen=0.45, mouthFunnel=0.2),
    "Fcl_BRW_Angry": _both(browDown_=0.9),
    "Fcl_BRW_Fun": _both(browOuterUp_=0.45),
    "Fcl_BRW_Joy": _both(browInnerUp=0.3, browOuterUp_=0.4),
    "Fcl_BRW_Sorrow": _both(browInnerUp=0.9, browDown_=0.15),
    "Fcl_BRW_Surprised": _both(browInnerUp=0.7, browOuterUp_=0.8),
    "Fcl_EYE_Angry": _both(eyeSquint_=0.6, browDown_=0.2),
    "Fcl_EYE_Close": _both(eyeBlink_=1.0),
    "Fcl_EYE_Close_L": {"eyeBlinkLeft": 1.0},
    "Fcl_EYE_Close_R": {"eyeBlinkRight": 1.0},
    "Fcl_EYE_Fun": _both(eyeSquint_=0.6, cheekSquint_=0.3),
    "Fcl_EYE_Joy": _both(eyeBlink_=0.8, cheekSquint_=0.5),
    "Fcl_EYE_Joy_L": {"eyeBlinkLeft": 0.8, "cheekSquintLeft": 0.5},
    "Fcl_EYE_Joy_R": {"eyeBlinkRight": 0.8, "cheekSquintRight": 0.5},
    "Fcl_EYE_Sorrow": _both(eyeBlink_=0.3, browInnerUp=0.2),
    "Fcl_EYE_Surprised": _both(eyeWide_=0.9),
    "Fcl_EYE_Spread": _both(eyeWide_=0.5),
    "Fcl_MTH_A": _both(jawOpen=0.7, mouthLowerDown_=0.3),
    "Fcl_MTH_I": _both(jawOpen=0.2, mouthSmile_=0.3, mouthStretch_=0.5),
    "Fcl_MTH_U": _both(mouthPucker=0.8, mouthFunnel=0.3, jawOpen=0.15),
    "Fcl_MTH_E": _both(jawOpen=0.4, mouthStretch_=0.4, mouthUpperUp_=0.2),
    "Fcl_MTH_O": _both(jawOpen=0.45, mouthFunnel=0.7),
    "Fcl_MTH_Up": _both(mouthShrugUpper=0.5, mouthUpperUp_=0.3),
    "Fcl_MTH_Down": _both(mouthShrugLower=0.5, mouthLowerDown_=0.4),
    "Fcl_MTH_Small": _both(mouthPucker=0.6, mouthPress_=0.3),
    "Fcl_MTH_Large": _both(mouthStretch_=0.6, jawOpen=0.2, mouthLowerDown_=0.3),
    "Fcl_MTH_Angry": _both(mouthFrown_=0.6, mouthPress_=0.3),
    "Fcl_MTH_Fun": _both(mouthSmile_=0.5, jawOpen=0.2),
    "Fcl_MTH_Joy": _both(mouthSmile_=0.8, jawOpen=0.3),
    "Fcl_MTH_Sorrow": _both(mouthFrown_=0.7, mouthShrugLower=0.3),
}

#: MMD (MikuMikuDance): a PMX model's standard morphs by their Japanese names: eye morphs (blink,
#: smile-eyes, the happy wink and the plain wink per side, surprise, half-lidded), the vowels
#: and mouth shapes (a smirk on one side only), and brow-only morphs. A third rig kind that no
#: rule of any backend was chosen on (``examples/benchmark.py --rigs mmd``).
MMD: dict[str, dict[str, float]] = {
    "まばたき": _both(eyeBlink_=1.0),
    "笑い": _both(eyeBlink_=0.85, cheekSquint_=0.5, eyeSquint_=0.3),
    "ウィンク": {"eyeBlinkLeft": 0.85, "cheekSquintLeft": 0.5, "eyeSquintLeft": 0.3},
    "ウィンク右": {"eyeBlinkRight": 0.85, "cheekSquintRight": 0.5, "eyeSquintRight": 0.3},
    "ウィンク２": {"eyeBlinkLeft": 1.0},
    "ｳｨﾝｸ２右": {"eyeBlinkRight": 1.0},
    "はぅ": _both(eyeBlink_=1.0, eyeSquint_=0.6, browDown_=0.2),
    "なごみ": _both(eyeBlink_=0.6, browInnerUp=0.2, cheekSquint_=0.2),
    "びっくり": _both(eyeWide_=1.0),
    "じと目": _both(eyeBlink_=0.45, eyeSquint_=0.3),
    "キリッ": _both(eyeSquint_=0.5, browDown_=0.3),
    "あ": _both(jawOpen=0.6, mouthLowerDown_=0.3, mouthUpperUp_=0.1),
    "い": _both(mouthStretch_=0.5, mouthSmile_=0.3, jawOpen=0.1),
    "う": _both(mouthPucker=0.75, mouthFunnel=0.35, jawOpen=0.1),
    "え": _both(jawOpen=0.3, mouthStretch_=0.45, mouthUpperUp_=0.15),
    "お": _both(jawOpen=0.45, mouthFunnel=0.65, mouthPucker=0.15),
    "▲": _both(jawOpen=0.3, mouthFunnel=0.25, mouthUpperUp_=0.35),
    "∧": _both(mouthFrown_=0.6, mouthPress_=0.3, mouthShrugLower=0.35),
    "ω": _both(mouthPucker=0.35, mouthUpperUp_=0.2, mouthSmile_=0.3),
    "にやり": {"mouthSmileLeft": 0.75, "cheekSquintLeft": 0.3, "mouthDimpleLeft": 0.25},
    "にやり２": _both(mouthSmile_=0.6, mouthDimple_=0.2, jawOpen=0.1),
    "口角上げ": _both(mouthSmile_=0.6),
    "口角下げ": _both(mouthFrown_=0.7),
    "口横広げ": _both(mouthStretch_=0.6),
    "真面目": _both(browDown_=0.5, browInnerUp=0.15),
    "困る": _both(browInnerUp=0.9, browDown_=0.15),
    "にこり": _both(browOuterUp_=0.4, browInnerUp=0.25),
    "怒り": _both(browDown_=0.9, noseSneer_=0.25),
    "上": _both(browInnerUp=0.6, browOuterUp_=0.6),
    "下": _both(browDown_=0.6),
}

#: the default spread of a realistic rig's recipe weights (the artist's sizes): each weight x U(1 -/+ it)
JITTER = 0.2

#: rig kind -> controller -> ARKit weights
RIG_RECIPES: dict[str, dict[str, dict[str, float]]] = {"vrchat": VRCHAT, "vroid": VROID, "mmd": MMD}


def style_shapes(neutral: np.ndarray, shapes: dict[str, np.ndarray], seed: int = 0,
                 up: tuple[float, float, float] = (0.0, 1.0, 0.0)) -> dict[str, np.ndarray]:
    """A character's own style on its ARKit shapes: sizes of its own, a wider jaw, a higher smile.

    Each shape's motion d is scaled by a gain of its own (uniform 0.85-1.2; ``jawOpen`` 1.25:
    its "A" opens wider); smiles and dimples curl upwards (+0.4 |d| along ``up`` at every
    vertex), frowns droop (-0.3 |d|). Blinks keep their size: a closed lid is closed.

    Args:
        neutral: (V, 3).
        shapes: ARKit name -> (V, 3) absolute positions.
        seed: the style's seed.
        up: the head's up direction.

    Returns:
        name -> (V, 3) float32 styled absolute positions.
    """
    rng = np.random.default_rng(seed)
    u = np.asarray(up, np.float64) / np.linalg.norm(up)
    N = neutral.astype(np.float64)
    out = {}
    for n in sorted(shapes):
        d = shapes[n].astype(np.float64) - N
        gain = float(rng.uniform(0.85, 1.2))
        if n == "jawOpen":
            gain = 1.25
        if n.startswith("eyeBlink"):
            gain = 1.0
        d = gain * d
        mag = np.linalg.norm(d, axis=1, keepdims=True)
        if n.startswith(("mouthSmile", "mouthDimple")):
            d = d + 0.4 * mag * u
        elif n.startswith("mouthFrown"):
            d = d - 0.3 * mag * u
        out[n] = (N + d).astype(np.float32)
    return out


def realistic_rig(ch: Character, shapes: dict[str, np.ndarray], kind: str, seed: int = 0,
                  jitter: float = JITTER) -> tuple[Character, dict[str, dict[str, float]]]:
    """A rig of ``kind`` (a key of :data:`RIG_RECIPES`) made from ``shapes``.

    Every recipe weight is scaled by its own factor in [1 - jitter, 1 + jitter] (the artist's
    sizes); ARKit motions the character lacks are left out of a controller.

    Args:
        ch: the character (its neutral).
        shapes: its true ARKit shapes, name -> (V, 3) absolute.
        kind: "vrchat" or "vroid".
        seed: seed of the jitter.
        jitter: relative spread of the weights.

    Returns:
        A copy of ``ch`` with ``rig`` set and no blendshapes, and the key
        ``{controller: {arkitName: weight}}``.
    """
    if kind not in RIG_RECIPES:
        raise KeyError(f"unknown rig kind '{kind}'; known: {', '.join(RIG_RECIPES)}")
    rng = np.random.default_rng(seed)
    N = ch.neutral.astype(np.float64)
    rig, key = {}, {}
    for ctrl, recipe in RIG_RECIPES[kind].items():
        w = {n: float(v * rng.uniform(1 - jitter, 1 + jitter)) for n, v in recipe.items() if n in shapes}
        if not w:
            continue
        rig[ctrl] = (N + sum(v * (shapes[n].astype(np.float64) - N) for n, v in w.items())).astype(np.float32)
        key[ctrl] = w
    return ch.replace(blendshapes={}, rig=rig), key


__all__ = ["JITTER", "MMD", "RIG_RECIPES", "VRCHAT", "VROID", "style_shapes", "realistic_rig"]


#: VRoid's skin-fang controllers: a fang's bump under the upper lip, both sides, the left, the right
FANGS = ("Fcl_MTH_SkinFung", "Fcl_MTH_SkinFung_L", "Fcl_MTH_SkinFung_R")


def with_fangs(ch: Character, amount: float = 0.04, radius: float = 0.15) -> Character:
    """``ch`` with VRoid's three skin-fang controllers (:data:`FANGS`) added to its rig: each a
    smooth bump of ``amount`` of the mouth's width (outer corners, landmarks 48 and 54) forward
    of the upper lip between its landmarks 49-50 (right) or 52-53 (left), Gaussian of ``radius``
    of the width. A VRoid face carries them beside its expressions; they are no expression (no mix
    of ARKit shapes makes one), as a VRChat avatar's face-shape sliders are not.

    Raises:
        ValueError: ``ch`` has no landmarks.
    """
    if ch.landmarks is None or (np.asarray(ch.landmarks) < 0).any():
        raise ValueError(f"{ch.name}: fangs are placed from the 68 landmarks, and it has none (or not all)")
    N = ch.neutral.astype(np.float64)
    P = N[ch.landmarks]
    width = float(np.linalg.norm(P[54] - P[48]))
    forward = np.cross(P[45] - P[36], P[8] - P[27])
    forward /= np.linalg.norm(forward) * np.sign(forward @ (P[30] - N.mean(0)))
    bump = {}
    for side, (a, b) in (("L", (52, 53)), ("R", (49, 50))):
        d = np.linalg.norm(N - 0.5 * (P[a] + P[b]), axis=1) / (radius * width)
        bump[side] = amount * width * np.exp(-d ** 2)[:, None] * forward
    rig = dict(ch.rig)
    for name, off in zip(FANGS, (bump["L"] + bump["R"], bump["L"], bump["R"])):
        rig[name] = (N + off).astype(np.float32)
    return ch.replace(rig=rig)
