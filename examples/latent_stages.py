"""The learned pipeline one change at a time: per stage, how well it works.

    python examples/latent_stages.py [--cases ict_anime ...] [--bench bench_cases] [--steps 0 3 7]

Each step is the fast budget's latent pipeline (``extractor=vae converter=mlp``) with the changes
up to it: step 0 is the seed's layout at the old fast budget, the last is today's default. Per step
and case: the source's ARKit shapes through its own latent space (encode, decode; median relative
error), the target's frames through its own, the pairs' error by geometry (the pair's target pose
against the target's true shapes mixed by the source frame's ARKit weights; median), the final
per-shape mean relative error and the run's seconds. Cases come from ``examples/benchmark.py``'s
folder (built from ../shared/data when missing). A benchmark, not a test.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

#: (label, overrides on top of ``extractor=vae converter=mlp`` at experiment=fast); cumulative:
#: each step undoes one fewer of today's changes
_OLD = {"loss": ["extractor.loss=l1", "extractor.kl_weight=1e-4"],
        "latent": ["extractor.latent_dim=25"],
        "pca": ["extractor.pca_path=false", "extractor.keep_best=false", "extractor.epochs=12", "extractor.lr=1e-3",
                "extractor.conv_channels=[64,32,32,32,1]"],
        "features": ["features=dr"], "miner": ["miner=landmark"],
        "linear": ["converter.linear_path=false"], "geometric": ["backend.geometric=null"]}
_ORDER = ["loss", "latent", "pca", "features", "miner", "linear", "geometric"]
_LABELS = ["the seed's layout, old fast budget (L1, 25 codes, 12 epochs at 1e-3, DR, landmark pairs)",
           "+ MSE reconstruction, KL weight 1e-7", "+ 64 codes", "+ fixed linear path from PCA, best epoch kept (quarter-width convolutions, 4 epochs at 1e-4)",
           "+ offset features", "+ pairs made by deformation transfer (miner=transfer)",
           "+ converter's linear path", "+ lean on the geometric transfer where the target's space does not hold a shape (today's default)"]
STEPS = [(label, [o for key in _ORDER[k:] for o in _OLD[key]]) for k, label in enumerate(_LABELS)]


def source_weights(src, frames: np.ndarray, names: list[str]) -> np.ndarray:
    """ARKit weights of source frames made by mixing its shapes (least squares, exact for mixes)."""
    B = np.stack([src.blendshapes[n] - src.neutral for n in names]).reshape(len(names), -1).astype(np.float64)
    Y = (frames - src.neutral).reshape(len(frames), -1).astype(np.float64)
    return np.linalg.lstsq(B.T, Y.T, rcond=None)[0].T


def scored_pairs(backend, src, tgt, truth: dict):
    """The latent ``backend``'s miner's pairs on its frames of ``src`` and ``tgt`` (renders and
    model outputs come from the cache), and each pair's error by geometry (see
    examples/pair_quality.py), over the pairs whose source frame moves."""
    from examples.pair_quality import geometric_pair_error
    from framework.interfaces import FrameSet

    fs, ft = backend.frames(src, use_blendshapes=True), backend.frames(tgt, use_blendshapes=False)
    pairs = backend._part("miner").mine(FrameSet(src, fs), FrameSet(tgt, ft))
    names = [n for n in src.blendshapes if n in truth]
    W = source_weights(src, fs[pairs.source], names)
    poses = ft if pairs.target_frames is None else pairs.target_frames
    moving = np.linalg.norm(W, axis=1) > 1e-6
    return pairs, geometric_pair_error(poses[pairs.target][moving], W[moving], names, truth, tgt.neutral)


def case_parser(doc: str, cases: list[str]) -> argparse.ArgumentParser:
    """A command line with ``--cases`` (default ``cases``) and ``--bench`` (the cases' folder)."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=cases)
    ap.add_argument("--bench", default=str(REPO / "bench_cases"))
    return ap


def ensure_cases(bench: Path, cases: list[str]) -> Path:
    """``bench``, where the benchmark's cases are built from ../shared/data when one is missing."""
    from framework.benchmark import build_cases

    if not all((bench / c).exists() for c in cases):
        build_cases(REPO.parent / "shared" / "data", bench)
    return bench


def main() -> None:
    from examples.benchmark import _config
    from framework.io import load_character, load_shapes
    from framework.pipeline import _to_dict, make_backend, run
    from framework.registry import load_plugins

    load_plugins()
    ap = case_parser(__doc__, ["ict_anime"])
    ap.add_argument("--out", default=str(REPO / "bench_out" / "stages"))
    ap.add_argument("--steps", nargs="*", type=int, default=list(range(len(STEPS))))
    a = ap.parse_args()
    bench = ensure_cases(Path(a.bench), a.cases)
    rows = ["| step | case | source shapes through its space | target frames through its space | pair error (geometry) | final mean rel. error | seconds |",
            "|---|---|---|---|---|---|---|"]
    for k in a.steps:
        label, overrides = STEPS[k]
        for case in a.cases:
            out = Path(a.out) / f"step{k}" / case
            # the collapse check off: step 0's VAE collapses, and the table says by how much
            cfg = _config(["backend=latent", "extractor=vae", "converter=mlp"], bench / case, out,
                          overrides + ["backend.collapse=null"])
            t0 = time.perf_counter()
            result = run(cfg)
            seconds = time.perf_counter() - t0
            rep = result["report"]
            # the pairs again, scored against the target's true shapes (the run keeps no frames)
            src, tgt = load_character(bench / case / "source"), load_character(bench / case / "target")
            _, pe = scored_pairs(make_backend(_to_dict(cfg)), src, tgt, load_shapes(bench / case / "truth", tgt))
            rows.append(f"| {k}: {label} | {case} | {rep['extractor/source_shape_reconstruction_rel']:.3f} | "
                        f"{rep['extractor/target_frame_reconstruction_rel']:.3f} | {np.median(pe):.3f} | "
                        f"{result['summary']['all']['rel_mean']:.3f} | {seconds:.0f} |")
            print(rows[-1], flush=True)
    print("\n".join(rows))


if __name__ == "__main__":
    main()
