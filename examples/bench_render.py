"""Speed of the frame renderer and of its cache.

    python examples/bench_render.py [--frames 600] [--size 256]

Renders frames sampled from the shipped stylized demo target's rig (2,867 vertices) with the
camera fitted to its face, then renders them again through the content-hash cache.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.cache import Cache  # noqa: E402
from framework.dataset import sample_rig  # noqa: E402
from framework.io import load_character  # noqa: E402
from framework.pipeline import DEMO_TARGET  # noqa: E402
from framework.render import Camera, render_frames  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--size", type=int, default=256)
    a = ap.parse_args()
    ch = load_character(DEMO_TARGET)
    frames = sample_rig(ch, a.frames, seed=0).frames
    cam = Camera.fit_face(ch.neutral, ch.landmarks, a.size)
    render_frames(frames[:2], ch.triangles, cam)             # open3d's first-call set-up
    with tempfile.TemporaryDirectory() as tmp:
        cache = Cache(tmp)
        t = time.perf_counter()
        render_frames(frames, ch.triangles, cam, cache=cache)
        first = time.perf_counter() - t
        t = time.perf_counter()
        render_frames(frames, ch.triangles, cam, cache=cache)
        second = time.perf_counter() - t
    print(f"{a.frames} frames of {ch.n_vertices} vertices / {len(ch.triangles)} triangles at {a.size}²: "
          f"{first:.1f} s ({a.frames / first:.0f} frames/s); again from the cache: {second:.2f} s")


if __name__ == "__main__":
    main()
