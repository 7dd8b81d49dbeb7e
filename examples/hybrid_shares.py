"""How well ``hybrid``'s evidence picks the wrap share: per case and share, the truth's error beside
the share of the target's rig that the mixed shapes explain.

    python examples/hybrid_shares.py [--cases bench_cases] [--only ict_anime_vroid mpfb_hm08_vroid ...]
                                     [--shares 0 0.25 0.5 0.75 1]

For each case (built by ``examples/benchmark.py``): wrap and deformation transfer once, then for
each share s the shapes s * wrap + (1 - s) * deformation transfer scored against the truth
(per-shape mean / global) and the mean share of the target's rig shapes (or most different
frames) their non-negative mixes explain, which is all the backend sees. A line per case says
which share the evidence picks, which the truth would, and what the difference costs.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.evaluation import evaluate  # noqa: E402
from framework.io import load_character, load_shapes  # noqa: E402
from framework.registry import create, load_plugins  # noqa: E402
from plugins.backends.rig_regions import rig_atoms  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--only", nargs="*", default=None, help="case names (default: every case)")
    ap.add_argument("--shares", nargs="+", type=float, default=[0.0, 0.25, 0.5, 0.75, 1.0])
    args = ap.parse_args()
    load_plugins()
    root = Path(args.cases)
    cases = sorted(p for p in root.iterdir() if (p / "truth").is_dir()) if root.is_dir() else []
    if args.only:
        cases = [c for c in cases if c.name in args.only]
    if not cases:
        sys.exit(f"no cases under {root} (build them with examples/benchmark.py)")
    hyb = create("backend", "hybrid", shares=args.shares)
    print("| case | share | per-shape mean / global (truth) | rig explained (evidence) |\n|---|---|---|---|")
    picks = []
    for case in cases:
        src, tgt = load_character(case / "source"), load_character(case / "target")
        truth = load_shapes(case / "truth", tgt)
        hyb.report_ = {}
        names, Dwrap, Ddt = hyb.members(src, tgt)
        N0 = tgt.neutral.astype(np.float64)
        _, atoms, _ = rig_atoms(tgt, hyb.max_frames, hyb.seed)
        scores = hyb.evidence(Dwrap, Ddt, atoms) if len(atoms) else {}
        rows = []
        for s in hyb.shares:
            D = s * Dwrap + (1 - s) * Ddt
            m = evaluate({n: N0 + D[k] for k, n in enumerate(names)}, truth, tgt)["summary"]["all"]
            ex = scores.get(s, float("nan"))
            rows.append((s, m["rel_mean"], m["rel_global"], ex))
            print(f"| {case.name} | {s:g} | {m['rel_mean']:.3f} / {m['rel_global']:.3f} | {ex:.4f} |", flush=True)
        if len(atoms):
            chosen = max(rows, key=lambda r: r[3])
            best = min(rows, key=lambda r: r[1])
            picks.append((case.name, chosen, best))
    print("\n| case | evidence picks | its error | the truth's best | its error |\n|---|---|---|---|---|")
    for name, c, b in picks:
        print(f"| {name} | {c[0]:g} | {c[1]:.3f} | {b[0]:g} | {b[1]:.3f} |")
    if picks:
        cost = np.mean([c[1] - b[1] for _, c, b in picks])
        print(f"\nmean cost of picking by the evidence instead of the truth: {cost:.4f} per-shape mean error")


if __name__ == "__main__":
    main()
