"""How far a face's expression moves: the reach that tells a broken frame or a controller out of scale.

No vertex of a face's expression moves farther than :data:`REACH` times the face's width unit
(:func:`face_unit`: the distance between its outer eye corners). The truths of every benchmark head
move at most 0.62 of it (jawOpen on the anime head; the artist head's 0.44), their rigs' largest
controllers 0.32-0.55 (a vowel "A"), a controller recovered from a performance 0.78.

Two things pass it, and neither is an expression:

- a rig controller made far too large (``rig_regions`` lets such a controller size no shape,
  ``plugins/backends/rig_regions.py``);
- a broken frame of a performance (``animation.npz``): a vertex cache's frame with every vertex at
  the origin, a vertex thrown far away. Every backend reads a frame's offsets as expression, and
  the recovery of a performance's controllers starts from its largest frame: on the anime head's
  VRoid performance (1200 frames, ``rig_regions`` 0.230 per shape) one frame at the origin gave
  0.286, one vertex of one frame thrown 100 head sizes away 0.296 (the frames under 2% of that
  spike were left out, and one "controller" was recovered). So :func:`for_run` leaves such frames
  out of the work (``glitches=keep`` keeps them), after the head's own motion is taken out (a
  turning head moves its back farther than an expression moves any vertex), when they are at most
  :data:`MOST` of the frames: where more frames reach that far they are not glitches but motion
  this tool does not read (a body that dances, another unit), and they are kept, and the run says
  so. The run says which frames it left out, and ``metrics.json`` ``glitches`` has them.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from . import landmarks as lm
from .errors import check_choice

__all__ = ["REACH", "MOST", "MODES", "face_unit", "mode", "reach_of", "for_run"]

#: no vertex of an expression moves farther than REACH face width units (:func:`face_unit`)
REACH = 1.5
#: frames beyond the reach are left out only while they are at most this share of a performance
MOST = 0.25
MODES = ("drop", "keep")


def face_unit(neutral: np.ndarray, landmarks: np.ndarray | None) -> float:
    """The face's width unit: the distance between its outer eye corners (landmarks 36 and 45 of
    the 68, vertex ids; -1 unknown), else half the mesh's width (x)."""
    V = np.asarray(neutral)
    if landmarks is not None:
        a, b = (int(landmarks[i]) for i in lm.EYE_CORNERS)
        if a >= 0 and b >= 0:
            return float(np.linalg.norm(V[a] - V[b]))
    return float(np.ptp(V[:, 0])) / 2


def mode(cfg: dict) -> str:
    """The run's ``glitches`` setting, checked: "drop" or "keep" (an :class:`InputError` else)."""
    return check_choice("glitches", cfg.get("glitches", "drop"), MODES)


def reach_of(neutral: np.ndarray, frames: np.ndarray, unit: float, chunk: int = 128) -> np.ndarray:
    """(F,) each frame's largest vertex motion from the neutral, in face width units ``unit``."""
    N = np.asarray(neutral, np.float64)
    out = [np.linalg.norm(np.asarray(frames[a:a + chunk], np.float64) - N, axis=2).max(1)
           for a in range(0, len(frames), chunk)]
    return np.concatenate(out) / max(unit, 1e-30) if out else np.zeros(0)


def for_run(cfg: dict, ch, say: Callable[[str], None] = print, side: str = "target"):
    """The character without its animation's frames beyond the reach (``glitches=drop``, where
    they are at most :data:`MOST` of the frames) and the report (None where every frame is within
    it): the frames left out (ids) or kept, and the farthest a vertex went, in face width units."""
    if mode(cfg) == "keep" or ch.animation is None or not len(ch.animation):
        return ch, None
    r = reach_of(ch.neutral, ch.animation, face_unit(ch.neutral, ch.landmarks))
    far = np.flatnonzero(r > REACH)
    if not len(far):
        return ch, None
    report = {"frames": int(len(r)), "beyond_reach": int(len(far)), "reach": REACH,
              "max_reach": float(r.max())}
    shown = ", ".join(str(int(i)) for i in far[:8]) + (", ..." if len(far) > 8 else "")
    if len(far) > MOST * len(r):
        report["left_out"] = []
        say(f"blendforge: {side} '{ch.name}': {len(far)} of its animation's {len(r)} frames move a vertex "
            f"farther than an expression does (up to {r.max():.1f} x the distance between the eye corners; "
            f"an expression: at most {REACH}): too many to be broken frames, so all are kept; is the "
            f"animation this mesh's face, in its units?")
        return ch, report
    report["left_out"] = [int(i) for i in far]
    say(f"blendforge: {side} '{ch.name}': {len(far)} of its animation's {len(r)} frames (frame {shown}) "
        f"{'moves' if len(far) == 1 else 'move'} a vertex up to {r.max():.1f} x the distance between the eye corners, farther than any expression "
        f"(at most {REACH}): broken frames, left out of the work (glitches=keep keeps them)")
    return ch.replace(animation=np.delete(ch.animation, far, axis=0)), report
