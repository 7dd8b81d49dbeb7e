"""How much of the truth's motion lies where the source has no counterpart? Measured on saved runs.

    python examples/unmapped_motion.py --out bench_out --cases bench_cases [--backend rig_regions]
                                       [--only mpfb_hm08_vrchat ...]

The registration maps each target vertex onto the registered source surface
(:func:`~plugins.backends.correspondence.register_pair`, as ``wrap`` and deformation transfer use it).
A vertex has no counterpart where that point lies farther than 4% of the diagonal (an inner mouth
bag, eye sockets deeper than the source's) or faces away from it (the lid margin turning into the
socket, the inner lips, the ear's folds). ``wrap`` fills those that lie within its
``fill_distance`` (1% of the diagonal) from their neighbours; deformation transfer gives their
triangles no deformation of their own. Per case this prints, over the three groups (mapped, filled,
left: the other vertices without a counterpart):

- the share of the truth's motion (squared offsets, all shapes) on each group;
- the share of the run's squared error on each;
- the run's per-shape mean relative error, and what it would be were the left vertices, or all
  vertices without a counterpart, exactly right: a bound on what a better answer there can give.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.benchmark import named_cases  # noqa: E402
from framework.io import load_shapes  # noqa: E402
from plugins.backends.correspondence import register_pair  # noqa: E402

FILL = 0.01  # wrap's fill_distance default, a share of the diagonal


def groups(source, target) -> dict[str, np.ndarray]:
    """Target vertex masks: mapped, filled (no counterpart, within FILL), left (the others)."""
    reg = register_pair(source, target)
    m = reg.target_on_source
    filled = ~m.valid & (m.distance <= FILL * target.diagonal) & reg.target_skin
    return {"mapped": m.valid.copy(), "filled": filled, "left": ~m.valid & ~filled}


def measure(source, target, truth: dict[str, np.ndarray], run: dict[str, np.ndarray]) -> dict:
    g = groups(source, target)
    names = [n for n in truth if n in run]
    motion = np.stack([((truth[n] - target.neutral) ** 2).sum(1) for n in names])   # (K, V)
    err = np.stack([((run[n] - truth[n]) ** 2).sum(1) for n in names])
    rel = lambda keep: float(np.mean(np.sqrt(err[:, keep].sum(1) / np.maximum(motion.sum(1), 1e-300))))
    return {"vertices": {k: int(v.sum()) for k, v in g.items()},
            "truth_motion": {k: float(motion[:, v].sum() / motion.sum()) for k, v in g.items()},
            "run_error": {k: float(err[:, v].sum() / err.sum()) for k, v in g.items()},
            "rel_mean": rel(np.ones(target.n_vertices, bool)),
            "left_right": rel(~g["left"]), "unmapped_right": rel(g["mapped"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="the benchmark's output folder (OUT/<case>/<backend>/blendshapes)")
    ap.add_argument("--cases", default="bench_cases", help="the cases folder")
    ap.add_argument("--backend", default="rig_regions")
    ap.add_argument("--only", nargs="*", help="case names (default: every case with a run)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    names = a.only or sorted(p.parent.name for p in out.glob(f"*/{a.backend}"))
    if not names:
        ap.error(f"no run folder {out}/<case>/{a.backend}: run examples/benchmark.py --out {out} first")
    print("| case | vertices mapped / filled / left | truth motion on them | run's error on them "
          "| rel_mean | left right | all unmapped right |")
    print("|---|---|---|---|---|---|---|")
    for name, source, target, truth in named_cases(ap, a.cases, names):
        folder = out / name / a.backend / "blendshapes"
        if not folder.is_dir():
            print(f"| {name} | no run at {folder} | | | | | |")
            continue
        r = measure(source, target, truth, load_shapes(folder, target))
        trio = lambda d, f: " / ".join(f % d[k] for k in ("mapped", "filled", "left"))
        print(f"| {name} | {trio(r['vertices'], '%d')} | {trio(r['truth_motion'], '%.3f')} | "
              f"{trio(r['run_error'], '%.3f')} | {r['rel_mean']:.3f} | {r['left_right']:.3f} | {r['unmapped_right']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
