"""ARKit blendshape names: the 52, their mirror pairs, the seed's subsets, alias normalisation.

This module is the one place that knows how ARKit spells things. Everything that reads a name
from a file (OBJ file names, glTF target names, Live Link Face CSV headers, ICT FaceKit names)
goes through :func:`normalize_name`.
"""
from __future__ import annotations

import re
import warnings

from .errors import InputError

#: The 52 ARKit ``ARFaceAnchor.BlendShapeLocation`` names, in Apple's documentation order.
ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)
ARKIT_SET = frozenset(ARKIT_NAMES)


def mirror_name(name: str) -> str:
    """The other side's name (eyeBlinkLeft <-> eyeBlinkRight, any name ending in Left / Right),
    else the name itself."""
    for a, b in (("Left", "Right"), ("Right", "Left")):
        if name.endswith(a):
            return name[: -len(a)] + b
    return name


#: name -> its left/right mirror (names without a side map to themselves).
MIRROR: dict[str, str] = {n: mirror_name(n) for n in ARKIT_NAMES}


def capitalized(name: str) -> str:
    """An ARKit name with its first letter upper case (``EyeBlinkLeft``): Apple's
    ``ARFaceAnchor.BlendShapeLocation`` spelling, as Live Link Face's CSV columns and VRM "perfect
    sync" expressions (VMagicMirror, VSeeFace, vear) name the shapes."""
    return name[:1].upper() + name[1:]


#: the (left, right) pairs, 20 of them (jawLeft/jawRight and mouthLeft/mouthRight included).
MIRROR_PAIRS: tuple[tuple[str, str], ...] = tuple(
    (n, MIRROR[n]) for n in ARKIT_NAMES if n.endswith("Left") and MIRROR[n] != n
)

#: The 20 shapes scored in our reading of the seed paper's quantitative evaluation (its text lists
#: shapes over the eyes, brows, jaw and mouth; the exact list is not reproduced in our sources, so
#: this is the set we hold ourselves to: every region, both sides where ARKit has sides).
SEED_EVAL_20: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeBlinkRight", "eyeWideLeft", "eyeSquintLeft",
    "browDownLeft", "browInnerUp", "browOuterUpLeft",
    "jawOpen", "jawLeft", "jawForward",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthPucker", "mouthFunnel",
    "mouthLeft", "mouthStretchLeft", "mouthRollLower", "mouthUpperUpLeft",
    "noseSneerLeft",
)
#: The 7 shapes of the seed's qualitative figure (our reading), the columns of ``grid.png``.
SEED_FIGURE_7: tuple[str, ...] = (
    "eyeBlinkLeft", "browInnerUp", "jawOpen", "mouthSmileLeft", "mouthPucker", "mouthFunnel",
    "noseSneerLeft",
)

#: Names that some tools split into sides although ARKit has a single shape: the sides are summed.
SPLIT_TO_SINGLE: dict[str, str] = {
    "browInnerUpLeft": "browInnerUp", "browInnerUpRight": "browInnerUp",
    "cheekPuffLeft": "cheekPuff", "cheekPuffRight": "cheekPuff",
}

_LOWER = {n.lower(): n for n in ARKIT_NAMES}
_LOWER.update({k.lower(): k for k in SPLIT_TO_SINGLE})


#: a side after a dot (Blender's ``.L`` / ``.R``)
_SIDES = frozenset({"l", "r", "left", "right"})
#: Character Creator numbers its ARKit morphs: A01_Brow_Inner_Up ... A14_Eye_Blink_Left ... A52_Tongue_Out
_CC_NUMBER = re.compile(r"^A\d\d_")


def _local_name(raw: str) -> str:
    """A raw name without its namespace (Maya's ``blendShape2.eyeBlink_L``, ``mesh|name``,
    ``ns:name``, VRChat's ``vrc.blink_left``), but with a side after a dot, Blender's
    (``eyeBlink.L`` -> ``eyeBlink_L``)."""
    parts = re.split(r"[|:]", raw.strip())[-1].split(".")
    return parts[-2] + "_" + parts[-1] if len(parts) > 1 and parts[-1].lower() in _SIDES else parts[-1]


