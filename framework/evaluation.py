"""Scoring generated blendshapes against ground truth, and the picture grid of a run.

For blendshape b with result R, ground truth G and target neutral N over the scored vertices:
- ``rel``: |R - G| / |G - N| (Frobenius norms; 1.0 = no better than the neutral);
- ``cos``: cosine between the displacement fields R - N and G - N;
- ``mean_dist``: mean vertex distance |r_i - g_i| in the character's units;
- ``eq10``: the seed's sum_i |r_i - g_i|^2 with the target scaled to a unit bounding-box diagonal;
- ``size``: |R - N| / |G - N|, how far the result moves against the truth (2: twice as far);
- ``rel_best_size``: the relative error left at the best size, min_s |s (R - N) - (G - N)| / |G - N|
  = sqrt(1 - cos^2) (1 when cos <= 0): the direction's part of ``rel``, what no choice of a
  shape's size removes. ``rel`` above it is the size's part.
"""
from __future__ import annotations

import numpy as np

from . import arkit
from .character import Character

SUBSETS = {"all": None, "seed20": arkit.SEED_EVAL_20, "seed7": arkit.SEED_FIGURE_7}


def shape_metrics(result: np.ndarray, truth: np.ndarray, neutral: np.ndarray, diagonal: float,
                  scored: np.ndarray | None = None) -> dict[str, float]:
    """Metrics of one shape. Arrays (V, 3); ``scored`` an optional vertex mask or id list."""
    R, G, N = (np.asarray(a, np.float64) for a in (result, truth, neutral))
    if scored is not None:
        R, G, N = R[scored], G[scored], N[scored]
    err = R - G
    mot = G - N
    res = R - N
    nm = float(np.linalg.norm(mot))
    ne = float(np.linalg.norm(err))
    nr = float(np.linalg.norm(res))
    cos = float((res * mot).sum() / (nr * nm)) if nr > 0 and nm > 0 else 0.0
    return {
        "rel": ne / nm if nm > 0 else float("nan"),
        "cos": cos,
        "mean_dist": float(np.linalg.norm(err, axis=1).mean()),
        "eq10": float(((err / diagonal) ** 2).sum()),
        "err_sq": ne ** 2,
        "motion_sq": nm ** 2,
        "size": nr / nm if nm > 0 else float("nan"),
        "rel_best_size": best_size_error(cos) if nm > 0 else float("nan"),
    }


def best_size_error(cos: float) -> float:
    """The relative error of a motion at cosine ``cos`` with the truth once scaled to its best
    size (non-negative): sqrt(1 - cos^2), or 1 (the neutral) when it points away."""
    c = max(float(cos), 0.0)
    return float(np.sqrt(max(1.0 - c * c, 0.0)))


def scaled_sq_error(size, cos, f):
    """|f (R - N) - (G - N)|^2 / |G - N|^2 of a motion whose size is ``size`` x the truth's and whose
    cosine with it is ``cos``, scaled by f: f^2 size^2 - 2 f size cos + 1 (numbers or arrays)."""
    return np.maximum(f * f * size * size - 2 * f * size * cos + 1.0, 0.0)


def _summary(per: dict[str, dict[str, float]], names) -> dict[str, float]:
    names = [n for n in names if n in per and np.isfinite(per[n]["rel"])]
    if not names:
        return {}
    rel = np.array([per[n]["rel"] for n in names])
    return {
        "rel_mean": float(rel.mean()),
        "rel_median": float(np.median(rel)),
        "rel_global": float(np.sqrt(sum(per[n]["err_sq"] for n in names) /
                                    max(sum(per[n]["motion_sq"] for n in names), 1e-30))),
        "cos_mean": float(np.mean([per[n]["cos"] for n in names])),
        "mean_dist": float(np.mean([per[n]["mean_dist"] for n in names])),
        "eq10_mean": float(np.mean([per[n]["eq10"] for n in names])),
        "rel_best_size_mean": float(np.mean([per[n]["rel_best_size"] for n in names])),
        "size_median": float(np.median([per[n]["size"] for n in names])),
        "n_shapes": len(names),
    }


def evaluate(results: dict[str, np.ndarray], truth: dict[str, np.ndarray], target: Character,
             scored: np.ndarray | None = None) -> dict:
    """Per-shape metrics and summaries (all shapes, the seed's 20, its 7).

    Args:
        results: ARKit name -> (V, 3) generated shapes.
        truth: ARKit name -> (V, 3) ground-truth shapes.
        target: the target (its neutral and diagonal).
        scored: optional vertex ids or mask to score on (default all).

    Returns:
        ``{"per_shape": {name: metrics}, "summary": {subset: summary}, "missing": [...]}``; shapes
        whose truth does not move are skipped (their relative error is undefined).
    """
    per = {}
    static = []
    for n in arkit.sort_arkit(set(results) & set(truth)):
        m = shape_metrics(results[n], truth[n], target.neutral, target.diagonal, scored)
        if not np.isfinite(m["rel"]):
            static.append(n)
            continue
        per[n] = m
    summary = {}
    for key, names in SUBSETS.items():
        s = _summary(per, list(per) if names is None else names)
        if s:
            summary[key] = s
    return {"per_shape": per, "summary": summary,
            "missing": sorted(set(truth) - set(results)), "static_truth": static}


def grid_picture(source: Character, target: Character, results: dict[str, np.ndarray],
                 truth: dict[str, np.ndarray] | None = None, names=arkit.SEED_FIGURE_7,
                 size: int = 192, title: str = ""):
    """Rows source / result / ground truth (when known), one column per shape.

    Returns:
        A PIL image.
    """
    from .render import Camera, grid_image, render

    names = [n for n in names if n in results and n in source.blendshapes] or \
        [n for n in arkit.SEED_FIGURE_7 if n in results][:7] or list(results)[:7]
    cam_s = Camera.fit_face(source.neutral, source.landmarks, size)
    cam_t = Camera.fit_face(target.neutral, target.landmarks, size)
    rows = [[render(source.blendshapes[n], source.triangles, cam_s) for n in names],
            [render(results[n], target.triangles, cam_t) for n in names]]
    labels = ["source", "result"]
    if truth:
        rows.append([render(truth[n], target.triangles, cam_t) if n in truth else None for n in names])
        labels.append("ground truth")
    return grid_image(rows, labels, list(names), title)
