"""How much of a backend's error is size? Measured with the truth on saved benchmark runs.

    python examples/size_gaps.py --out heldout_out --cases heldout_cases [--backend rig_regions]
                                 [--only ho_anime_vroid ...] [--shapes]

For each run folder OUT/<case>/<backend> of a realistic-rig case (name with ``_vrchat`` / ``_vroid``) and
its truth, per-shape mean relative error of:

- ``run``: the shapes as the run wrote them;
- ``size oracle``: each shape scaled by s* = <P, T> / <P, P> (its offsets P against the true T): what a
  perfect size alone would give, so ``run - size oracle`` is the error that sizes hold;
- ``landmark spread``: each shape scaled to what the 68 landmarks' spread suggests, no truth used (per
  eye, brow, nose, mouth and jaw, the target's landmark spread along x and y over the source's; the
  source's landmark motion so scaled, against the shape's own at the target's landmarks): the
  feature-size rule README reports as tried and not kept.

- ``not made x``: the one factor common to the shapes the run says the rig does not make (their source
  in ``shape_sources.json`` says "the rig does not make it", another artist's rig:
  :meth:`~plugins.backends.rig_regions.RigRegionsBackend` ``size_trust``) that errs least over them
  (:func:`best_common_factor`), as a multiple of their size in the run, with their mean error at the
  run's size and at that factor; ``k`` is the run's ``rig/size_trust``. Above 1: they are too short
  together; "-" where no shape is so made (with k = 1 none is).

``--shapes`` adds per shape the median s* over the cases (above 1: the shape is too small).
``--against deformation_transfer`` asks whether two backends' agreement tells a shape's size without
the truth: per shape the cosine between the two runs' offsets beside s*, and the rank correlation of
the two over every case's shapes (near 0: where the transfers disagree says nothing of how far a
shape should move).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework import landmarks as lm  # noqa: E402
from framework.evaluation import evaluate, scaled_sq_error, shape_metrics  # noqa: E402
from framework.io import load_character, load_shapes  # noqa: E402

#: the 68 landmarks' groups, each brow on its own
GROUPS = (lm.JAW, lm.BROWS[:5], lm.BROWS[5:], lm.NOSE, lm.EYE_RIGHT, lm.EYE_LEFT, lm.MOUTH)


def spread_ratios(src_points: np.ndarray, tgt_points: np.ndarray) -> list[tuple[list[int], np.ndarray]]:
    """Per landmark group: its ids and the target's spread over the source's along x, y (z: their
    geometric mean)."""
    out = []
    for ids in GROUPS:
        rx, ry = tgt_points[ids].std(0)[:2] / np.maximum(src_points[ids].std(0)[:2], 1e-12)
        out.append((ids, np.array([rx, ry, np.sqrt(rx * ry)])))
    return out


def spread_scale(src_motion: np.ndarray, own_motion: np.ndarray, ratios, share: float = 0.3) -> float:
    """The scale that brings a shape's motion at the target's landmarks (``own_motion``, (68, 3)) to the
    source's (``src_motion``) scaled by the groups' spread ratios, over the landmarks that move at least
    ``share`` of the most; clipped to [0.5, 2]; 1 where nothing moves."""
    want = np.zeros_like(src_motion)
    for ids, r in ratios:
        want[ids] = src_motion[ids] * r
    mag = np.linalg.norm(want, axis=1)
    use = mag > share * mag.max() if mag.max() > 0 else mag > 0
    num, den = float((want[use] * own_motion[use]).sum()), float((own_motion[use] ** 2).sum())
    return float(np.clip(num / den, 0.5, 2.0)) if den > 0 and num > 0 else 1.0


def best_common_factor(metrics, factors=np.linspace(0.2, 2.0, 181)) -> tuple[float, float, float]:
    """(f, mean before, mean at f): the one factor f of ``factors`` that, applied to every shape of
    ``metrics`` (their per-shape scores, :func:`framework.evaluation.evaluate`'s: size and cosine
    against the truth), gives the lowest mean relative error (:func:`scaled_sq_error`)."""
    r = np.array([m["size"] for m in metrics])
    c = np.array([m["cos"] for m in metrics])
    err = lambda f: float(np.sqrt(scaled_sq_error(r, c, f)).mean())  # noqa: E731
    best = min(factors, key=err)
    return float(best), err(1.0), err(best)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="the benchmark's runs folder")
    ap.add_argument("--cases", required=True, help="its cases folder")
    ap.add_argument("--backend", default="rig_regions", help="the run folder's name under each case")
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--shapes", action="store_true", help="per shape the median s* over the cases")
    ap.add_argument("--against", default=None, help="a second backend's run folder name: its agreement with "
                    "--backend (cosine per shape) against s*")
    a = ap.parse_args(argv)
    rows, per_shape, agree = [], {}, []
    print("| case | run | size oracle | landmark spread | median s* | k | not made x (n; mean -> at x) |\n"
          "|---|---|---|---|---|---|---|")
    for run in sorted(Path(a.out).glob(f"*/{a.backend}")):
        case = run.parent.name
        if not re.search(r"_(vrchat|vroid)", case) or (a.only and case not in a.only) or \
                not (run / "blendshapes").is_dir():
            continue
        cdir = Path(a.cases) / case
        src, tgt = load_character(cdir / "source"), load_character(cdir / "target")
        Ns, N = src.neutral.astype(np.float64), tgt.neutral.astype(np.float64)
        ratios = spread_ratios(Ns[src.landmarks], N[tgt.landmarks]) \
            if src.landmarks is not None and tgt.landmarks is not None else None
        truth, got = load_shapes(cdir / "truth", tgt), load_shapes(run / "blendshapes", tgt)
        other = load_shapes(run.parent / a.against / "blendshapes", tgt) \
            if a.against and (run.parent / a.against / "blendshapes").is_dir() else {}
        scored = evaluate(got, truth, tgt)
        moves = set(scored["per_shape"])                              # the scored shapes: truth moves
        sources = json.loads((run / "shape_sources.json").read_text()) if (run / "shape_sources.json").exists() else {}
        report = json.loads((run / "metrics.json").read_text()).get("report", {}) if (run / "metrics.json").exists() else {}
        oracle, spread, ss, not_made = {}, {}, [], []
        for n in moves:
            T, P = truth[n].astype(np.float64) - N, got[n].astype(np.float64) - N
            if "the rig does not make" in sources.get(n, ""):
                not_made.append(scored["per_shape"][n])
            s = float((P * T).sum() / max((P * P).sum(), 1e-30))
            ss.append(s)
            if n in other:   # the cosine of this run's offsets with the other run's
                agree.append((shape_metrics(N + P, other[n], N, 1.0)["cos"], s))
            per_shape.setdefault(n, []).append(s)
            oracle[n] = N + s * P
            if ratios is not None and n in src.blendshapes:
                k = spread_scale((src.blendshapes[n].astype(np.float64) - Ns)[src.landmarks], P[tgt.landmarks], ratios)
                spread[n] = N + k * P
        mean = lambda shapes: evaluate(shapes, truth, tgt)["summary"]["all"]["rel_mean"] if shapes else float("nan")  # noqa: E731
        row = (scored["summary"]["all"]["rel_mean"], mean(oracle), mean(spread))
        rows.append(row)
        k = report.get("rig/size_trust")
        made = "-"
        if not_made:
            f, before, after = best_common_factor(not_made)
            made = f"{f:.2f} ({len(not_made)}; {before:.3f} -> {after:.3f})"
        print(f"| {case} | {row[0]:.3f} | {row[1]:.3f} | {row[2]:.3f} | {np.median(ss):.2f} | "
              f"{'-' if k is None else f'{k:.2f}'} | {made} |")
    if not rows:
        print(f"no run folders {a.out}/*/{a.backend} of realistic-rig cases", file=sys.stderr)
        return 1
    m = np.mean(rows, axis=0)
    print(f"| mean ({len(rows)} cases) | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.3f} | | | |")
    if a.against:
        if len(agree) < 3:
            print(f"\nno shapes of {a.against} runs beside the {a.backend} ones", file=sys.stderr)
            return 1
        from scipy.stats import spearmanr

        c, s = np.array(agree).T
        rho = spearmanr(c, s)
        lo = c < np.median(c)
        print(f"\nagreement of {a.backend} with {a.against} (cosine per shape) against s*, {len(c)} shapes: "
              f"rank correlation {rho.statistic:+.2f} (p {rho.pvalue:.2g}); median s* {np.median(s[lo]):.2f} "
              f"where they agree less than the median cosine {np.median(c):.3f}, {np.median(s[~lo]):.2f} where more")
    if a.shapes:
        print("\n| shape | median s* | range |\n|---|---|---|")
        for n, v in sorted(per_shape.items(), key=lambda kv: -abs(np.log(np.median(kv[1])))):
            print(f"| {n} | {np.median(v):.2f} | {min(v):.2f} .. {max(v):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
