"""One benchmark case's target, written the ways exporters write heads, run from the command line.

    python examples/turned_heads.py [--case bench_cases/mpfb_hm08_vroid] [--backend rig_regions]
                                    [--no-landmarks] [--keep DIR]

The target (and its truth) are written in centimetres, moved off the origin and turned to each of
:data:`framework.orientation.FACINGS` (+Z with Y up as the benchmark has it; -Z as VRM 0.x; -Y and
+Y with Z up; along X); ``python run.py`` runs on each as a user would (``tracking=none``), with
the case's ``landmarks.json`` or, with ``--no-landmarks``, without it. Prints per facing what the run
said about the head's facing, the per-shape mean / global error / mean cosine and the seconds.
The errors should not depend on the facing (with the landmarks given they are the upright run's;
detected, they move with the detector's points, which shift with the render).
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework import orientation as O  # noqa: E402
from framework.benchmark import run_scored  # noqa: E402
from framework.io import load_character, write_obj  # noqa: E402
from framework.io.obj import read_obj  # noqa: E402

#: where the written head sits, in its file's centimetres
OFFSET = np.array([3.0, 150.0, -7.0], np.float32)


def write_turned(case: Path, folder: Path, R, landmarks: bool) -> tuple[Path, Path]:
    """The case's target and truth in cm, off the origin, turned by the inverse of ``R`` (so that
    ``R`` is what the run must find); returns (target folder, truth folder)."""
    back = None if R is None else R.T
    put = (lambda X: O.turn_points(np.asarray(X, np.float32) * 100.0, back) + OFFSET)  # noqa: E731
    tgt, truth = folder / "target", folder / "truth"
    (tgt / "rig").mkdir(parents=True)
    truth.mkdir()
    src = case / "target"
    m = read_obj(src / "neutral.obj")
    write_obj(tgt / "neutral.obj", put(m.vertices), m.polygons)
    for f in sorted((src / "rig").glob("*.obj")) if (src / "rig").is_dir() else []:
        write_obj(tgt / "rig" / f.name, put(read_obj(f, vertices_only=True).vertices), m.polygons)
    if (src / "animation.npz").exists():
        frames = np.load(src / "animation.npz")["frames"]
        np.savez(tgt / "animation.npz", frames=put(frames))
    for f in sorted((case / "truth").glob("*.obj")):
        write_obj(truth / f.name, put(read_obj(f, vertices_only=True).vertices), m.polygons)
    (tgt / "character.json").write_text(json.dumps({"units": "cm"}))
    if landmarks and (src / "landmarks.json").exists():
        shutil.copy(src / "landmarks.json", tgt / "landmarks.json")
    return tgt, truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default=str(REPO / "bench_cases" / "mpfb_hm08_vroid"))
    ap.add_argument("--backend", default="rig_regions")
    ap.add_argument("--no-landmarks", action="store_true", help="leave the case's landmarks.json out")
    ap.add_argument("--keep", help="write the turned cases and runs here (default: a temporary folder)")
    args = ap.parse_args()
    case = Path(args.case)
    if not (case / "target" / "neutral.obj").exists():
        sys.exit(f"turned_heads: {case}: no target/neutral.obj (build the cases: python examples/benchmark.py)")
    load_character(case / "target")   # a case that cannot be read says so here, once
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="turned_heads_"))
    print("| written facing | the run said | per-shape mean / global / cosine | seconds |\n|---|---|---|---|")
    for k, R in enumerate(O.FACINGS):
        R = None if np.array_equal(R, np.eye(3)) else R
        folder = root / f"facing{k}"
        if folder.exists():
            shutil.rmtree(folder)
        tgt, truth = write_turned(case, folder, R, not args.no_landmarks)
        t0 = time.time()
        m, p = run_scored(case, tgt, folder / "out", f"backend={args.backend}", truth=truth)
        secs = time.time() - t0
        said = re.search(r"(faces [^ ]+ with [XYZ] up \([^)]*\))", p.stdout)
        if m is None:
            print(f"| {O.describe(O.FACINGS[k])} | failed: {p.stderr.strip().splitlines()[-1][:160]} | - | {secs:.0f} |")
            continue
        s = m["summary"]["all"]
        print(f"| {O.describe(O.FACINGS[k])} | {said.group(1) if said else 'nothing (upright)'} | "
              f"{s['rel_mean']:.3f} / {s['rel_global']:.3f} / {s['cos_mean']:.3f} | {secs:.0f} |", flush=True)
    if not args.keep:
        shutil.rmtree(root)


if __name__ == "__main__":
    main()
