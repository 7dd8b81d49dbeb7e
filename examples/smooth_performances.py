"""Performances as animators make them: the per-shape error when the target's animation is smooth.

    python examples/smooth_performances.py [--case bench_cases/ict_anime_vroid]
                                           [--backends rig_regions] [--out smooth_out]

The benchmark's animation-only cases (``<case>_anim``) are :func:`framework.dataset.sample_rig`'s
frames: each drawn on its own (one to four controllers at random weights, some emotions), so many
frames show a controller alone. An animation made on a timeline is smooth: a controller rises and
falls over some frames while others do (:func:`framework.dataset.smooth_weights`), neighbouring
frames are alike, and a controller is seen alone only where its rise meets no other's. From a
benchmark case whose target has a rig (``rig/*.obj``), this writes targets with only an animation
of that rig, independent frames (300, 1200) and smooth ones (300 frames with each controller
rising once or three times, 1200 frames with three or twelve times), runs each backend with
``run.py`` and prints per performance: its frames, the mean number of controllers at weight 0.1
or more in a frame, how many controllers some frame shows alone (others below 0.02), what
``rig_regions`` made its rig of (``rig/kind``, ``rig/atoms``: the controllers recovered from the
frames, or the most different frames when no hundred explain the rest) and the per-shape mean /
global error / mean cosine against the case's truth. Needs the case folder (``python
examples/benchmark.py`` builds them). A benchmark, not a test.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def weights(kind: str, n: int, target, names: list[str]) -> np.ndarray:
    """(n, K) weights of the controllers ``names``: ``independent`` frames as the benchmark draws
    them (:func:`framework.dataset.sample_rig`), or ``smooth<b>``, each controller rising and
    falling b times (:func:`framework.dataset.smooth_weights`)."""
    from framework.dataset import sample_rig, smooth_weights

    if kind == "independent":
        ds = sample_rig(target, n, seed=7, shapes="rig")
        return ds.weights[:, [list(ds.names).index(k) for k in names]].astype(np.float64)
    return smooth_weights(n, len(names), bumps=int(kind[len("smooth"):]), seed=5)


def seen_alone(W: np.ndarray, on: float = 0.1, off: float = 0.02) -> int:
    """How many controllers some frame shows at ``on`` or more with every other below ``off``."""
    count = 0
    for k in range(W.shape[1]):
        rest = np.delete(W, k, axis=1).max(1, initial=0.0)
        count += bool(np.any((W[:, k] >= on) & (rest < off)))
    return count


def main(argv=None) -> int:
    from framework.benchmark import performance_args, run_scored, with_performance

    a, tgt = performance_args(__doc__, ["rig_regions"], "smooth_out", argv)
    case, out = Path(a.case), Path(a.out)
    N = tgt.neutral.astype(np.float64)
    names = sorted(tgt.rig)
    D = np.stack([tgt.rig[k].astype(np.float64) - N for k in names])
    plan = [("independent", 300), ("independent", 1200), ("smooth1", 300), ("smooth3", 300),
            ("smooth3", 1200), ("smooth12", 1200)]
    print(f"| {case.name} ({len(names)} controllers) | frames | active | seen alone | " + " | ".join(
        f"{b}: rig made of; per shape / global / cosine" for b in a.backends) + " |")
    print("|---|---|---|---|" + "---|" * len(a.backends))
    for kind, n in plan:
        W = weights(kind, n, tgt, names)
        label = f"{kind}_{n}"
        d = with_performance(case, out / label / "target", N[None] + np.einsum("fk,kvc->fvc", W, D))
        cells = []
        for b in a.backends:
            m, p = run_scored(case, d, out / label / b, f"backend={b}")
            if m is None:
                cells.append("failed")
                print(p.stderr[-1500:], file=sys.stderr)
                continue
            s, rep = m["summary"]["all"], m.get("report") or {}
            made = f"{rep['rig/atoms']} {rep['rig/kind']}; " if "rig/atoms" in rep else ""
            cells.append(f"{made}{s['rel_mean']:.3f} / {s['rel_global']:.3f} / {s['cos_mean']:.3f}")
        print(f"| {kind} | {n} | {(W >= 0.1).sum(1).mean():.1f} | {seen_alone(W)} of {len(names)} | "
              + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
