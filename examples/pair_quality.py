"""How right are mined pairs? Pair accuracy on the benchmark cases, where both rigs are known.

    python examples/pair_quality.py [--cases bench_cases] [--frames 1000] [--miners landmark ...]
                                    [--picture examples/images/pairs.png]

A pair (source frame i, target frame j) is scored by the relative error of the expression it
claims to share: |w_s(i) - w_t(j)| / |w_s(i)| over ARKit weights (the source's sampled weights,
the target's hidden-rig weights with their amplitudes), and by geometry: |X_j - T(w_s(i))| /
|T(w_s(i)) - N|, T the target's true shapes mixed by the source frame's weights (the only score
for a miner that makes its target poses, ``transfer``). Printed beside it: the best any pair
could do within the target's frames (oracle by weights) and random pairs. ``--picture`` draws,
for the first case, the same six source frames beside the target frame each miner paired them with.

``--looks grey painted`` runs each miner on grey renders (the benchmark's heads have no
materials) and on "painted" ones: a base-colour texture made here from each head's landmarks
(skin, red lips, dark brows and lash lines, on frontal-projection UVs) and two eyeballs (white,
dark iris) behind the lids, as an artist's textured head with eyes would render; the emotion
miner's renders then go through the textured path (framework.render.Look).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.dataset import sample_rig  # noqa: E402
from framework.interfaces import FrameSet  # noqa: E402
from framework.io import load_character, load_shapes  # noqa: E402
from framework.registry import create, get, load_plugins  # noqa: E402


def relative_weight_error(Ws: np.ndarray, Wt: np.ndarray) -> np.ndarray:
    return np.linalg.norm(Ws - Wt, axis=1) / np.maximum(np.linalg.norm(Ws, axis=1), 1e-9)


def geometric_pair_error(poses: np.ndarray, Ws: np.ndarray, names: list[str], truth: dict,
                         neutral: np.ndarray) -> np.ndarray:
    """|pose - T(w)| / |T(w) - N| per pair: T(w) is the target's true pose for the source frame's
    ARKit weights w (its true shapes mixed by them), for pairs found or made alike."""
    G = np.stack([truth[n] - neutral for n in names]).astype(np.float64)       # (K, V, 3)
    T = np.tensordot(Ws, G, axes=1)                                           # (M, V, 3) true motion
    return np.linalg.norm(poses - neutral - T, axis=(1, 2)) / np.maximum(np.linalg.norm(T, axis=(1, 2)), 1e-12)


def main() -> None:
    load_plugins()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--frames", type=int, default=1000, help="source frames sampled from its blendshapes")
    ap.add_argument("--miners", nargs="+", default=["landmark", "landmark:normalize=scale"],
                    help="miner names, optionally with ':key=value,...' arguments")
    ap.add_argument("--picture", default=None, help="PNG of six source frames and each miner's target frames")
    ap.add_argument("--looks", nargs="+", default=["grey"], choices=["grey", "painted"])
    ap.add_argument("--only", nargs="*", default=None, help="case names to run (default: every case)")
    a = ap.parse_args()
    shown = {}
    rows = ["| case | miner | pairs | pair error by weights (median) | oracle (median) | random (median) "
            "| pair error by geometry (median) |",
            "|---|---|---|---|---|---|---|"]
    for case in sorted(p for p in Path(a.cases).glob("*") if (p / "truth_weights.npz").exists()):
        if a.only and case.name not in a.only:
            continue
        src0, tgt0 = load_character(case / "source"), load_character(case / "target")
        src, tgt = src0, tgt0
        tw = np.load(case / "truth_weights.npz")
        truth = load_shapes(case / "truth", tgt)
        ds = sample_rig(src, a.frames, seed=0, shapes="blendshapes")
        names = [n for n in tw["names"].tolist() if n in ds.names]
        Ws = ds.weights[:, [ds.names.index(n) for n in names]]
        Wt = tw["weights"][:, [tw["names"].tolist().index(n) for n in names]]
        moving = np.linalg.norm(Ws, axis=1) > 0
        d = np.linalg.norm(Ws[:, None] - Wt[None], axis=2) / np.maximum(np.linalg.norm(Ws, axis=1), 1e-9)[:, None]
        oracle = np.median(d.min(1)[moving])
        rnd = np.median(relative_weight_error(Ws[moving], Wt[np.random.default_rng(0).integers(0, len(Wt), moving.sum())]))
        for spec, look in [(m, k) for k in a.looks for m in a.miners if k == a.looks[0] or renders(m)]:
            src, tgt = (src0, tgt0) if look == "grey" else (painted(src0), painted(tgt0))
            name, _, args = spec.partition(":")
            # values as YAML reads them, as on the command line of run.py (top_k=300 is an int)
            kw = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.split(","))} if args else {}
            pairs = create("miner", name, **kw).mine(FrameSet(src, ds.frames), FrameSet(tgt, tgt.animation))
            keep = moving[pairs.source]
            made = pairs.target_frames is not None  # poses the miner made have no weights of the target's rig
            err = "-" if made else f"{np.median(relative_weight_error(Ws[pairs.source[keep]], Wt[pairs.target[keep]])):.2f}"
            poses = pairs.target_frames if made else tgt.animation
            geo = np.median(geometric_pair_error(poses[pairs.target[keep]], Ws[pairs.source[keep]], names, truth, tgt.neutral))
            classes = {k: v for k, v in pairs.report.items() if k.startswith("emotion_top_class_counts")}
            shown_look = f" ({look})" if renders(spec) else ""
            rows.append(f"| {case.name} | {spec}{shown_look} | {len(pairs)} | {err} | {oracle:.2f} | {rnd:.2f} | {geo:.2f} |"
                        + (f" top classes {list(classes.values())}" if classes else ""))
            if a.picture and (not shown or shown["case"] == case.name):
                shown.update(case=case.name, src=src, tgt=tgt, frames=ds.frames, Ws=Ws, Wt=Wt)
                shown.setdefault("pairs", {})[spec] = pairs
            print(rows[-1], flush=True)
    print("\n".join(rows))
    if a.picture and shown:
        pairs_picture(shown, a.picture)


def renders(spec: str) -> bool:
    """Whether the miner ``name[:args]`` looks at renders (it names the face-model outputs it reads)."""
    return bool(getattr(get("miner", spec.partition(":")[0]), "outputs", ()))


def painted(ch):
    """``ch`` with a landmark-made base-colour texture and two eyeballs (see the module docstring)."""
    import trimesh
    from PIL import Image, ImageDraw

    from framework.appearance import Appearance, Material, Piece

    V = ch.neutral.astype(np.float64)
    lo, hi = V[:, :2].min(0), V[:, :2].max(0)
    uv = ((V[:, :2] - lo) / (hi - lo)).astype(np.float32)
    size = 1024
    L = V[ch.landmarks]
    px = lambda ids: [(float(u * size), float((1 - v) * size)) for u, v in (L[ids, :2] - lo) / (hi - lo)]  # noqa: E731
    im = Image.new("RGB", (size, size), (238, 200, 178))
    d = ImageDraw.Draw(im)
    eye_w = float(np.linalg.norm(L[39] - L[36]) / (hi - lo)[0] * size)
    d.polygon(px(range(48, 60)), fill=(196, 72, 82))                       # lips
    for brow in (range(17, 22), range(22, 27)):
        d.line(px(brow), fill=(70, 45, 35), width=max(2, int(0.22 * eye_w)), joint="curve")
    for eye in (range(36, 42), range(42, 48)):
        d.line(px(list(eye) + [eye[0]]), fill=(30, 20, 20), width=max(2, int(0.08 * eye_w)))
    pieces, mats = [], [Material("skin", np.ones(3, np.float32), np.asarray(im)),
                        Material("sclera", np.array([0.97, 0.97, 0.97], np.float32)),
                        Material("iris", np.array([0.18, 0.12, 0.08], np.float32))]
    for side, eye in (("EyeRight", range(36, 42)), ("EyeLeft", range(42, 48))):
        c = L[eye].mean(0)
        r = 0.55 * float(np.linalg.norm(L[eye[3]] - L[eye[0]]))
        s = trimesh.creation.icosphere(subdivisions=3, radius=r)
        P = np.asarray(s.vertices) + c - [0, 0, 0.75 * r]
        T = np.asarray(s.faces)
        front = (np.asarray(s.vertices)[T].mean(1) @ [0, 0, 1]) / r > 0.8  # the iris: a cap facing +Z
        pieces.append(Piece(side, P.astype(np.float32), T.astype(np.int32), None, np.where(front, 2, 1)))
    look = Appearance(mats, np.zeros(len(ch.polygons), np.int32), pieces)
    return ch.replace(texcoords=uv, face_texcoords=ch.polygons, appearance=look)


def pairs_picture(shown: dict, path: str, n: int = 6) -> None:
    """Rows: six source frames, then per miner the target frame it paired with each (and the
    pair's weight error)."""
    from framework.cache import Cache
    from framework.render import Camera, grid_image, render_frames

    common = None
    for p in shown["pairs"].values():
        ids = set(p.source.tolist())
        common = ids if common is None else common & ids
    moving = [i for i in sorted(common) if np.linalg.norm(shown["Ws"][i]) > 0]
    pick = [moving[k] for k in np.linspace(0, len(moving) - 1, n).astype(int)]
    src, tgt = shown["src"], shown["tgt"]
    cs = Camera.fit_face(src.neutral, src.landmarks, 160)
    ct = Camera.fit_face(tgt.neutral, tgt.landmarks, 160)
    grey = lambda im: np.repeat(im[..., None], 3, -1)  # noqa: E731
    cells = [[grey(im) for im in render_frames(shown["frames"][pick], src.triangles, cs, cache=Cache())]]
    labels, errs = ["source frame"], []
    for spec, p in shown["pairs"].items():
        j = [int(p.target[np.nonzero(p.source == i)[0][0]]) for i in pick]
        cells.append([grey(im) for im in render_frames(tgt.animation[j], tgt.triangles, ct, cache=Cache())])
        labels.append(spec.split(":")[0][:15])
        errs.append(relative_weight_error(shown["Ws"][pick], shown["Wt"][j]))
    im = grid_image(cells, labels, [f"frame {i}" for i in pick],
                    title=f"{shown['case']}: source frames and the target frames each miner paired them with "
                          f"(number: relative weight error of the pair)",
                    notes=[[None] * n] + [[f"{v:.2f}" for v in e] for e in errs])
    im.save(path)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
