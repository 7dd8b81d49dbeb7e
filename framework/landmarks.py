"""The 68-point multi-PIE landmark scheme that ``landmarks.json`` uses: its groups and subsets."""
from __future__ import annotations

SCHEME = "multipie68"
N_LANDMARKS = 68

JAW = list(range(0, 17))
BROWS = list(range(17, 27))
NOSE = list(range(27, 36))
EYE_RIGHT = list(range(36, 42))   # the subject's right eye (image left)
EYE_LEFT = list(range(42, 48))
MOUTH = list(range(48, 68))
CHIN = [6, 7, 8, 9, 10]
#: the seed's 49 inner landmarks: without the jaw contour and the two inner mouth corners
INNER_49 = [i for i in range(N_LANDMARKS) if i >= 17 and i not in (60, 64)]
#: landmarks that expressions barely move (nose bridge and tip, eye corners): head pose comes from them
STABLE = [27, 28, 29, 30, 31, 35, 36, 39, 42, 45]
#: named subsets a user can pick (``landmarks=inner49``)
SUBSETS = {"all": list(range(N_LANDMARKS)), "inner49": INNER_49}


def subset(spec) -> list[int]:
    """Landmark indices of a named subset ("all", "inner49") or an explicit list of 0-based ids."""
    if isinstance(spec, str):
        if spec not in SUBSETS:
            raise ValueError(f"unknown landmark set '{spec}'; known: {', '.join(SUBSETS)} or a list of 0-based ids")
        return SUBSETS[spec]
    ids = [int(i) for i in spec]
    if any(i < 0 or i >= N_LANDMARKS for i in ids):
        raise ValueError(f"landmark ids must lie in 0..{N_LANDMARKS - 1}, got {ids}")
    return ids