def _canonical_key(raw: str) -> str:
    """Lower-case key of a raw name with prefixes, separators and side suffixes unified."""
    s = _local_name(re.sub(r"\.(obj|ply|glb|gltf)$", "", raw.strip(), flags=re.I))
    s = _CC_NUMBER.sub("", s)         # Character Creator's A14_Eye_Blink_Left
    # side suffixes: _L, _R, .L, _l, Left, _left ...
    m = re.match(r"^(.*?)[_\-\s]?(l|r|left|right)$", s, flags=re.I)
    side = ""
    if m and m.group(1):
        base, tag = m.group(1), m.group(2).lower()
        # only accept a bare 'l'/'r' after a separator (eyeBlink_L) or as a capital closing a
        # camelCase word (eyeBlinkL, cheekSquintR), not a word's own last letter ('mouthRollUpper')
        sep_used = len(base) + len(tag) < len(s)
        camel = m.group(2) in ("L", "R") and base[-1].islower()
        if tag in ("left", "right") or sep_used or camel:
            side = "left" if tag.startswith("l") else "right"
            s = base
    key = re.sub(r"[_\-\s]", "", s).lower() + side
    return key


def _spellings(name: str) -> set[str]:
    """An ARKit name as Apple writes it and capitalised, its side written out or as a capital:
    ``eyeBlinkLeft``, ``EyeBlinkLeft``, ``eyeBlinkL``, ``EyeBlinkL``."""
    short = re.sub(r"(L)eft$|(R)ight$", r"\1\2", name)
    return {s for w in (name, short) for s in (w, capitalized(w))}


#: every exact spelling of each ARKit name, for :func:`_after_prefix`
_EXACT = {s: n for n in ARKIT_NAMES for s in _spellings(n)}
#: the same, lower case: a prefix holding one of them names a shape itself
_EXACT_LOWER = {s.lower() for s in _EXACT}
#: a name's last word after a separator, and what comes before it
_LAST_WORD = re.compile(r"^(?P<prefix>.*[_\-\s])(?P<tail>[A-Za-z]+)$")
#: words of a prefix that make the shape after it another motion than ARKit's, not an exporter's
#: namespace: its size (``Half_jawOpen``, ``Big_mouthSmileLeft``, ``50_jawOpen``), a corrective or an
#: inverse of it (``Fix_jawOpen``, ``Anti_eyeBlinkLeft``): such a name is a rig controller
_MODIFIER_WORDS = frozenset({
    "half", "quarter", "third", "slight", "slightly", "little", "small", "big", "large", "wide", "narrow",
    "strong", "weak", "soft", "hard", "extreme", "super", "extra", "over", "under", "more",
    "less", "partial", "inbetween", "between", "double", "fix", "fixed", "corr",
    "corrective", "correction", "combo", "anti", "inv", "inverse", "inverted", "neg", "negative",
    "reverse", "no", "not"})


def _after_prefix(raw: str) -> str | None:
    """The ARKit name that ``raw`` spells exactly, as Apple writes it or capitalised, its side
    written out or as a capital, after a prefix of its own and a separator (``ARKit_eyeBlinkLeft``,
    ``facs_bs_jawOpen``, ``BS_EyeBlinkLeft``, ``CTRL_expressions_eyeBlinkL``); None where the
    prefix names an ARKit shape too (``jawOpen_mouthClose``, ``eyeBlinkL_eyeSquintL``: correctives
    of two shapes), where a word of the prefix changes the motion (``Half_jawOpen``, ``Fix_jawOpen``,
    ``50_jawOpen``: see :data:`_MODIFIER_WORDS`), or there is no such ending."""
    m = _LAST_WORD.match(_local_name(raw))
    if m is None or m["tail"] not in _EXACT:
        return None
    before = re.sub(r"[_\-\s]", "", m["prefix"]).lower()
    if any(k in before for k in _EXACT_LOWER):
        return None
    words = re.sub(r"([a-z])([A-Z])", r"\1 \2", m["prefix"]).lower().replace("_", " ").replace("-", " ").split()
    if any(w in _MODIFIER_WORDS or w.isdigit() for w in words):
        return None
    return _EXACT[m["tail"]]


def _prefixed(raw: str) -> bool:
    """Whether ``raw`` is an ARKit name only by :func:`_after_prefix`."""
    return _LOWER.get(_canonical_key(raw)) is None and _after_prefix(raw) is not None


