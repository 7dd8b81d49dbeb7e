"""Which way a head faces, and turning it to face +Z with Y up for the work.

Every stage after loading reads a head as facing +Z with Y up (glTF's convention, and how the
renders look at it): the character's left is +X. Files in the wild are not all so: a VRM 0.x
avatar faces -Z, an OBJ exported Z-up faces -Y, some face along X. A head whose landmarks say it
faces another way is turned by a whole number of quarter turns (a signed permutation of the axes,
exact in floating point, so turning back gives the very numbers read) for the work, and its
outputs are turned back: files are written in the head's own frame and vertex order.

A head without landmarks is turned by :func:`framework.landmarks.detect_landmarks_any_facing`,
which looks for its face in the :data:`FACINGS` in turn.
"""
from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["FACINGS", "turn_for", "facing_turn", "describe", "turn_points", "turn_shapes", "turn_character", "as_read"]


def turn_for(facing, up) -> np.ndarray:
    """The turn (3, 3) that takes a head facing ``facing`` with ``up`` up to facing +Z, Y up."""
    f, u = np.asarray(facing, np.float64), np.asarray(up, np.float64)
    return np.stack([np.cross(u, f), u, f])


#: the turns of the facings looked for: the usual one first, then the ones exporters write
#: (VRM 0.x faces -Z; a Z-up export faces -Y or +Y; a few face along X)
FACINGS = [turn_for(f, u) for f, u in [((0, 0, 1), (0, 1, 0)), ((0, 0, -1), (0, 1, 0)), ((0, -1, 0), (0, 0, 1)),
                                       ((0, 1, 0), (0, 0, 1)), ((1, 0, 0), (0, 1, 0)), ((-1, 0, 0), (0, 1, 0))]]


def _rotations() -> list[np.ndarray]:
    """The 24 quarter-turn rotations (signed permutation matrices with determinant +1)."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            R = np.zeros((3, 3))
            R[range(3), perm] = signs
            if np.linalg.det(R) > 0:
                out.append(R)
    return out


_ROTATIONS = _rotations()


def facing_turn(neutral: np.ndarray, landmarks) -> np.ndarray | None:
    """The quarter turn that brings the face of ``neutral`` nearest to facing +Z with Y up, from
    its landmarks' face frame (eyes and mouth); None where it already does or the frame is unknown."""
    from .parts import face_frame

    frame = face_frame(neutral, landmarks)
    if frame is None:
        return None
    # the turn R takes the frame's axes (rows: left, up, out of the face) to X, Y, Z: R ~ axes
    R = max(_ROTATIONS, key=lambda Q: float((Q * frame.axes).sum()))
    return None if np.array_equal(R, np.eye(3)) else R


def describe(R: np.ndarray) -> str:
    """How a head that ``R`` turns faced: 'faces -Z with Y up'."""
    def axis(v, plus="+"):
        k = int(np.argmax(np.abs(v)))
        return ("-" if v[k] < 0 else plus) + "XYZ"[k]

    return f"faces {axis(R.T[:, 2])} with {axis(R.T[:, 1], '')} up"


def turn_points(X: np.ndarray, R: np.ndarray | None) -> np.ndarray:
    """Points (..., 3) turned by the quarter turn ``R`` (exact: a permutation and signs)."""
    if R is None:
        return X
    perm = np.argmax(np.abs(R), 1)
    sign = R[np.arange(3), perm].astype(np.asarray(X).dtype)
    return np.asarray(X)[..., perm] * sign


def turn_shapes(shapes: dict[str, np.ndarray] | None, R: np.ndarray | None) -> dict[str, np.ndarray] | None:
    """name -> positions, each turned by ``R``."""
    if shapes is None or R is None:
        return shapes
    return {n: turn_points(x, R) for n, x in shapes.items()}


def _turn_matrix(M, R: np.ndarray) -> np.ndarray:
    R4 = np.eye(4)
    R4[:3, :3] = R
    return R4 @ np.asarray(M, np.float64)


def turn_character(ch, R: np.ndarray | None):
    """A copy of a :class:`framework.character.Character` with every position turned by ``R``:
    neutral, blendshapes, rig, animation, its other meshes (and their world transforms, so that
    an offset turned back lands in the file's mesh space as before); its ``turn`` says the turn
    from the positions read (``turn_character(ch, ch.turn.T)`` is the character as read)."""
    if R is None:
        return ch
    total = R @ (np.eye(3) if ch.turn is None else ch.turn)
    meshes = [dataclasses.replace(m, neutral=turn_points(m.neutral, R), blendshapes=turn_shapes(m.blendshapes, R),
                                  rig=turn_shapes(m.rig, R), matrix=_turn_matrix(m.matrix, R))
              for m in ch.meshes or []]
    file_mesh = dict(ch.file_mesh or {})
    if "matrix" in file_mesh:
        file_mesh["matrix"] = _turn_matrix(file_mesh["matrix"], R)
    return ch.replace(neutral=turn_points(ch.neutral, R), blendshapes=turn_shapes(ch.blendshapes, R),
                      rig=turn_shapes(ch.rig, R),
                      animation=None if ch.animation is None else turn_points(ch.animation, R),
                      meshes=meshes, file_mesh=file_mesh,
                      turn=None if np.array_equal(total, np.eye(3)) else total)


def as_read(ch):
    """The character as it was read (its positions turned back by ``ch.turn``)."""
    return turn_character(ch, None if ch.turn is None else ch.turn.T)
