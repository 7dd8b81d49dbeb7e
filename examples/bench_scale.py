"""Peak memory and seconds per stage on a big target: ICT FaceKit's full head (26,719 vertices:
skin, mouth socket, teeth, eyes, lashes ...) whose only rig is a performance of 4,800 frames.

    python examples/bench_scale.py [--frames 4800] [--backends wrap deformation_transfer rig_dictionary rig_regions]
    python examples/bench_scale.py --big --backends rig_regions     # 105,569 vertices: runs, or says why not

Each backend runs ``run.py`` in its own process (the source is ICT's 11,248-vertex face and head
with its shapes); the table has each stage's peak resident memory (from the run's memory.json),
the process's peak (getrusage) and seconds. Needs ../shared/data. A benchmark, not a test.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
ICT = REPO.parent / "shared" / "data" / "ict-facekit" / "ict_facekit.npz"


def make_pair(folder: Path, frames: int, seed: int = 0) -> tuple[Path, Path]:
    from framework.io import save_character_npz
    from framework.synth import load_ict

    src = load_ict(ICT, face_head_only=True)
    src.name = "ict_face_head"
    tgt = load_ict(ICT, identity=3, face_head_only=False)
    rng = np.random.default_rng(seed)
    names = list(tgt.blendshapes)
    D = np.stack([tgt.blendshapes[n] - tgt.neutral for n in names])         # (K, V, 3)
    W = rng.uniform(0, 1, (frames, len(names))) * (rng.uniform(0, 1, (frames, len(names))) < 0.12)
    anim = np.empty((frames, tgt.n_vertices, 3), np.float32)
    for i in range(0, frames, 256):
        anim[i:i + 256] = tgt.neutral + np.tensordot(W[i:i + 256], D, axes=1)
    tgt.blendshapes, tgt.animation, tgt.name = {}, anim, "ict_full_head_performance"
    s, t = folder / "source.npz", folder / "target.npz"
    save_character_npz(src, s)
    save_character_npz(tgt, t)
    return s, t


def make_big(folder: Path) -> Path:
    """ICT's full head subdivided once (each triangle into four): 100k+ vertices, no rig; the
    original vertices come first, so ICT's landmark ids still hold."""
    import trimesh.remesh

    from framework.character import Character
    from framework.io import save_character_npz
    from framework.synth import load_ict

    ch = load_ict(ICT, identity=3, face_head_only=False)
    V, F = trimesh.remesh.subdivide(ch.neutral.astype(np.float64), ch.triangles)
    big = Character(name="ict_full_head_x4", neutral=V.astype(np.float32), polygons=F.astype(np.int32),
                    landmarks=ch.landmarks, units=ch.units).validate(check_mesh=False)
    p = folder / "big.npz"
    save_character_npz(big, p)
    return p


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=4800)
    ap.add_argument("--backends", nargs="+", default=["wrap", "deformation_transfer", "rig_dictionary", "rig_regions"])
    ap.add_argument("--big", action="store_true", help="instead: a 100k+-vertex target without rig or animation")
    args = sys.argv[1:]  # run.py overrides (KEY=VALUE) anywhere, the script's own options around them
    a = ap.parse_args([x for x in args if "=" not in x or x.startswith("--")])
    a.overrides = [x for x in args if "=" in x and not x.startswith("--")]
    work = Path(tempfile.mkdtemp(prefix="bench-scale-"))
    t = time.perf_counter()
    s, tg = make_pair(work, a.frames if not a.big else 1)
    if a.big:
        tg = make_big(work)
        print(f"target made in {time.perf_counter() - t:.0f} s: ICT full head subdivided, no rig", flush=True)
    else:
        print(f"pair made in {time.perf_counter() - t:.0f} s: target 26,719 vertices x {a.frames} frames "
              f"({tg.stat().st_size / 2**30:.2f} GiB on disk)", flush=True)
    rows = []
    for b in a.backends:
        out = work / b
        t = time.perf_counter()
        p = subprocess.Popen([sys.executable, str(REPO / "run.py"), f"source.path={s}", f"target.path={tg}",
                              f"output_dir={out}", f"backend={b}", "tracking=none", *a.overrides], cwd=REPO,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _, err = p.communicate()
        secs = time.perf_counter() - t
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # MB, max over children so far
        if p.returncode != 0:
            print(f"{b}: failed ({p.returncode}): {err.strip().splitlines()[-1:]}", flush=True)
            rows.append((b, None, None, secs))
            continue
        mem = json.loads((out / "memory.json").read_text())["peak_resident_mb"]
        secs_by = json.loads((out / "timings.json").read_text())
        rows.append((b, {k: v for k, v in mem.items() if "/" not in k}, peak, secs))
        print(f"{b}: {secs:.0f} s, peak {max(mem.values()):.0f} MB  " +
              ", ".join(f"{k} {v:.0f}" for k, v in mem.items() if "/" not in k), flush=True)
        inner = [k for k in mem if k.startswith("transfer/")]
        if inner:  # the backend's own stages (latent: frames, extractors, mining, ...)
            print("  transfer stages: " + ", ".join(f"{k[9:]} {mem[k]:.0f} MB {secs_by.get(k, 0):.0f} s"
                                                    for k in inner), flush=True)
    stages = ["load", "landmarks", "parts", "transfer", "evaluate", "write", "picture"]
    print("\n| backend | seconds | " + " | ".join(f"{s} MB" for s in stages) + " | peak MB |")
    print("|---|---|" + "---|" * (len(stages) + 1))
    for b, mem, peak, secs in rows:
        if mem is None:
            print(f"| {b} | {secs:.0f} | failed |")
            continue
        print(f"| {b} | {secs:.0f} | " + " | ".join(f"{mem.get(s, 0):.0f}" for s in stages) + f" | {max(mem.values()):.0f} |")


if __name__ == "__main__":
    main()
