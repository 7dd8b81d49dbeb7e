"""Build the demo pair that ships in the package (framework/data/) from ../shared/data.

    python examples/build_demo_data.py [--shared ../shared/data] [--out framework/data]

- demo_source_ict.npz: ICT FaceKit's generic head, face + head-and-neck region, remeshed to a few
  thousand vertices, with its 51 ARKit shapes and 68 landmarks (MIT, USC ICT).
- demo_target_stylized.npz: an ICT identity with a stylization warp (bigger eyes, smaller nose,
  shorter jaw), remeshed to another topology, carrying a hidden rig (shuffled, renamed,
  rescaled controllers) and its landmarks: the embedded default target of ``python run.py``.
- demo_target_groundtruth.npz: the target's true ARKit shapes, to score results.
Offsets are stored as float16 to keep the package small.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from framework.io import save_character_npz
from framework.synth import load_ict, make_stylized_target, remesh

HERE = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shared", default=str(HERE.parent / "shared" / "data"))
    ap.add_argument("--out", default=str(HERE / "framework" / "data"))
    ap.add_argument("--source-edge", type=float, default=0.95, help="source edge length (cm)")
    ap.add_argument("--target-edge", type=float, default=0.85, help="target edge length (cm)")
    args = ap.parse_args()
    ict = Path(args.shared) / "ict-facekit" / "ict_facekit.npz"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    src, _ = remesh(load_ict(ict), args.source_edge, name="ict_source")
    save_character_npz(src, out / "demo_source_ict.npz", dtype=np.float16)
    print(f"source: {src.n_vertices} vertices, {len(src.polygons)} faces, {len(src.blendshapes)} shapes")

    tgt, gt = make_stylized_target(ict, identity_seed=7, preset="anime", edge_length=args.target_edge)
    tgt = tgt.replace(name="stylized_demo")
    save_character_npz(tgt, out / "demo_target_stylized.npz", dtype=np.float16)
    gt_ch = tgt.replace(rig={}, blendshapes=gt)
    save_character_npz(gt_ch, out / "demo_target_groundtruth.npz", dtype=np.float16)
    print(f"target: {tgt.n_vertices} vertices, {len(tgt.polygons)} faces, {len(tgt.rig)} rig controllers")
    shutil.copy(Path(args.shared) / "ict-facekit" / "LICENSE", out / "LICENSE-ICT-FaceKit.txt")
    for f in sorted(out.glob("*.npz")):
        print(f"{f.name}: {f.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