def normalize_name(raw: str) -> str | None:
    """Map an alias to its ARKit name, or None when it is not an ARKit shape.

    Accepts ``eyeBlinkLeft``, ``eyeBlink_L``, ``EyeBlinkLeft`` (Live Link Face CSV),
    ``eye_blink_left``, ``blendShape2.eyeBlink_L``, ``eyeBlinkL`` (a capital side closing a
    camelCase word; not ``smileL``, which is no ARKit name), and an exact ARKit name after a prefix and a
    separator (``ARKit_eyeBlinkLeft``, ``facs_bs_EyeBlinkLeft``; not ``jawOpen_mouthClose``). ICT
    FaceKit's split shapes map to their sided spelling (``browInnerUp_L`` -> ``browInnerUpLeft``);
    :func:`merge_split` sums them.

    Args:
        raw: a name as found in a file.

    Returns:
        The ARKit name (one of :data:`ARKIT_NAMES` or a key of :data:`SPLIT_TO_SINGLE`), or None.
    """
    key = _canonical_key(raw)
    return _LOWER.get(key) or _after_prefix(raw)


def merge_split(shapes: dict[str, "object"]) -> dict[str, "object"]:
    """Sum split shapes (``browInnerUpLeft`` + ``browInnerUpRight``) into ARKit's single shape.

    Args:
        shapes: ARKit-normalised name -> array (offsets from the neutral, or anything summable).

    Returns:
        A new dict with only ARKit names.
    """
    out: dict[str, object] = {}
    for name, value in shapes.items():
        target = SPLIT_TO_SINGLE.get(name, name)
        if target in out and name in SPLIT_TO_SINGLE:
            out[target] = out[target] + value
        else:
            out[target] = value
    return out


def sort_arkit(names) -> list[str]:
    """ARKit names in ARKit's order (unknown names last, alphabetically)."""
    order = {n: i for i, n in enumerate(ARKIT_NAMES)}
    return sorted(names, key=lambda n: (order.get(n, len(order)), n))


def _cc_numbered(raw: str) -> bool:
    """Whether ``raw`` is an ARKit name as Character Creator numbers it (A14_Eye_Blink_Left)."""
    return bool(_CC_NUMBER.match(_local_name(raw)))


def normalize_names(raw_names, where: str = "") -> dict[str, str]:
    """Normalise a list of raw names; warn about the ones that are not ARKit.

    Args:
        raw_names: names as found in files.
        where: where they came from, for the warning.

    Returns:
        raw name -> ARKit name, for the names that are ARKit shapes (or split halves).

    Raises:
        InputError (a ValueError): two raw names mean the same shape (``JawOpen`` and ``jawOpen``),
        but for Character Creator's numbered ARKit morph beside one of its own that a loose alias
        reads the same (``A14_Eye_Blink_Left`` and ``Eye_Blink_L``): the numbered one is the shape,
        the other a rig controller.
    """
    out: dict[str, str] = {}
    seen: dict[str, str] = {}
    unknown, shadowed = [], []
    for raw in raw_names:
        n = normalize_name(raw)
        if n is None:
            unknown.append(raw)
            continue
        if n in seen:
            old = seen[n]
            prefixed = [_prefixed(x) for x in (old, raw)]
            numbered = [_cc_numbered(x) for x in (old, raw)]
            if prefixed[0] != prefixed[1]:          # ARKit_jawOpen beside jawOpen: the latter is the shape
                keep_old = prefixed[1]
            elif numbered[0] != numbered[1] and n not in (_local_name(old), _local_name(raw)):
                keep_old = numbered[0]              # CC4's A14_Eye_Blink_Left beside its own Eye_Blink_L
            else:
                raise InputError(where, f"blendshapes '{old}' and '{raw}' both mean '{n}'; keep one of them")
            if keep_old:
                shadowed.append(f"{raw} ({old} is {n})")
                continue
            del out[old]
            shadowed.append(f"{old} ({raw} is {n})")
        seen[n] = raw
        out[raw] = n
    read = [f"{raw} as {n}" for raw, n in out.items() if _prefixed(raw)]
    if read:
        warnings.warn(f"{where}: {len(read)} names are read as ARKit shapes after a prefix of their own: "
                      f"{', '.join(read[:4])}{' ...' if len(read) > 4 else ''}", stacklevel=2)
    if shadowed:
        warnings.warn(f"{where}: {len(shadowed)} names spell an ARKit shape that another name spells more exactly "
                      f"and are kept as rig controllers: {', '.join(shadowed[:4])}{' ...' if len(shadowed) > 4 else ''}",
                      stacklevel=2)
    if unknown:
        warnings.warn(f"{where}: {len(unknown)} names are not ARKit blendshapes and are kept as rig "
                      f"controllers: {', '.join(unknown[:8])}{' ...' if len(unknown) > 8 else ''}",
                      stacklevel=2)
    return out


