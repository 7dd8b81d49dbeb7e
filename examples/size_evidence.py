"""Does anything a run sees, without ground truth, tell how far a shape should move? Two candidates, read against the truth.

    python examples/size_evidence.py --runs OUT [OUT ...] [--cases bench_cases ...]
                                     [--agreement --base OUT_BASE]

On another artist's rig (``rig_regions``' threshold scale below 1) the transfers' sizes are not
the artist's: per shape they are 0.2-2.2 x the truth's, and ``size_trust`` shrinks the shapes the
rig does not make by the threshold scale alone. A size error costs most of the per-shape error
there (the artist head's VRChat rig: 0.795 per shape, 0.621 at each shape's best size). This
reads two pieces of evidence against the truth, per run folder set (each ``--runs`` OUT, its
``<case>/rig_regions`` runs scored against the truth):

- **The recipes' weights** (``rig/recipe_most`` in the report): the largest weight any
  controller's non-negative recipe gives a shape (a Left/Right shape: the smaller of its own and
  its mirror's, as ``recipe_size`` takes it). ``recipe_size`` grows a shape the rig makes where
  that weight is above 1 (a controller holds more of it than the transfer moves), but only where
  the transfers explain the rig (trust above 0). Printed: per group (the shapes the rig makes,
  those it does not; grown shapes left out), the correlation of log weight with log of the
  multiplier the truth wants (cos / size: the least-squares size), their medians; then the
  per-shape mean if the made shapes were also shrunk to the weight (``s = max(w, floor)`` where
  ``least <= w < 1``), from each shape's size and cosine (``|s p - t| / |t| = sqrt(s^2 r^2 -
  2 s r c + 1)``), and on how many cases that is worse.
- **``--agreement``**: how far the two geometric transfers agree (the cosine of ``wrap``'s and
  ``deformation_transfer``'s shape, from ``--base``, default the same OUT), and how far
  ``rig_regions``' own shape agrees with each, against its cosine with the truth, per case
  (Pearson correlation over the shapes): a transfer the two methods disagree on might be one
  the truth is far from.

A benchmark, not a test: it needs the runs (``python examples/benchmark.py --variants rig_regions
--out OUT --only ...``; ``--agreement`` also ``wrap`` and ``deformation_transfer``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.arkit import mirror_name  # noqa: E402
from framework.evaluation import scaled_sq_error  # noqa: E402


class Row(NamedTuple):
    """One shape of one run: its recipe weight (a Left/Right pair's smaller), whether the rig makes
    it and a controller grew it, the multiplier the truth wants (cos / size), its size, cosine and
    relative error against the truth, and the run's threshold scale."""
    case: str
    shape: str
    weight: float
    made: bool
    grown: bool
    wanted: float
    size: float
    cos: float
    rel: float
    scale: float


def recipe_rows(out: Path) -> list[Row]:
    """A :class:`Row` per shape of every ``rig_regions`` run under ``out`` whose report has the
    recipes."""
    rows = []
    for mpath in sorted(out.glob("*/rig_regions/metrics.json")):
        m = json.loads(mpath.read_text())
        rep, per = m.get("report", {}), m.get("per_shape", {})
        most = rep.get("rig/recipe_most")
        if not most:
            continue
        grown = set(rep.get("rig/grown", {}))
        for n, (w, _by, _e, made) in most.items():
            if n not in per:
                continue
            mn = mirror_name(n)
            if mn != n and mn in most:
                w = min(w, most[mn][0])
            v = per[n]
            rows.append(Row(mpath.parent.parent.name, n, float(w), bool(made), n in grown,
                            v["cos"] / max(v["size"], 1e-12), v["size"], v["cos"], v["rel"],
                            float(rep.get("rig/threshold_scale", 1.0))))
    return rows


def recipe_report(label: str, rows: list[Row], least: float, floors: list[float]) -> None:
    cases = sorted({r.case for r in rows})
    print(f"\n## {label}: {len(cases)} cases\n")
    print("| shapes | count | median weight | median wanted | corr(log weight, log wanted) |")
    print("|---|---|---|---|---|")
    for what, made in (("the rig makes", True), ("the rig does not make", False)):
        sel = [r for r in rows if r.made == made and not r.grown]
        if len(sel) < 3:
            continue
        w = np.maximum([r.weight for r in sel], 1e-3)
        want = np.maximum([r.wanted for r in sel], 1e-3)
        print(f"| {what} | {len(sel)} | {np.median(w):.2f} | {np.median(want):.2f} | "
              f"{np.corrcoef(np.log(w), np.log(want))[0, 1]:.2f} |")
    print(f"\nThe made shapes shrunk to their weight (s = max(w, floor) where {least} <= w < 1):\n")
    print("| floor | per-shape mean before | after | cases worse |")
    print("|---|---|---|---|")
    for floor in floors:
        before, after = [], []
        for c in cases:
            sel = [r for r in rows if r.case == c]
            b = [r.rel for r in sel]
            f = [max(r.weight, floor) if (r.made and not r.grown and least <= r.weight < 1.0) else 1.0 for r in sel]
            a = np.sqrt(scaled_sq_error(np.array([r.size for r in sel]), np.array([r.cos for r in sel]), np.array(f)))
            before.append(np.mean(b))
            after.append(np.mean(a))
        before, after = np.array(before), np.array(after)
        print(f"| {floor} | {before.mean():.4f} | {after.mean():.4f} | {int((after > before + 1e-4).sum())} of {len(cases)} |")


def agreement_report(label: str, out: Path, base: Path, cases: Path) -> None:
    from framework.evaluation import shape_metrics
    from framework.io import load_character, load_shapes

    def cos(a, b, N) -> float:     # of two shapes' motions from the neutral N
        return shape_metrics(a, b, N, 1.0)["cos"]

    lines = []
    for rr in sorted(out.glob("*/rig_regions")):
        name = rr.parent.name
        wr, dt = base / name / "wrap", base / name / "deformation_transfer"
        if not (wr.is_dir() and dt.is_dir() and (cases / name / "truth").is_dir()):
            continue
        target = load_character(cases / name / "target")
        truth = load_shapes(cases / name / "truth", target)
        N = target.neutral.astype(np.float64)
        P, W, D = (load_shapes(run / "blendshapes", target) for run in (rr, wr, dt))
        names = [n for n in truth if n in P and n in W and n in D]
        t = np.array([cos(P[n], truth[n], N) for n in names])
        wd = np.array([cos(W[n], D[n], N) for n in names])
        pw = np.array([cos(P[n], W[n], N) for n in names])
        pd = np.array([cos(P[n], D[n], N) for n in names])
        lines.append(f"| {name} | {t.mean():.3f} | {wd.mean():.3f} | {np.corrcoef(t, wd)[0, 1]:.2f} | "
                     f"{np.corrcoef(t, pw)[0, 1]:.2f} | {np.corrcoef(t, pd)[0, 1]:.2f} |")
    if not lines:
        print(f"\n{label}: no case with wrap and deformation_transfer runs in the base folder")
        return
    print(f"\n## {label}: agreement of the transfers against the truth\n")
    print("| case | mean cos(rig_regions, truth) | mean cos(wrap, deformation_transfer) | "
          "corr with cos(wrap, DT) | with cos(rig_regions, wrap) | with cos(rig_regions, DT) |")
    print("|---|---|---|---|---|---|")
    print("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", nargs="+", required=True, help="run folders (OUT/<case>/rig_regions)")
    ap.add_argument("--cases", nargs="+", default=None,
                    help="the cases of each --runs (for --agreement; default bench_cases for all)")
    ap.add_argument("--least", type=float, default=0.4, help="the smallest weight that shrinks a shape")
    ap.add_argument("--floors", type=float, nargs="+", default=[0.3, 0.5, 0.7])
    ap.add_argument("--agreement", action="store_true")
    ap.add_argument("--base", default=None, help="the wrap and deformation_transfer runs (default: --runs)")
    a = ap.parse_args(argv)
    cases = a.cases or [str(REPO / "bench_cases")] * len(a.runs)
    if len(cases) != len(a.runs):
        ap.error("give one --cases folder per --runs folder")
    for out, case_dir in zip(a.runs, cases):
        out = Path(out)
        rows = recipe_rows(out)
        groups = {}
        for r in rows:     # the artist head's cases apart, the others by their threshold scale
            g = ("the artist head" if r.case.startswith("mpfb") else
                 "another artist's rig or source (threshold scale below 1)" if r.scale < 1.0 else
                 "the source's own style (threshold scale 1)")
            groups.setdefault(g, []).append(r)
        if not rows:
            print(f"{out}: no rig_regions run with rig/recipe_most in its report")
        for g, rs in sorted(groups.items()):
            recipe_report(f"{out} ({g})", rs, a.least, a.floors)
        if a.agreement:
            agreement_report(str(out), out, Path(a.base) if a.base else out, Path(case_dir))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
