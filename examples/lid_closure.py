"""How far would each blink have to move to close the target's eye, by its lid landmarks and by its eye opening's rim, for the truth and a run?

    python examples/lid_closure.py --out OUT [--cases bench_cases] [--backend rig_regions] [--only CASE ...]

A blink closes the lid: that is a size no rig has to give. If a true blink brought the upper
lid onto the lower one, a run could size any blink without ground truth: the factor s that
brings its upper lid down onto its lower one (least squares over the lid's points). This prints,
per case and blink, that factor for the true blink and for the run's
(OUT/<case>/<backend>/blendshapes), measured two ways:

- **landmarks**: the lid points of the 68 (37/41 and 38/40 for one eye, 43/47 and 44/46 for the
  other; the eye the blink moves most);
- **rim**: where the target's mesh has a hole for the eye (``framework.landmarks.find_openings``),
  each point of the upper rim's middle (15-85% of the way between the corners) against the lower
  rim at the same place.

Beside each: the share of the lid's opening the best factor leaves open, and the factor the
truth wants of the run's blink (``cos / size`` from its metrics.json). A rule would need the
truth's factor near 1 on every head. A benchmark, not a test.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.io import load_character, read_obj  # noqa: E402
from framework.landmarks import find_openings  # noqa: E402

#: (upper, lower) lid landmarks of each eye in the 68-point scheme
EYES = (((37, 41), (38, 40)), ((43, 47), (44, 46)))


def closing_factor(gap: np.ndarray, motion: np.ndarray) -> tuple[float, float]:
    """(s, left open): s minimises |gap + s motion| (gap: upper minus lower points' places,
    motion: upper minus lower points' motions, both (P, 3)); left open is |gap + s motion| / |gap|."""
    g, d = np.ravel(gap), np.ravel(motion)
    s = float(-(g @ d) / max(float(d @ d), 1e-30))
    return s, float(np.linalg.norm(g + s * d) / max(np.linalg.norm(g), 1e-30))


def by_landmarks(N: np.ndarray, D: np.ndarray, lm: np.ndarray) -> tuple[float, float] | None:
    """The closing factor of the blink D at the lid landmarks of the eye it moves most."""
    eyes = [e for e in EYES if all(lm[a] >= 0 and lm[b] >= 0 for a, b in e)]
    if not eyes:
        return None
    eye = max(eyes, key=lambda e: float(np.mean([np.linalg.norm(D[lm[a]]) for a, _ in e])))
    up, lo = [lm[a] for a, _ in eye], [lm[b] for _, b in eye]
    return closing_factor(N[up] - N[lo], D[up] - D[lo])


def _at(N: np.ndarray, rim: np.ndarray, t: float, X: np.ndarray) -> np.ndarray:
    """X (per vertex) interpolated along ``rim`` at the place t (0-1) between its ends along X."""
    x = (N[rim, 0] - N[rim[0], 0]) / (N[rim[-1], 0] - N[rim[0], 0])
    o = np.argsort(x)
    x, r = x[o], rim[o]
    k = int(np.clip(np.searchsorted(x, t), 1, len(x) - 1))
    a = (t - x[k - 1]) / max(x[k] - x[k - 1], 1e-12)
    return (1 - a) * X[r[k - 1]] + a * X[r[k]]


def by_rim(N: np.ndarray, D: np.ndarray, openings: dict) -> tuple[float, float] | None:
    """The closing factor of the blink D at the rim of the eye opening it moves most."""
    eyes = [(up, lo) for name, (up, lo) in openings.items() if "eye" in name]
    if not eyes:
        return None
    up, lo = max(eyes, key=lambda e: float(np.linalg.norm(D[e[0]], axis=1).mean()))
    t = (N[up, 0] - N[up[0], 0]) / (N[up[-1], 0] - N[up[0], 0])
    keep = [(v, tv) for v, tv in zip(up, t) if 0.15 <= tv <= 0.85]
    if not keep:
        return None
    gap = np.array([N[v] - _at(N, lo, tv, N) for v, tv in keep])
    motion = np.array([D[v] - _at(N, lo, tv, D) for v, tv in keep])
    return closing_factor(gap, motion)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="the runs folder (OUT/<case>/<backend>)")
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--backend", default="rig_regions", help="the run folder's name under each case")
    ap.add_argument("--only", nargs="*", default=None)
    a = ap.parse_args(argv)
    fmt = lambda r: "-" if r is None else f"{r[0]:.2f} ({r[1]:.2f} open)"  # noqa: E731
    print("| case | blink | truth: landmarks | truth: rim | run: landmarks | run: rim | the truth wants the run's x |")
    print("|---|---|---|---|---|---|---|")
    for case in sorted(Path(a.cases).iterdir()):
        run = Path(a.out) / case.name / a.backend
        if (a.only and case.name not in a.only) or not (run / "metrics.json").exists():
            continue
        target = load_character(case / "target")
        N = target.neutral.astype(np.float64)
        lm = None if target.landmarks is None else np.asarray(target.landmarks)
        openings = find_openings(N, target.triangles, lm) if lm is not None else {}
        per = json.loads((run / "metrics.json").read_text()).get("per_shape", {})
        for blink in ("eyeBlinkLeft", "eyeBlinkRight"):
            if blink not in per or not (case / "truth" / f"{blink}.obj").exists():
                continue
            T = read_obj(case / "truth" / f"{blink}.obj", vertices_only=True).vertices - N
            P = read_obj(run / "blendshapes" / f"{blink}.obj", vertices_only=True).vertices - N
            cells = [by_landmarks(N, T, lm) if lm is not None else None, by_rim(N, T, openings),
                     by_landmarks(N, P, lm) if lm is not None else None, by_rim(N, P, openings)]
            want = per[blink]["cos"] / max(per[blink]["size"], 1e-12)
            print(f"| {case.name} | {blink} | " + " | ".join(fmt(c) for c in cells) + f" | {want:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
