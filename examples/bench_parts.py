"""Whole heads: error per kind of part (skin, jaw, eye) with the parts stage on and off.

    python examples/bench_parts.py [--backends deformation_transfer wrap rig_regions]

Two targets from ICT FaceKit's full head (a stylized identity, never the source):
- ``glb``: a multi-mesh avatar (``Head``, ``Teeth``, ``GumsTongue``, ``EyeLeft``, ``EyeRight``,
  eye blends), scored against ``truth.glb`` (framework.benchmark.make_multipart_case: ICT's own
  expressions on every mesh; its eyes' eyeLook* made at 25 degrees, since ICT turns no eyeball);
- ``one mesh``: the same head as one mesh (its pieces inside it), scored against ICT's own shapes
  as they are (whose eyeballs never turn: eyeLook* there rewards leaving the eyes still).

Each backend runs ``run.py`` with ``parts=auto`` (the default) and ``parts=off``; the table has
the per-shape mean relative error on the skin, on the lower teeth + gums + tongue over jaw*,
and on the eyes over eyeLook*, with the global error beside the mean. Needs ../shared/data.
A benchmark, not a test.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
ICT = REPO.parent / "shared" / "data" / "ict-facekit" / "ict_facekit.npz"


def one_mesh_case(root: Path, glb_case: Path, identity: int = 11, preset: str = "big_eyes") -> Path:
    from framework.io import save_character_npz
    from framework.synth import apply_warp, load_ict, stylization_warp

    ch = load_ict(ICT, identity=identity, face_head_only=False)
    ch = apply_warp(ch, stylization_warp(ch.neutral, ch.landmarks, preset), name="ict_full_one_mesh")
    d = root / "ict_full_one_mesh"
    d.mkdir(parents=True, exist_ok=True)
    save_character_npz(ch, d / "truth.npz")
    save_character_npz(ch.replace(blendshapes={}), d / "target.npz")
    (d / "source").symlink_to(glb_case / "source")
    return d


def scores(out: Path, target_path: Path, truth_path: Path) -> dict:
    """Per kind: (rel_mean, rel_global, n) from the run folder, the same numbers with parts=off
    computed here from its OBJs (the parts stage did not run, so it scored nothing per kind)."""
    from framework.io import load_character, load_shapes
    from framework.parts import PartsResult, find_parts, mesh_truth_of, score_parts

    m = json.loads((out / "metrics.json").read_text())
    if m.get("part_scores"):
        return {k: (v["rel_mean"], v["rel_global"], v["n_shapes"], max(x["rel"] for x in v["per_shape"].values()))
                for k, v in m["part_scores"].items()}
    target = load_character(target_path)
    truth = load_shapes(truth_path, target)
    shapes = {n: load_character(out / "blendshapes" / f"{n}.obj").neutral for n in m["shapes"]}
    head = find_parts(target)
    still = {mm.name: {n: mm.neutral for n in shapes} for mm in target.meshes}  # other meshes: no shapes
    s = score_parts(PartsResult(head, still, {}, {}), shapes, truth, mesh_truth_of(truth_path, target))
    return {k: (v["rel_mean"], v["rel_global"], v["n_shapes"], max(x["rel"] for x in v["per_shape"].values()))
            for k, v in s.items()}


def oracle_scores(case: Path) -> dict:
    """The parts' rules fed the true skin shapes: what they make of a perfect skin transfer."""
    from framework.io import load_character, load_shapes
    from framework.parts import PartsResult, find_parts, mesh_truth_of, move_parts, score_parts

    target = load_character(case / "target")
    truth = load_shapes(case / "truth", target)
    head = find_parts(target)
    full, meshes, rep = move_parts(head, truth)
    s = score_parts(PartsResult(head, meshes, rep, {}), full, truth, mesh_truth_of(case / "truth", target))
    return {k: (v["rel_mean"], v["rel_global"], v["n_shapes"], max(x["rel"] for x in v["per_shape"].values()))
            for k, v in s.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backends", nargs="+", default=["deformation_transfer", "wrap", "rig_regions"])
    a = ap.parse_args()
    from framework.benchmark import benchmark_source, make_multipart_case

    work = Path(tempfile.mkdtemp(prefix="bench-parts-"))
    glb = make_multipart_case(ICT, work, benchmark_source(ICT))
    one = one_mesh_case(work, glb)
    cases = {"glb": (glb / "source", glb / "target", glb / "truth"),
             "one mesh": (one / "source", one / "target.npz", one / "truth.npz")}
    oracle = oracle_scores(glb)
    print("| target | backend | parts | skin mean (global) | jaw* on teeth, gums, tongue: mean (max) | "
          "eyeLook* on the eyes: mean |")
    print("|---|---|---|---|---|---|")
    o = oracle
    print(f"| glb | (the true skin) | auto | 0 | {o['jaw'][0]:.3f} ({o['jaw'][3]:.3f}) | {o['eye'][0]:.3f} |", flush=True)
    for cname, (src, tgt, tru) in cases.items():
        for b in a.backends:
            for mode in ("auto", "off"):
                out = work / f"{cname.replace(' ', '_')}_{b}_{mode}"
                p = subprocess.run([sys.executable, str(REPO / "run.py"), f"source.path={src}", f"target.path={tgt}",
                                    f"target.groundtruth={tru}", f"output_dir={out}", f"backend={b}",
                                    f"parts={mode}", "tracking=none"], cwd=REPO, capture_output=True, text=True)
                if p.returncode:
                    print(f"| {cname} | {b} | {mode} | failed: {p.stderr.strip().splitlines()[-1:]} |", flush=True)
                    continue
                s = scores(out, tgt, tru)
                cell = lambda k, mx=False: "-" if k not in s else (  # noqa: E731
                    f"{s[k][0]:.3f} ({s[k][3]:.3f})" if mx else f"{s[k][0]:.3f} ({s[k][1]:.3f})")
                eye = "-" if "eye" not in s else f"{s['eye'][0]:.3f}"
                print(f"| {cname} | {b} | {mode} | {cell('skin')} | {cell('jaw', True)} | {eye} |", flush=True)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
