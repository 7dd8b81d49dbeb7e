"""A performance that moves the head: the per-shape error with its head motion taken out and kept.

    python examples/head_motion.py [--case bench_cases/ict_anime_vroid] [--backends rig_regions blend]
                                   [--out head_motion_out]

From a benchmark case whose target has a rig (``rig/*.obj``), three targets with only an animation
(300 frames of its controllers, each rising and falling three times): ``still`` as made, ``turning``
(the head turning about its base, 5, 6 and 3 degrees about x, y and z, slow sines), ``swaying``
(shifted along x and y by up to 2% and 1% of its size). Each backend runs ``run.py`` on each, with
``head_motion=auto`` (the default: :mod:`framework.head_motion`) and, on the moving ones,
``head_motion=keep``; the table has the per-shape mean / global error / mean cosine against the
case's truth. Needs the case folder (``python examples/benchmark.py`` builds them). A benchmark,
not a test.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def performance(neutral: np.ndarray, rig: dict[str, np.ndarray], n: int = 300, seed: int = 5) -> np.ndarray:
    """n frames mixing the rig's controllers, each rising and falling three times
    (:func:`framework.dataset.smooth_weights`)."""
    from framework.dataset import smooth_weights

    D = np.stack([rig[k] - neutral for k in sorted(rig)]).astype(np.float64)
    return neutral[None] + np.einsum("fk,kvc->fvc", smooth_weights(n, len(D), 3, seed), D)


def turning(neutral: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """The frames turned about the head's base by 5, 6 and 3 degrees (x, y, z) in slow sines."""
    from scipy.spatial.transform import Rotation

    lo, hi = neutral.min(0), neutral.max(0)
    pivot = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    t = np.arange(len(frames))
    ang = np.stack([5 * np.sin(2 * np.pi * t / 97), 6 * np.sin(2 * np.pi * t / 131 + 1), 3 * np.sin(2 * np.pi * t / 71)], 1)
    R = Rotation.from_euler("xyz", ang, degrees=True).as_matrix()
    return np.einsum("fab,fvb->fva", R, frames - pivot) + pivot


def swaying(neutral: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """The frames shifted along x and y by up to 2% and 1% of the head's size."""
    d = float(np.linalg.norm(neutral.max(0) - neutral.min(0)))
    t = np.arange(len(frames))
    return frames + np.stack([0.02 * d * np.sin(2 * np.pi * t / 80), 0.01 * d * np.sin(2 * np.pi * t / 50), 0 * t], 1)[:, None]


def main(argv=None) -> int:
    from framework.benchmark import performance_args, run_scored, with_performance

    a, tgt = performance_args(__doc__, ["rig_regions", "blend"], "head_motion_out", argv)
    case, out = Path(a.case), Path(a.out)
    N = tgt.neutral.astype(np.float64)
    still = performance(N, {k: v.astype(np.float64) for k, v in tgt.rig.items()})
    variants = {"still": still, "turning": turning(N, still), "swaying": swaying(N, still)}
    print(f"| {case.name}, {len(still)} frames | " + " | ".join(
        f"{b}{'' if m == 'auto' else ', keep'}" for b in a.backends for m in ("auto", "keep")) + " |")
    print("|---|" + "---|" * (2 * len(a.backends)))
    for name, frames in variants.items():
        d = with_performance(case, out / name / "target", frames)
        cells = []
        for b in a.backends:
            for mode in ("auto", "keep"):
                if name == "still" and mode == "keep":
                    cells.append("-")
                    continue
                m, p = run_scored(case, d, out / name / f"{b}_{mode}", f"backend={b}", f"head_motion={mode}")
                if m is None:
                    cells.append("failed")
                    print(p.stderr[-1500:], file=sys.stderr)
                    continue
                s = m["summary"]["all"]
                cells.append(f"{s['rel_mean']:.3f} / {s['rel_global']:.3f} / {s['cos_mean']:.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
