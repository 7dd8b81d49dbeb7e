"""How far can a target's own rig take the ARKit shapes? Ceilings measured with the truth.

    python examples/rig_ceiling.py [--cases bench_cases] [--only ict_anime_vroid ...] [--cache bench_out_ceiling]

For each benchmark case whose rig is given (``*_vrchat``, ``*_vroid``), starting from the same
deformation transfer g that every rig backend starts from, per-shape mean / global relative error:

- ``deformation_transfer``: g itself;
- ``rig_regions``: the backend's refinement of g (no truth used);
- ``size oracle``: g scaled per shape to the true shape's size (how much of g's error is size);
- ``recipe oracle``: the rig's true recipes W (fitted on the truth: R = W T exactly) given, the
  shapes solved as argmin |R - W T|^2 + mu |T - g|^2 (each change inside the shape's region, at
  g's size): what perfect unmixing of the rig would give;
- ``span oracle``: per shape, the truth's best non-negative mix of the (mid-plane split) rig
  shapes in its region where it explains >= 95% of it, g elsewhere: what rig_regions' per-shape
  fit could give if it fitted the truth instead of g;

and the number of shapes the rig can make at all (span oracle explains >= 95%).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.evaluation import evaluate  # noqa: E402
from framework.io import load_character, load_shapes  # noqa: E402
from framework.registry import create, load_plugins  # noqa: E402
from plugins.backends.rig_dictionary import region_masks  # noqa: E402
from plugins.backends.rig_regions import half_weights, mid_plane, nonneg_fit  # noqa: E402


def errors(shapes: dict, truth: dict, target) -> tuple[float, float]:
    """(mean per-shape relative error, global relative error) over the truth's moving shapes, as
    every run scores them (:func:`framework.evaluation.evaluate`)."""
    s = evaluate(shapes, truth, target)["summary"]["all"]
    return s["rel_mean"], s["rel_global"]


def dt_shapes(case: Path, source, target, cache: Path) -> dict:
    f = cache / case.name / "dt.npz"
    if f.exists():
        z = np.load(f)
        return {k: z[k] for k in z.files}
    dt = create("backend", "deformation_transfer")
    base = dt.transfer(source, target)
    f.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, **base)
    return base


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--cache", default=str(REPO / "bench_out_ceiling"))
    ap.add_argument("--mu", type=float, default=0.01)
    a = ap.parse_args(argv)
    load_plugins()
    cases = sorted(p for p in Path(a.cases).iterdir() if (p / "case.json").exists())
    cases = [c for c in cases if json.loads((c / "case.json").read_text()).get("given") == "rig"]
    if a.only:
        cases = [c for c in cases if c.name in a.only]
    rows = []
    print("| case | deformation_transfer | rig_regions | size oracle | recipe oracle, its sizes | recipe oracle | span oracle | shapes the rig makes |")
    print("|---|---|---|---|---|---|---|---|")
    for case in cases:
        source = load_character(case / "source")
        target = load_character(case / "target")
        truth = load_shapes(case / "truth", target)
        N = target.neutral.astype(np.float64)
        base = dt_shapes(case, source, target, Path(a.cache))
        names = [n for n in base if n in truth]
        res = {"deformation_transfer": base}
        rr = create("backend", "rig_regions")
        rr.report_ = {}
        res["rig_regions"] = rr.refine(base, target)
        G = np.stack([base[n].astype(np.float64) - N for n in names])
        T = np.stack([truth[n].astype(np.float64) - N for n in names])
        res["size oracle"] = {n: N + G[k] * np.linalg.norm(T[k]) / max(np.linalg.norm(G[k]), 1e-30)
                              for k, n in enumerate(names)}
        R = np.stack([s.astype(np.float64) - N for s in target.rig.values()])
        K = len(names)
        Tf, Gf, Rf = T.reshape(K, -1), G.reshape(K, -1), R.reshape(len(R), -1)
        from scipy.optimize import nnls
        W = np.stack([nnls(Tf.T, r, maxiter=50 * K)[0] for r in Rf])
        masks = region_masks(G, target.triangles, 0.1)
        M = np.repeat(masks, 3, axis=1)
        WtW = W.T @ W
        mu = a.mu * float(np.trace(WtW)) / K
        X = Gf + M * (np.linalg.solve(WtW + mu * np.eye(K), W.T @ Rf + mu * Gf) - Gf)
        res["recipe oracle, its sizes"] = {n: N + X[k].reshape(-1, 3) for k, n in enumerate(names)}
        X *= (np.linalg.norm(Gf, axis=1) / np.maximum(np.linalg.norm(X, axis=1), 1e-30))[:, None]
        res["recipe oracle"] = {n: N + X[k].reshape(-1, 3) for k, n in enumerate(names)}
        x0, unit = mid_plane(target)
        hp = half_weights(target.neutral[:, 0], x0, 0.15 * unit)
        span, made = {}, 0
        for k, n in enumerate(names):
            t = T[k]
            e_side = np.linalg.norm(t, axis=1) ** 2
            share = float((e_side * hp).sum() / e_side.sum())
            atoms = R if 0.3 <= share <= 0.7 else R * (hp if share > 0.7 else 1 - hp)[None, :, None]
            w = np.sqrt(masks[k])[:, None]
            P = (atoms * w[None]).reshape(len(atoms), -1).T
            b = (t * w).ravel()
            c = nonneg_fit(P, b)
            e = 1 - float(((P @ c - b) ** 2).sum()) / float(b @ b)
            if e >= 0.95:
                made += 1
                span[n] = N + G[k] + masks[k][:, None] * (np.tensordot(c, atoms, 1) - G[k])
            else:
                span[n] = N + G[k]
        res["span oracle"] = span
        errs = {k: errors(v, truth, target) for k, v in res.items()}
        rows.append(errs)
        print(f"| {case.name} | " + " | ".join(f"{m:.3f} / {g:.3f}" for m, g in errs.values()) +
              f" | {made}/{len(names)} |", flush=True)
    if rows:
        keys = list(rows[0])
        print("| mean | " + " | ".join(
            f"{np.mean([r[k][0] for r in rows]):.3f} / {np.mean([r[k][1] for r in rows]):.3f}" for k in keys) + " | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
