"""Mirror-consistent shapes for a mirror-symmetric head.

Artists build a symmetric character's Left/Right shapes as mirror images of each other (sculpt
one, mirror it), and its middle shapes (jawOpen, mouthFunnel) symmetric. A transfer does not:
registration, landmarks and the rig's own fits err differently on the two sides, so the made
eyeBlinkLeft and eyeBlinkRight differ by more than a mirror. Where the target's skin is its own
mirror image (every vertex has a vertex at its mirrored place), each Left/Right pair is replaced
by the mean of the one and the other's mirror image (so each is exactly the other's mirror), and
a middle shape by the mean of itself and its mirror image. Shapes the target already has (the
artist's) are never changed; where it has one side of a pair only, the other side is that
shape's mirror image (what the artist would have made by mirroring it). The head faces +Z with Y up (:mod:`framework.orientation`): the
mirror is across x = x0.

Measured on the artist head (examples/benchmark.py, the MPFB hm08 cases): see README, *Symmetric
heads*.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arkit import MIRROR

__all__ = ["Mirror", "find_mirror", "symmetrize", "mode", "for_run", "annotate"]

#: a vertex has its mirror image when one lies within this share of the head's bounding-box diagonal
EXACT = 1e-4
#: the head is symmetric when at least this share of its vertices has its mirror image
MIN_SHARE = 0.98


@dataclass
class Mirror:
    """A head's mirror: ``partner[i]`` the vertex nearest vertex i's mirrored place (its mirror
    image where ``exact``), ``miss[i]`` how far from that place, over the bounding-box diagonal,
    ``x0`` the mid-plane, ``share`` the share of vertices that have their mirror image."""

    partner: np.ndarray
    exact: np.ndarray
    miss: np.ndarray
    x0: float
    share: float

    def image(self, delta: np.ndarray) -> np.ndarray:
        """Offsets (V, 3) mirrored: vertex i takes its partner's offset with x negated."""
        out = np.asarray(delta, np.float64)[self.partner].copy()
        out[:, 0] *= -1
        return out


def find_mirror(neutral: np.ndarray, exact: float = EXACT) -> Mirror:
    """The mirror of a neutral (V, 3) across the median x: each vertex's nearest vertex to its
    mirrored place, exact where within ``exact`` x the diagonal and the two are each other's."""
    from scipy.spatial import cKDTree

    V = np.asarray(neutral, np.float64)
    x0 = float(np.median(V[:, 0]))
    M = V.copy()
    M[:, 0] = 2 * x0 - M[:, 0]
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) or 1.0
    dist, idx = cKDTree(V).query(M)
    ok = (dist <= exact * diag) & (idx[idx] == np.arange(len(V)))
    return Mirror(partner=idx.astype(np.int64), exact=ok, miss=dist / diag, x0=x0, share=float(ok.mean()))


