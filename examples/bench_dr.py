"""Frames per second of the DR features, forward and inverse, on ICT FaceKit's face + head (11,248 vertices).

    python examples/bench_dr.py [--frames 480] [--refine 3]

A benchmark, not a test: it prints timings. The frames are sampled from ICT's own expressions.
"""
import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from framework.dataset import sample_rig  # noqa: E402
from framework.geometry import DeformationRepresentation, choose_anchor  # noqa: E402
from framework.synth import load_ict  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=480)
    ap.add_argument("--refine", type=int, default=3, help="inverse refinement steps (0 = the seed's solve)")
    ap.add_argument("--ict", default=str(REPO.parent / "shared" / "data" / "ict-facekit" / "ict_facekit.npz"))
    a = ap.parse_args()
    ch = load_ict(a.ict)
    X = sample_rig(ch, a.frames, seed=0).frames
    t = time.perf_counter()
    dr = DeformationRepresentation(ch.neutral, ch.triangles, anchor=choose_anchor(ch.neutral, X))
    t_build = time.perf_counter() - t
    t = time.perf_counter()
    f = dr.forward(X)
    t_fwd = time.perf_counter() - t
    t = time.perf_counter()
    back = dr.inverse(f, refine=a.refine)
    t_inv = time.perf_counter() - t
    err = np.linalg.norm(back - X, axis=2).max() / ch.diagonal
    print(f"mesh: {ch.n_vertices} vertices, {len(ch.triangles)} triangles; {a.frames} frames")
    print(f"prefactor: {t_build:.2f} s")
    print(f"forward:   {a.frames / t_fwd:8.1f} frames/s  ({t_fwd:.2f} s; 4,800 frames ~ {4800 * t_fwd / a.frames:.0f} s)")
    print(f"inverse:   {a.frames / t_inv:8.1f} frames/s  ({t_inv:.2f} s, refine={a.refine}; 4,800 frames ~ {4800 * t_inv / a.frames:.0f} s)")
    print(f"round trip: worst vertex {err:.2e} of the bounding-box diagonal")


if __name__ == "__main__":
    main()
