"""An animation's head motion: the whole head's turn and shift in its frames, taken out for the work.

A performance given as frames of absolute positions (``animation.npz``: a vertex cache, a capture,
a game's recording) often carries the head's own motion: it nods, turns and sways while the face
moves. Every backend reads a frame's offsets from the neutral as expression, so a nod of a few
degrees reads as the whole head moving: the controllers recovered from such a performance, its
most different frames and the share of wrap and deformation transfer that explains them are then
made of head motion. Measured on the anime head's VRoid target (a 300-frame performance of its 34
controllers, ``rig_regions``, per-shape mean; deformation transfer 0.355): 0.327 as made, 0.762 with
the head turning up to 8 degrees (5, 6 and 3 about the three axes), 0.425 swaying by 2% of its size;
with the motion taken out, 0.327 both.

So a frame that moves the whole head (even its least-moving vertices move, :func:`for_run`) is
turned and shifted back onto the neutral by the rigid motion of its least-moving vertices (a
trimmed fit: the :data:`KEEP` share of the vertices whose residuals are smallest, refitted until
that set holds; the face's moving part, however big, is left out as long as that share of the head
moves rigidly), and the backend sees the expression alone. The run says so and ``metrics.json`` ``head_motion`` has, per side, the largest turn
(degrees) and shift (share of the neutral's bounding-box diagonal) taken out. ``head_motion=keep``
leaves the frames as they are; frames in which the head does not move are left as they are
always. A head that turns on a body still in the frame, where the body is much of the mesh (a
figure from head to toe), leaves that share still and its frames as they are: nothing here cuts
the head from the body.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .errors import check_choice

__all__ = ["MODES", "mode", "rigid_to", "head_motion", "for_run"]

MODES = ("auto", "keep")
#: a frame moves the head where the KEEP share of its vertices that move least move this share of
#: the neutral's bounding-box diagonal
MIN_MOTION = 1e-3
#: the share of a frame's vertices, those it moves least after the fit, that the fit is made on
KEEP = 0.3
#: the most vertices the gate and the fit look at (evenly spread over the vertex order)
SAMPLE = 6000


def mode(cfg: dict) -> str:
    """The run's ``head_motion`` setting, checked: "auto" or "keep" (an :class:`InputError` else)."""
    return check_choice("head_motion", cfg.get("head_motion", "auto"), MODES)


def _spread(n: int, sample: int = SAMPLE) -> np.ndarray:
    """Ids of at most ``sample`` of ``n`` vertices, evenly spread over the vertex order."""
    return np.linspace(0, n - 1, min(sample, n)).round().astype(int)


def rigid_to(X: np.ndarray, Y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the rotation R (F, 3, 3) and shift t (F, 3) minimising sum_v w_v |R X_v + t - Y_v|^2
    (Kabsch, weighted): X (F, S, 3) the frames' points, Y (S, 3) the neutral's, w (F, S) >= 0."""
    ws = w.sum(1, keepdims=True)
    cx = (w[..., None] * X).sum(1) / ws
    cy = (w @ Y) / ws
    H = np.einsum("fs,fsa,fsb->fab", w, X - cx[:, None], Y[None] - cy[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("fab,fbc->fac", U, Vt)))
    D = np.tile(np.eye(3), (len(X), 1, 1))
    D[:, 2, 2] = d
    R = np.einsum("fba,fbc,fdc->fad", Vt, D, U)                      # V D U^T
    return R, cy - np.einsum("fab,fb->fa", R, cx)


def head_motion(neutral: np.ndarray, frames: np.ndarray, keep: float = KEEP, rounds: int = 8,
                sample: int = SAMPLE, chunk: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion (R (F, 3, 3), t (F, 3)) that takes each frame's head back onto the neutral,
    fitted on the ``keep`` share of its vertices that move least after the fit (a trimmed fit,
    ``rounds`` times; on at most ``sample`` vertices, evenly spread over the vertex order)."""
    N = np.asarray(neutral, np.float64)
    idx = _spread(len(N), sample)
    Y = N[idx]
    n_keep = max(3, int(keep * len(idx)))
    Rs, ts = [], []
    for a in range(0, len(frames), chunk):
        X = np.asarray(frames[a:a + chunk], np.float64)[:, idx]
        w = np.ones(X.shape[:2])
        for _ in range(rounds):
            R, t = rigid_to(X, Y, w)
            r = np.linalg.norm(np.einsum("fab,fsb->fsa", R, X) + t[:, None] - Y, axis=2)
            w = np.zeros_like(w)
            np.put_along_axis(w, np.argpartition(r, n_keep - 1, axis=1)[:, :n_keep], 1.0, axis=1)
        Rs.append(R)
        ts.append(t)
    return np.concatenate(Rs), np.concatenate(ts)


def for_run(cfg: dict, ch, say: Callable[[str], None] = print, side: str = "target"):
    """The character with its animation's head motion taken out (``head_motion=auto``) and the
    report (None where nothing was taken out). A frame moves the head where even the :data:`KEEP`
    share of its vertices that move least move at least :data:`MIN_MOTION` of the neutral's diagonal
    (an expression leaves much of a head exactly still: at most 0.03% of it on the benchmark's
    performances, the artist head's included; a turn of 1 degree moves that share about 0.5%);
    only such frames are fitted and turned back."""
    if mode(cfg) == "keep" or ch.animation is None or not len(ch.animation):
        return ch, None
    N = np.asarray(ch.neutral, np.float64)
    diag = ch.diagonal or 1.0
    idx = _spread(len(N))
    still = np.concatenate([np.quantile(np.linalg.norm(ch.animation[a:a + 256, idx] - N[idx], axis=2), KEEP, axis=1)
                            for a in range(0, len(ch.animation), 256)]) / diag
    moving = np.flatnonzero(still >= MIN_MOTION)
    if not len(moving):
        return ch, None
    R, t = head_motion(N, ch.animation[moving])
    F = ch.animation.copy()
    for a in range(0, len(moving), 64):
        f = moving[a:a + 64]
        F[f] = np.einsum("fab,fvb->fva", R[a:a + 64], ch.animation[f].astype(np.float64)) + t[a:a + 64, None]
    # how far the motion taken out moved the head: its turn, and the farthest a (sampled) vertex went
    S = N[idx]
    went = np.linalg.norm(np.einsum("fba,vb->fva", R, S) - np.einsum("fba,fb->fa", R, t)[:, None] - S, axis=2)
    degrees = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    report = {"frames": int(len(F)), "frames_moved": int(len(moving)),
              "max_degrees": float(degrees.max()), "max_shift": float(went.max() / diag)}
    say(f"blendforge: {side} '{ch.name}': its animation moves the whole head in {len(moving)} of {len(F)} frames "
        f"(up to {report['max_degrees']:.1f} degrees, a vertex up to {report['max_shift']:.1%} of its size): that "
        f"motion is taken out of the frames for the work (head_motion=keep leaves it)")
    return ch.replace(animation=F), report
