"""How much does the landmark registration cost? The synthetic cases' true correspondence, measured.

    python examples/registration_oracle.py [--cases bench_cases] [--only ict_anime ict_anime_vroid ...]
                                           [--backends wrap deformation_transfer rig_regions]

A synthetic case's target is an ICT identity, warped and remeshed, and the benchmark's source is
ICT's generic head, remeshed (``framework.benchmark``): both are barycentric resamplings of ICT's
own mesh, so the place of each source vertex on the target is known exactly (the same ICT
triangle and barycentric coordinates, on the warped identity). Every classical and rig backend
starts from ``register_pair`` (landmarks -> similarity -> thin-plate warp -> non-rigid ICP); this
script runs each backend on the case as it is (the registration) and with the registration
replaced by the true correspondence (same similarity, same maps built from it), and prints, per
case, the registration's error (mean distance of the registered source vertices that move in
some shape from their true place, over the target's diagonal), from the landmarks and slid by the
target's rig (``register_pair(..., motion=True)``, as ``rig_regions`` registers), and per-shape mean / global
relative error / mean cosine of each backend both ways, then the means. The backends are called
as the run calls them on the skin (no symmetry stage: ICT-made heads are not symmetric).
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.benchmark import SOURCE_EDGE  # noqa: E402
from framework.evaluation import evaluate  # noqa: E402
from framework.geometry.registration import surface_map, vertex_normals  # noqa: E402
from framework.io import load_character, load_shapes  # noqa: E402
from framework.registry import create, load_plugins  # noqa: E402
from framework.synth import apply_warp, load_ict, remesh, stylization_warp  # noqa: E402
import plugins.backends.correspondence as correspondence  # noqa: E402
import plugins.backends.wrap as wrap_module  # noqa: E402

ICT = REPO.parent / "shared" / "data" / "ict-facekit" / "ict_facekit.npz"


def true_places(info: dict, ict_npz: Path, source_generic, source_resampling) -> np.ndarray:
    """(V_s, 3): each benchmark-source vertex's place on the case's target (its warped identity)."""
    ident = load_ict(ict_npz, identity=int(info["identity"]))
    styl = apply_warp(ident, stylization_warp(ident.neutral, ident.landmarks, info["preset"]))
    return source_resampling(styl.neutral.astype(np.float64), source_generic.triangles)


def with_true_correspondence(P: np.ndarray):
    """A ``register_pair`` that registers as usual, then puts the source at its true places."""
    real = correspondence.register_pair

    def register(source, target, *args, **kwargs):
        reg = copy.copy(real(source, target, *args, **kwargs))
        reg.registered = P.astype(np.float32)
        reg.scale, reg.rotation, reg.translation = 1.0, np.eye(3), np.zeros(3)
        m = surface_map(target.neutral, vertex_normals(target.neutral, target.triangles), P,
                        source.triangles, 0.04 * target.diagonal, 0.0)
        m.valid &= reg.target_skin
        reg.target_on_source = m
        return reg
    return register


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--only", nargs="*", default=None, help="case names (default: every synthetic case)")
    ap.add_argument("--backends", nargs="*", default=["wrap", "deformation_transfer", "rig_regions"])
    ap.add_argument("--ict", default=str(ICT))
    a = ap.parse_args(argv)
    if not Path(a.ict).exists():
        print(f"needs ICT FaceKit at {a.ict} (--ict)", file=sys.stderr)
        return 2
    load_plugins()
    generic = load_ict(a.ict)
    src_check, resampling = remesh(generic, SOURCE_EDGE, name="ict_source")   # as benchmark_source, with its resampling
    real = correspondence.register_pair
    sums: dict[tuple[str, str], list] = {}
    errs: list[list[float]] = []
    cols = [f"{b} {how}" for b in a.backends for how in ("registered", "true")]
    print("| case | registration error: landmarks, slid by the rig | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 2) + "|")
    for case in sorted(Path(a.cases).iterdir()):
        info_path = case / "case.json"
        if a.only is not None and case.name not in a.only or not info_path.exists():
            continue
        info = json.loads(info_path.read_text())
        if info.get("kind") != "synthetic":
            continue
        source = load_character(case / "source")
        target = load_character(case / "target")
        truth = load_shapes(case / "truth", target)
        if source.n_vertices != src_check.n_vertices or \
                np.abs(source.neutral - src_check.neutral).max() > 1e-3 * source.diagonal:
            print(f"{case.name}: its source is not the benchmark's (framework.benchmark.benchmark_source)", file=sys.stderr)
            continue
        P = true_places(info, Path(a.ict), generic, resampling)
        row = []
        moving = np.linalg.norm(np.stack([x - source.neutral for x in source.blendshapes.values()]), axis=2).max(0) \
            > 0.005 * target.diagonal
        for how, register in (("registered", real), ("true", with_true_correspondence(P))):
            wrap_module.register_pair = register
            correspondence._CACHE.clear()
            try:
                if how == "registered":
                    err = [float(np.linalg.norm(real(source, target, motion=m).registered - P, axis=1)[moving].mean()
                                 / target.diagonal) for m in (False, True)]
                for b in a.backends:
                    s = evaluate(create("backend", b).transfer(source, target), truth, target)["summary"]["all"]
                    sums.setdefault((b, how), []).append((s["rel_mean"], s["rel_global"], s["cos_mean"]))
                    row.append((b, how, s))
            finally:
                wrap_module.register_pair = real
        cells = {(b, how): f"{s['rel_mean']:.3f} / {s['rel_global']:.3f} / {s['cos_mean']:.3f}" for b, how, s in row}
        errs.append(err)
        print(f"| {case.name} | {100 * err[0]:.2f}%, {100 * err[1]:.2f}% | " + " | ".join(cells[(b, how)] for b in a.backends
                                                          for how in ("registered", "true")) + " |", flush=True)
    if sums:
        n = len(next(iter(sums.values())))
        means = {k: np.mean(v, 0) for k, v in sums.items()}
        e = 100 * np.mean(errs, 0)
        print(f"| mean ({n}) | {e[0]:.2f}%, {e[1]:.2f}% | " + " | ".join("{:.3f} / {:.3f} / {:.3f}".format(*means[(b, how)])
                                                for b in a.backends for how in ("registered", "true")) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