#: words a blink controller's name is made of (VRM's Blink / Blink_L, VRoid's Fcl_EYE_Close_R,
#: VRChat's Blink_Left_Eye, eyes_closed ...): a name with any other word (Fcl_EYE_Joy,
#: Blink_Happy, Close_Mouth) is not a plain blink
_BLINK_WORDS = frozenset({"blink", "eye", "eyes", "close", "closed", "fcl", "both", "l", "r", "left", "right"})
#: MMD's standard morphs (after NFKC, so half-width ｳｨﾝｸ２右 is ウィンク2右): まばたき ("blink") closes
#: both eyes, ウィンク２ ("wink 2") the left one as まばたき does, ウィンク２右 the right one (the body's
#: own sides; some models swap them, and the named-blink test of the motion then refuses the wink).
#: ウィンク / ウィンク右 are the smiling winks, one eye of 笑い ("laugh": the lid closes in an arc and
#: the cheek rises), not a plain close: converters to VRM take ウィンク２ as blinkLeft
_BLINK_NAMES = {"まばたき": "both", "ウィンク2": "Left", "ウィンク2右": "Right"}


def _words(raw: str) -> list[str]:
    """Lower-case words of a name: split at separators, camelCase and digits (``Fcl_EYE_Close_L``
    -> fcl, eye, close, l; ``blinkLeft`` -> blink, left). A namespace before a dot is dropped
    (``vrc.blink_left``), but not a side after it (Blender's ``Blink.L``: blink, l); so are Daz's
    control prefix (``eCTRLEyesClosedL``: eyes, closed, l) and the material VRoid Studio's exports put
    before its morphs (``Face.M_F00_000_00_Fcl_EYE_Close_L``: fcl, eye, close, l)."""
    s = re.sub(r"^[ep]?CTRL_?", "", _local_name(raw))
    s = re.sub(r"^.*?_(?=Fcl_)", "", s, flags=re.I)
    s = re.sub(r"([a-z])([A-Z])", r"\1 \2", s)
    s = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1 \2", s)
    return [w.lower() for w in re.split(r"[^A-Za-z]+", s) if w]


def blink_controller(raw: str) -> str | None:
    """Which eyes a rig controller of this name closes, by the naming conventions of the rigs
    characters ship with: "both", "Left", "Right" (the character's own side), or None when the
    name is not a plain blink (an emotion that also closes the eyes is not one).

    ``Blink``, ``Fcl_EYE_Close``, ``EyeClose``, ``eyes_closed``, ``まばたき`` -> both;
    ``Blink_L``, ``blinkLeft``, ``Fcl_EYE_Close_L``, ``Blink_Left_Eye``, MMD's ``ウィンク２`` -> Left;
    ``Wink_R``, ``ｳｨﾝｸ２右`` -> Right (a wink names its side, or it is not taken); MMD's smiling
    ``ウィンク`` (one eye of 笑い) -> None.
    """
    import unicodedata

    known = _BLINK_NAMES.get(unicodedata.normalize("NFKC", raw).strip())
    if known:
        return known
    w = _words(raw)
    wink = "wink" in w
    w = [x for x in w if x != "wink"]
    if not w and not wink or any(x not in _BLINK_WORDS for x in w):
        return None
    closes = wink or "blink" in w or ("close" in w or "closed" in w) and ("eye" in w or "eyes" in w)
    if not closes:
        return None
    left, right = bool({"l", "left"} & set(w)), bool({"r", "right"} & set(w))
    if left != right:
        return "Left" if left else "Right"
    return None if wink or left else "both"
