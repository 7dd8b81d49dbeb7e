"""Score rig_regions with another backend's shape wherever its source says "geometric transfer".

    python examples/benchmark.py --variants deformation_transfer rig_regions --out OUT [--only ...]
    python examples/swap_geometric.py --out OUT [--cases bench_cases] [--from deformation_transfer]

The shapes no rig makes (eyeLook*, jaw sideways, ...) keep ``rig_regions``' own geometric transfer
(its registration, the unmixing, the size rule). This takes, on the saved runs, the other
backend's shape for each of them instead (OUT/<case>/<from>), passes the mix through the run's
symmetry stage and prints per realistic case per-shape mean / global relative error of the other
backend, of ``rig_regions`` and of the swap, then the means: whether that backend's geometry
would be the better fallback.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from blend_from_members import _shapes  # noqa: E402

from framework import symmetry  # noqa: E402
from framework.evaluation import evaluate  # noqa: E402
from framework.io import load_character, load_shapes  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="the benchmark's output folder holding both backends' runs")
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--from", dest="other", default="deformation_transfer", help="the other backend's run folder name")
    a = ap.parse_args(argv)
    cols = (a.other, "rig_regions", f"rig_regions, geometric from {a.other}")
    print("| case | " + " | ".join(cols) + " | swapped |\n" + "|---" * (len(cols) + 2) + "|")
    rows = []
    for cdir in sorted(Path(a.out).iterdir()):
        rr, other = cdir / "rig_regions", cdir / a.other
        case = Path(a.cases) / cdir.name
        info = json.loads((case / "case.json").read_text()) if (case / "case.json").exists() else {}
        if info.get("rig", "full") == "full" or not ((rr / "metrics.json").exists() and (other / "blendshapes").exists()):
            continue
        target = load_character(case / "target")
        truth = load_shapes(case / "truth", target)
        A, D = _shapes(rr), _shapes(other)
        sources = json.loads((rr / "metrics.json").read_text())["report"]["sources"]
        swapped = [n for n in A if str(sources.get(n, "")).startswith("geometric transfer") and n in D]
        mixed, _ = symmetry.for_run({"symmetry": "auto"}, target, {**A, **{n: D[n] for n in swapped}},
                                    say=lambda *_: None)
        r = [evaluate(x, truth, target)["summary"]["all"] for x in (D, A, mixed)]
        rows.append([[m["rel_mean"], m["rel_global"]] for m in r])
        print(f"| {cdir.name} | " + " | ".join(f"{m['rel_mean']:.3f} / {m['rel_global']:.3f}" for m in r) +
              f" | {len(swapped)} |", flush=True)
    if rows:
        R = np.array(rows).mean(0)
        print(f"| mean ({len(rows)} cases) | " + " | ".join(f"{m:.3f} / {g:.3f}" for m, g in R) + " | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
