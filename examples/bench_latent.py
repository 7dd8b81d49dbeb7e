"""Seconds per stage, peak memory and error of the learned pipeline on targets of about 2k, 6k,
11k and 26k vertices (issue 11's speed table).

    python examples/bench_latent.py [--sizes 2k 6k 11k 26k] [--variants "vae+mlp" ...] [--frames 1000]
                                    [--set extractor.epochs=8 ...] [--again]

The source is ICT FaceKit's 11,248-vertex face and head with its shapes (what a user points the
tool at). Targets: a stylized ICT identity that no benchmark case and no tuning used (``anime``
warp of identity 73 by default: ``--identity``, ``--preset``) remeshed to about 2k and 6k
vertices, its face and head (11,248) and its full head (26,719: mouth, teeth, eyes), each with a 1,000-frame performance of its own (sparse random mixes of its shapes) and its true
shapes for scoring. Each variant runs ``run.py`` in its own process; the table has the run's
seconds per latent stage (timings.json), the process's peak resident memory (getrusage), the
per-shape mean relative error and, beside it, deformation transfer's. Each target's runs share a cache
of their own (a temporary folder, empty at the start: the first run of a pair fits both latent
spaces); ``--again`` runs each learned variant a second time on the same pair, its row marked
"again", where the extractors' fits, the pairs and the converter come from that cache (the same
shapes, bit for bit). Needs
../shared/data. A benchmark, not a test.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
ICT = REPO.parent / "shared" / "data" / "ict-facekit" / "ict_facekit.npz"

#: target size -> remesh edge (share of ICT's mean edge; None: ICT's own mesh) and region
SIZES = {"2k": (1.05, True), "6k": (0.55, True), "11k": (None, True), "26k": (None, False)}
VARIANTS = {
    "deformation_transfer": ["backend=deformation_transfer"],
    "vae+mlp": ["extractor=vae", "converter=mlp"],
    "pca+mlp": ["extractor=pca", "converter=mlp"],
    "pca+rbf": ["extractor=pca", "converter=rbf"],
}
STAGES = ("frames", "extractor_source", "extractor_target", "mining", "converter", "generate", "geometric", "diagnostics")


def make_case(folder: Path, size: str, frames: int, seed: int = 0, identity: int = 73, preset: str = "anime") -> Path:
    """source/, target/ (neutral, landmarks, animation) and truth/ under ``folder``."""
    from framework.io import save_character_folder, write_obj
    from framework.synth import apply_warp, load_ict, remesh, stylization_warp

    edge, face_only = SIZES[size]
    case = folder / size
    src = load_ict(ICT, face_head_only=True)
    src.name = "ict_face_head"
    ident = load_ict(ICT, identity=identity, face_head_only=face_only)
    styl = apply_warp(ident, stylization_warp(ident.neutral, ident.landmarks, preset), name=f"{preset}_{size}")
    tgt = remesh(styl, edge, name=f"{preset}_{size}")[0] if edge else styl
    names = list(tgt.blendshapes)
    D = np.stack([tgt.blendshapes[n] - tgt.neutral for n in names])
    rng = np.random.default_rng(seed)
    W = rng.uniform(0, 1, (frames, len(names))) * (rng.uniform(0, 1, (frames, len(names))) < 0.12)
    anim = (tgt.neutral[None] + np.tensordot(W, D, axes=1)).astype(np.float32)
    save_character_folder(src, case / "source")
    save_character_folder(tgt.replace(blendshapes={}, rig={}, animation=anim), case / "target", blendshapes=False)
    (case / "truth").mkdir(exist_ok=True)
    for n in names:
        write_obj(case / "truth" / f"{n}.obj", tgt.blendshapes[n], tgt.polygons)
    return case


def run_one(case: Path, overrides: list[str], out: Path) -> dict:
    t0 = time.perf_counter()
    cmd = [sys.executable, "-c",
           "import resource, runpy, sys; sys.argv = ['run.py'] + sys.argv[1:]; "
           "exec(\"try:\\n runpy.run_path('run.py', run_name='__main__')\\nfinally:\\n "
           "print('PEAK_KB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\")",
           f"source.path={case / 'source'}", f"target.path={case / 'target'}",
           f"target.groundtruth={case / 'truth'}", f"output_dir={out}", "tracking=none", *overrides]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env={"TQDM_DISABLE": "1", **__import__("os").environ})
    wall = time.perf_counter() - t0
    peak = [int(line.split()[1]) for line in p.stderr.splitlines() if line.startswith("PEAK_KB")]
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}", "wall": wall}
    m = json.loads((out / "metrics.json").read_text())
    t = json.loads((out / "timings.json").read_text())
    return {"wall": wall, "peak_mb": peak[0] / 1024 if peak else float("nan"), "rel_mean": m["summary"]["all"]["rel_mean"],
            "stages": {k: t.get(f"transfer/{k}") for k in STAGES}, "transfer": t.get("transfer")}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    ap.add_argument("--variants", nargs="+", default=["deformation_transfer", "vae+mlp"], choices=list(VARIANTS))
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--identity", type=int, default=73, help="ICT identity seed of the target")
    ap.add_argument("--preset", default="anime", help="stylization (framework.synth.STYLE_PRESETS)")
    ap.add_argument("--set", nargs="*", default=[], help="extra overrides for the latent runs")
    ap.add_argument("--again", action="store_true",
                    help="run each learned variant twice: the second from the first's cached extractor fits")
    a = ap.parse_args()
    rows = ["| target | vertices | variant | mean rel. error | run s | " + " | ".join(STAGES) + " | peak MB |",
            "|---|---|---|---|---|" + "---|" * len(STAGES) + "---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for size in a.sizes:
            case = make_case(Path(tmp), size, a.frames, identity=a.identity, preset=a.preset)
            from framework.io import load_character
            nv = load_character(case / "target").n_vertices
            runs = [(v, "") for v in a.variants]
            if a.again:
                runs += [(v, " (again)") for v in a.variants if v != "deformation_transfer"]
            for v, again in runs:
                extra = a.set if v != "deformation_transfer" else []
                out = Path(tmp) / size / f"out_{v}{'_again' if again else ''}"
                r = run_one(case, VARIANTS[v] + extra + [f"cache_dir={Path(tmp) / size / 'cache'}"], out)
                label = v + again
                if "error" in r:
                    rows.append(f"| {size} | {nv} | {label} | {r['error']} | {r['wall']:.0f} |" + " |" * len(STAGES) + " |")
                else:
                    st = " | ".join("" if r["stages"][k] is None else f"{r['stages'][k]:.1f}" for k in STAGES)
                    rows.append(f"| {size} | {nv} | {label} | {r['rel_mean']:.3f} | {r['wall']:.0f} | {st} | {r['peak_mb']:.0f} |")
                print(rows[-1], flush=True)
    print("\n".join(rows))


if __name__ == "__main__":
    main()