def symmetrize(shapes: dict[str, np.ndarray], neutral: np.ndarray, mirror: Mirror,
               keep=frozenset(), own=None) -> tuple[dict[str, np.ndarray], dict]:
    """Shapes (name -> (V, 3) positions) made mirror-consistent on the vertices that have their
    mirror image (the others keep their offsets): a Left/Right pair that are both in ``shapes``
    and neither in ``keep`` becomes the mean of each and the other's image; a middle shape (its
    own mirror name) the mean of itself and its image; a shape in ``own`` (those of ``keep`` that
    are the target's own as the artist made them; default all of ``keep``) whose partner is not
    in ``keep`` gives the partner: its mirror image (an artist who made eyeBlinkLeft would have
    mirrored it for eyeBlinkRight). Returns (shapes, report: the shapes changed:
    ``changed``, name -> how far it moved, relative to its motion; ``from_target``, partner ->
    the kept shape it is the image of)."""
    N = np.asarray(neutral, np.float64)
    ok = mirror.exact[:, None]
    out = dict(shapes)
    changed: dict[str, float] = {}

    def put(n, d):
        before = np.asarray(shapes[n], np.float64) - N
        d = np.where(ok, d, before)
        out[n] = (N + d).astype(np.float32)
        changed[n] = float(np.linalg.norm(d - before) / max(np.linalg.norm(before), 1e-30))

    own = set(keep) if own is None else set(own) & set(keep)
    from_target: dict[str, str] = {}
    for n in sorted(shapes):
        m = MIRROR.get(n)
        if m is None or m == n or m not in shapes or n not in own or m in keep:
            continue
        put(m, mirror.image(np.asarray(shapes[n], np.float64) - N))      # the artist's side, mirrored
        from_target[m] = n
    for n in shapes:
        m = MIRROR.get(n)
        if m is None or n in keep or m in keep or m not in shapes or n in changed:
            continue
        d = np.asarray(shapes[n], np.float64) - N
        if m == n:
            put(n, 0.5 * (d + mirror.image(d)))
            continue
        e = np.asarray(shapes[m], np.float64) - N
        mean = 0.5 * (d + mirror.image(e))
        put(n, mean)
        put(m, mirror.image(mean))
    mixed = [v for n, v in changed.items() if n not in from_target]
    return out, {"share": round(mirror.share, 4), "shapes": len(changed),
                 "change_mean": round(float(np.mean(mixed)), 4) if mixed else 0.0,
                 "changed": {n: round(v, 4) for n, v in changed.items()}, "from_target": from_target}


#: the values of the run's ``symmetry`` setting
MODES = ("auto", "off")


def mode(cfg: dict) -> str:
    """The run's ``symmetry`` setting, checked: "auto" or "off" (an :class:`InputError` else)."""
    from .errors import check_choice

    return check_choice("symmetry", cfg.get("symmetry", "auto"), MODES)


def for_run(cfg: dict, target, shapes: dict[str, np.ndarray], say=print) -> tuple[dict[str, np.ndarray], dict | None]:
    """The run's ``symmetry`` stage on the backend's skin shapes: ``auto`` (default) makes them
    mirror-consistent where the target's skin is mirror-symmetric (at least :data:`MIN_SHARE` of
    its vertices have their mirror image), and where the backend kept one of the target's own
    shapes whose partner the target lacks, the partner that shape's mirror image; ``off`` leaves
    them; ``say`` prints what it did. Returns (shapes, report or None)."""
    if mode(cfg) == "off":
        return shapes, None
    mirror = find_mirror(target.neutral)
    if mirror.share < MIN_SHARE:
        return shapes, {"symmetric": False, "share": round(mirror.share, 4)}
    given = target.blendshapes
    kept = {n for n in given if n in shapes and np.array_equal(shapes[n], given[n])}   # as the artist made it
    out, rep = symmetrize(shapes, target.neutral, mirror, keep=set(given), own=kept)
    own = rep["from_target"]
    said = (f"; {len(own)} the mirror images of its own shapes ({', '.join(f'{m} from {n}' for m, n in sorted(own.items())[:3])}"
            f"{', ...' if len(own) > 3 else ''})" if own else "")
    say(f"  the target is mirror-symmetric ({mirror.share:.1%} of its vertices have their mirror image): "
          f"{rep['shapes'] - len(own)} shapes made mirror-consistent, each Left/Right pair the mean of one and the other's "
          f"mirror image (mean change {rep['change_mean']:.1%}){said}; symmetry=off leaves them")
    return out, {"symmetric": True, **rep}


def annotate(sources: dict[str, str], report: dict) -> dict[str, str]:
    """A backend's per-shape sources, each shape the stage changed saying so ("...; then
    mirror-consistent with eyeBlinkRight")."""
    changed = report.get("changed", {}) if report.get("symmetric") else {}
    own = report.get("from_target", {}) if report.get("symmetric") else {}

    def note(n, s):
        if n in own:
            return f"the mirror image of the target's own {own[n]}"
        if n in changed:
            return s + "; then mirror-consistent with " + (MIRROR[n] if MIRROR[n] != n else "its own mirror image")
        return s
    return {n: note(n, s) for n, s in sources.items()}
