"""Scored benchmark cases: stylized ICT identities (synthetic) and the MPFB hm08 head (artist-made).

Each case is a folder with ``source/``, ``target/`` (character folders) and ``truth/`` (one
``<arkitName>.obj`` per ground-truth shape), so that any backend runs on it through the CLI
exactly as a user would::

    python run.py source.path=CASE/source target.path=CASE/target target.groundtruth=CASE/truth

The target brings only its neutral, its landmarks and its own rig or animation; its ARKit
shapes are never in ``target/``. Rig kinds (``case.json``: ``rig``, ``given``):

- ``full`` (``ict_anime``, ``mpfb_hm08``): an animation made by a hidden rig of 51 renamed,
  rescaled ARKit-like controllers, the easy case that real characters never have;
- ``vrchat`` / ``vroid`` (``ict_anime_vrchat``, ...): the rig real characters ship with
  (:mod:`framework.rigs`: 15 visemes and blinks; VRoid's whole-face emotions, eye close both /
  left / right, vowels ...), given as ``rig/<controller>.obj``; on the synthetic cases the truth
  carries a style of its own first (:func:`framework.rigs.style_shapes`: a wider jaw, a higher
  smile), which the rig carries and a plain transfer misses; MPFB keeps its artist's shapes;
- ``vrchat_anim`` / ``vroid_anim``: only a performance made with that rig (``animation.npz``);
- ``mmd`` / ``mmd_anim``, only where asked (``rigs=("mmd",)``): MMD's Japanese-named morphs, a
  third kind that no rule of any backend was chosen on.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .character import Character
from .dataset import sample_rig
from .io import load_character, save_character_folder, write_objs
from .rigs import JITTER, RIG_RECIPES, realistic_rig, style_shapes
from .synth import apply_warp, arkit_weights, hidden_rig, load_ict, remesh, stylization_warp


@dataclass
class CaseSpec:
    """A synthetic case: ICT identity ``identity`` warped by ``preset``, remeshed at ``edge``."""

    name: str
    identity: int
    preset: str
    edge: float = 0.85


#: the default synthetic cases (four presets, four identities)
ICT_CASES = (
    CaseSpec("ict_big_eyes", identity=11, preset="big_eyes"),
    CaseSpec("ict_anime", identity=23, preset="anime", edge=0.8),
    CaseSpec("ict_cartoon", identity=37, preset="cartoon", edge=0.9),
    CaseSpec("ict_chibi", identity=41, preset="chibi"),
)

#: held-out synthetic cases that no default was tuned on: other identities, two proportions the
#: default cases lack (a wide mouth; small eyes on a heavy jaw), other mesh densities; built with
#: wider artist sizes (``HELDOUT_JITTER``) by ``build_cases(..., cases=HELDOUT_CASES, jitter=...)``
HELDOUT_CASES = (
    CaseSpec("ho_wide_mouth", identity=5, preset="wide_mouth", edge=0.9),
    CaseSpec("ho_brute", identity=63, preset="brute", edge=0.8),
    CaseSpec("ho_anime", identity=77, preset="anime", edge=0.75),
    CaseSpec("ho_chibi", identity=88, preset="chibi", edge=0.95),
)

#: the held-out rigs' spread of recipe weights (the default cases: :data:`framework.rigs.JITTER`)
HELDOUT_JITTER = 0.35

#: a third synthetic set, made after every rule of ``rig_regions`` had been chosen and tried on none
#: of them: four identities of neither set above, presets in other pairings and densities, and its
#: own random draws (``FRESH_SEED``: the style's gains, the rigs' artist sizes, the animations);
#: ``build_cases(..., cases=FRESH_CASES, jitter=FRESH_JITTER, seed=FRESH_SEED)``
FRESH_CASES = (
    CaseSpec("fr_big_eyes", identity=2, preset="big_eyes", edge=0.95),
    CaseSpec("fr_cartoon", identity=49, preset="cartoon", edge=0.8),
    CaseSpec("fr_wide_mouth", identity=71, preset="wide_mouth", edge=0.85),
    CaseSpec("fr_brute", identity=95, preset="brute", edge=0.9),
)

#: the fresh set's spread of recipe weights, between the default and the held-out sets'
FRESH_JITTER = 0.3

#: the fresh set's seed (the other sets: 0)
FRESH_SEED = 1000

#: the three sets by name: what :func:`build_cases` builds each with
SETS: dict[str, dict] = {
    "bench": {},
    "heldout": dict(cases=HELDOUT_CASES, mpfb=False, jitter=HELDOUT_JITTER),
    "fresh": dict(cases=FRESH_CASES, mpfb=False, jitter=FRESH_JITTER, seed=FRESH_SEED),
}


def write_case(root: Path, source: Character, target: Character, truth: dict[str, np.ndarray],
               info: dict) -> Path:
    """A case folder: source/, target/ (its ARKit shapes left out), truth/*.obj and case.json."""
    root.mkdir(parents=True, exist_ok=True)
    save_character_folder(source, root / "source")
    save_character_folder(target, root / "target", blendshapes=False)
    tdir = root / "truth"
    tdir.mkdir(exist_ok=True)
    write_objs({tdir / f"{n}.obj": (x, "") for n, x in truth.items()}, target.polygons)
    (root / "case.json").write_text(json.dumps(info, indent=1))
    return root


def variant_parser(doc: str, out_help: str, names_help: str):
    """The command line of a script that copies benchmark cases as variants (``examples/add_fangs.py``,
    ``cut_rigs.py``, ``add_body.py``): its description (``doc``'s first paragraph), ``--cases``,
    ``--out`` and the case names; the script adds its own options."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--cases", required=True, help="folder of benchmark cases (examples/benchmark.py)")
    ap.add_argument("--out", required=True, help=out_help)
    ap.add_argument("names", nargs="+", help=names_help)
    return ap


def copy_case(case: Path, dst: Path, target: Character, **info) -> Path:
    """The case folder ``case`` copied to ``dst`` (replaced) with ``target`` as its target and
    ``info`` added to its case.json; source and truth as they are (a variant of a case, e.g.
    ``examples/add_fangs.py``, ``examples/cut_rigs.py``)."""
    import shutil

    case, dst = Path(case), Path(dst)
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(case, dst, ignore=shutil.ignore_patterns("target"))
    save_character_folder(target, dst / "target")
    meta = json.loads((case / "case.json").read_text())
    (dst / "case.json").write_text(json.dumps({**meta, **info}, indent=1))
    return dst


def performance_args(doc: str, backends: list[str], out: str, argv=None):
    """The command line of a script that gives a case's target only performances of its rig
    (``examples/head_motion.py``, ``smooth_performances.py``): ``--case``, ``--backends``, ``--out``.
    Returns (the parsed arguments, the case's target); a target without a rig (``rig/*.obj``) to
    make performances of is a usage error (one line, exit status 2)."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--case", default="bench_cases/ict_anime_vroid", help="a benchmark case folder with a rig")
    ap.add_argument("--backends", nargs="+", default=backends)
    ap.add_argument("--out", default=out)
    args = ap.parse_args(argv)
    tgt = load_character(Path(args.case) / "target")
    if not tgt.rig:
        ap.error(f"{Path(args.case) / 'target'} has no rig/ to make a performance of")
    return args, tgt


def with_performance(case: Path, dst: Path, frames: np.ndarray) -> Path:
    """The target folder of ``case`` copied to ``dst`` (replaced) with no rig and ``frames`` (F, V, 3)
    as its animation: a target given only a performance (``examples/head_motion.py``,
    ``examples/smooth_performances.py``). Its files (neutral, landmarks, character.json) as they are."""
    import shutil

    src, dst = Path(case) / "target", Path(dst)
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for f in src.iterdir():
        if f.is_file() and f.name != "animation.npz":
            shutil.copy(f, dst / f.name)
    np.savez(dst / "animation.npz", frames=np.asarray(frames, np.float32))
    return dst


def run_scored(case: Path, target: Path, out: Path, *overrides: str, truth: Path | None = None):
    """``python run.py`` as a user types it on the source of ``case`` and ``target`` (a variant of
    its target), scored against ``truth`` (default: the case's), ``tracking=none`` and
    ``overrides`` added; the checkout's run.py, as ``blendforge batch`` runs it. Returns the run's
    metrics.json (None where it failed) and the finished process."""
    import subprocess
    import sys

    repo = Path(__file__).resolve().parent.parent
    truth = Path(case) / "truth" if truth is None else truth
    p = subprocess.run([sys.executable, str(repo / "run.py"), f"source.path={Path(case) / 'source'}",
                        f"target.path={target}", f"target.groundtruth={truth}", f"output_dir={out}",
                        "tracking=none", *overrides], capture_output=True, text=True, cwd=repo)
    metrics = json.loads((Path(out) / "metrics.json").read_text()) if p.returncode == 0 else None
    return metrics, p


def on_a_body(ch: Character) -> tuple[Character, np.ndarray]:
    """``ch`` as the head of a whole figure in one mesh, as VRChat avatars' "Body" is: a torso with
    its neck (a cylinder 3 heads wide, 4 heads tall) under the head and two arms (cylinders) beside
    it, appended after the head's vertices (its ids, landmarks included, stay), still in every
    shape (blendshapes, rig, animation). Returns (the figure, (B, 3) the body's vertices, to append
    to shapes made elsewhere: a case's truth)."""
    V = ch.neutral.astype(np.float64)
    lo, hi = V.min(0), V.max(0)
    h, c = float(hi[1] - lo[1]), (lo + hi) / 2
    pts, tris = [], []

    def cylinder(x, y0, y1, r, along_x=False, nu=48, nv=24):
        u, w = np.meshgrid(np.linspace(0, 2 * np.pi, nu, endpoint=False), np.linspace(0, 1, nv))
        a, b = r * np.cos(u), y0 + (y1 - y0) * w
        P = np.stack([x + b, c[1] - 1.2 * h + a, c[2] + r * np.sin(u)] if along_x else
                     [x + a, b, c[2] + r * np.sin(u)], -1).reshape(-1, 3)
        off = len(V) + sum(len(p) for p in pts)
        for j in range(nv - 1):
            for i in range(nu):
                p, q = off + j * nu + i, off + j * nu + (i + 1) % nu
                tris.extend([[p, q, q + nu], [p, q + nu, p + nu]])
        pts.append(P)

    cylinder(c[0], lo[1] - 4 * h, lo[1] + 0.1 * h, 1.5 * h)                       # torso and neck
    cylinder(c[0] + 1.5 * h, 0.0, 2.5 * h, 0.3 * h, along_x=True)                # arms
    cylinder(c[0] - 4.0 * h, 0.0, 2.5 * h, 0.3 * h, along_x=True)
    body = np.concatenate(pts).astype(np.float32)

    def pad(S):
        return np.concatenate([np.asarray(S, np.float32), np.broadcast_to(body, S.shape[:-2] + body.shape)], -2)

    polys = np.concatenate([np.asarray(ch.triangles), np.array(tris)]).astype(np.int32)
    return ch.replace(neutral=pad(ch.neutral), polygons=polys, texcoords=None, face_texcoords=None, groups=[],
                      blendshapes={n: pad(x) for n, x in ch.blendshapes.items()},
                      rig={n: pad(x) for n, x in ch.rig.items()},
                      animation=None if ch.animation is None else pad(ch.animation),
                      meshes=[], file_mesh={}), body


def load_case(cases, name: str) -> tuple[Character, Character, dict[str, np.ndarray]]:
    """(source, target, truth) of the case ``name`` under the folder ``cases``; FileNotFoundError
    saying how to build it when it is not there."""
    from .io import load_character, load_shapes

    root = Path(cases) / name
    if not (root / "truth").is_dir():
        raise FileNotFoundError(f"{name}: no such case under {cases} (python examples/benchmark.py builds them)")
    target = load_character(root / "target")
    return load_character(root / "source"), target, load_shapes(root / "truth", target)


def named_cases(ap, cases, names):
    """(name, source, target, truth) of each case in ``names`` under ``cases``, one at a time, for
    the command line ``ap`` of a script (:func:`variant_parser`): a case that is not there ends it
    with ``ap.error``, saying how to build it."""
    for name in names:
        try:
            case = load_case(cases, name)
        except FileNotFoundError as e:
            ap.error(str(e))
        yield (name, *case)


#: the edge length (cm) the benchmark's source is remeshed to
SOURCE_EDGE = 0.95


def benchmark_source(ict_npz, edge: float = SOURCE_EDGE) -> Character:
    """The benchmark's source: ICT FaceKit's generic head (face + head region), remeshed."""
    src, _ = remesh(load_ict(ict_npz), edge, name="ict_source")
    return src


#: the realistic rig kinds of every case, besides the hidden full rig (``mmd``, the third kind of
#: :data:`framework.rigs.RIG_RECIPES`, only where asked: ``examples/benchmark.py --rigs mmd``)
RIG_KINDS = ("vrchat", "vroid")


def rig_index(kind: str) -> int:
    """A rig kind's place among :data:`framework.rigs.RIG_RECIPES` (an unknown kind after them): the
    tables' order, and the seed offset of its artist's sizes, so that each kind draws its own."""
    return list(RIG_RECIPES).index(kind) if kind in RIG_RECIPES else len(RIG_RECIPES)


def rig_kind(info: dict) -> str:
    """A case's rig as its ``case.json`` says: "full", "vroid (rig given)", "vrchat (animation only)" ..."""
    rig = info.get("rig", "full")
    return rig + ("" if rig == "full" else " (animation only)" if info.get("given") == "animation" else " (rig given)")


def make_ict_case(ict_npz, spec: CaseSpec, out: Path, source: Character, n_frames: int = 1200,
                  seed: int = 0, rigs=RIG_KINDS, jitter: float = JITTER) -> list[Path]:
    """Write one synthetic identity's cases: the full hidden rig, and per realistic rig kind
    the rig-given and the animation-only case (see the module docstring)."""
    ident = load_ict(ict_npz, identity=spec.identity)
    warp = stylization_warp(ident.neutral, ident.landmarks, spec.preset)
    styl = apply_warp(ident, warp, name=spec.name)
    target, _ = remesh(styl, spec.edge, name=spec.name)
    truth = dict(target.blendshapes)
    rigged, key = hidden_rig(target, seed=seed + spec.identity, return_key=True)
    ds = sample_rig(rigged, n_frames, seed=seed + 1, shapes="rig")
    tgt = target.replace(blendshapes={}, rig={}, animation=ds.frames)
    info = {"kind": "synthetic", "identity": spec.identity, "preset": spec.preset,
            "edge": spec.edge, "target_vertices": tgt.n_vertices, "frames": n_frames,
            "rig": "full", "given": "animation", "source": source.name}
    path = write_case(out / spec.name, source, tgt, truth, info)
    _write_weights(path, ds, key)
    styled = style_shapes(target.neutral, truth, seed=seed + spec.identity)
    info = dict(info, style="framework.rigs.style_shapes", jitter=jitter)
    return [path] + _realistic_cases(out, spec.name, source, target, styled, info, rigs, n_frames,
                                     seed + spec.identity, jitter)


def _realistic_cases(out: Path, name: str, source: Character, target: Character,
                     truth: dict[str, np.ndarray], info: dict, rigs, n_frames: int, seed: int,
                     jitter: float = JITTER) -> list[Path]:
    """Per rig kind: ``<name>_<kind>`` (rig given) and ``<name>_<kind>_anim`` (a performance)."""
    paths = []
    for kind in rigs:
        r = rig_index(kind)
        rigged, key = realistic_rig(target, truth, kind, seed=seed + 17 * r, jitter=jitter)
        rigged = rigged.replace(name=f"{name}_{kind}", animation=None)
        paths.append(write_case(out / f"{name}_{kind}", source, rigged, truth,
                                 dict(info, rig=kind, given="rig", controllers=len(rigged.rig))))
        ds = sample_rig(rigged, n_frames, seed=seed + 17 * r + 1, shapes="rig")
        anim = rigged.replace(name=f"{name}_{kind}_anim", rig={}, animation=ds.frames)
        p = write_case(out / f"{name}_{kind}_anim", source, anim, truth,
                        dict(info, rig=kind, given="animation"))
        _write_weights(p, ds, key)
        paths.append(p)
    return paths


def _write_weights(path: Path, ds, key: dict) -> None:
    """The ARKit weights of every target frame: what the benchmark knows and backends never see
    (``truth_weights.npz``: ``names``, ``weights`` (N, K)), for pair accuracy."""
    names, W = arkit_weights(ds.names, ds.weights, key)
    np.savez_compressed(path / "truth_weights.npz", names=np.array(names), weights=W)


def make_mpfb_case(mpfb_dir, out: Path, source: Character, n_frames: int = 1200, seed: int = 0,
                   rigs=RIG_KINDS) -> list[Path]:
    """Write the MPFB hm08 cases: a real head scored against its own artist-made ARKit shapes.

    Its animation is sampled from those shapes (its rig); its landmarks are the stored
    ``landmarks.json`` of the shared data (68 points placed once, automatically, checked by eye).
    The realistic rigs are made from the artist's shapes as they are (no added style).
    """
    ch = load_character(mpfb_dir)
    truth = dict(ch.blendshapes)
    rigged, key = hidden_rig(ch, seed=seed + 99, return_key=True)
    ds = sample_rig(rigged, n_frames, seed=seed + 2, shapes="rig")
    tgt = ch.replace(name="mpfb_hm08", blendshapes={}, rig={}, animation=ds.frames, units="m")
    info = {"kind": "artist", "character": "MakeHuman hm08 (CC0)", "target_vertices": tgt.n_vertices,
            "frames": n_frames, "rig": "full", "given": "animation"}
    path = write_case(out / "mpfb_hm08", source, tgt, truth, info)
    _write_weights(path, ds, key)
    base = ch.replace(name="mpfb_hm08", blendshapes={}, rig={}, animation=None, units="m")
    return [path] + _realistic_cases(out, "mpfb_hm08", source, base, truth, info, rigs, n_frames, seed + 99)


def build_cases(shared_data, out, n_frames: int = 1200, cases=ICT_CASES, mpfb: bool = True,
                rigs=RIG_KINDS, jitter: float = JITTER, source: str = "ict", seed: int = 0) -> list[Path]:
    """Build every case under ``out`` from ``shared_data`` (the folder holding ict-facekit/ ...).

    ``rigs``: the realistic rig kinds to add to each identity (``()``: only the full-rig cases);
    ``jitter``: the spread of the synthetic rigs' recipe weights (the artist's sizes);
    ``source``: the source head, "ict" (ICT FaceKit's generic head, remeshed) or "mpfb" (the
    MakeHuman head and its artist's 51 ARKit shapes: another artist's motions than the ones the
    synthetic truths are made of; then the MPFB cases are not built); ``seed``: the synthetic
    cases' random draws (hidden rig, style, artist sizes, animations).

    Returns:
        The case folders.
    """
    shared_data, out = Path(shared_data), Path(out)
    ict = shared_data / "ict-facekit" / "ict_facekit.npz"
    if not ict.exists():
        raise FileNotFoundError(f"the benchmark is built from ICT FaceKit: {ict} is missing")
    if source == "mpfb":
        mp = shared_data / "mpfb-hm08"
        if not mp.exists():
            raise FileNotFoundError(f"source 'mpfb' is the MakeHuman head: {mp} is missing")
        head, mpfb = load_character(mp).replace(name="mpfb_hm08", units="m"), False
    elif source == "ict":
        head = benchmark_source(ict)
    else:
        raise ValueError(f"unknown benchmark source '{source}'; known: ict, mpfb")
    paths = [p for spec in cases for p in make_ict_case(ict, spec, out, head, n_frames, seed=seed, rigs=rigs,
                                                               jitter=jitter)]
    if mpfb and (shared_data / "mpfb-hm08").exists():
        paths += make_mpfb_case(shared_data / "mpfb-hm08", out, head, n_frames, rigs=rigs)
    return paths


#: ICT FaceKit regions that become meshes of their own in the multi-part case (the rest is the skin)
MULTIPART_MESHES = {"teeth": "Teeth", "gums_and_tongue": "GumsTongue", "eyeball_left": "EyeLeft",
                    "eyeball_right": "EyeRight", "eye_blend_left": "EyeBlendLeft", "eye_blend_right": "EyeBlendRight"}


def make_multipart_case(ict_npz, out: Path, source: Character, identity: int = 11, preset: str = "big_eyes",
                        eye_degrees: float = 25.0, name: str = "ict_multipart") -> Path:
    """A whole head as a glTF avatar is: ICT FaceKit's full head (skin, mouth, teeth, gums and
    tongue, eyeballs ...) of a stylized identity, its skin one mesh (``Head``) and its teeth,
    gums and tongue, eyes and eye blends meshes of their own, as a Ready Player Me avatar's are.

    ``truth/truth.glb`` has the same meshes with ICT's own expressions as ARKit targets (the
    jaw shapes carry the lower teeth, gums and tongue). ICT turns no eyeball in any expression, so
    the eyes' eyeLook* truth is made here: each eye turned ``eye_degrees`` about the centre of its
    vertices in the face's frame (another angle than the tool's default, so the score measures
    the eyes' centres, axes and sides, and the angle's convention as a stated difference).
    """
    from .io.gltf import write_glb
    from .parts import eye_rotation, face_frame, fit_sphere, pieces, skin_piece

    z = np.load(ict_npz)
    ch = load_ict(ict_npz, identity=identity, face_head_only=False)
    ch = apply_warp(ch, stylization_warp(ch.neutral, ch.landmarks, preset), name=name)
    skin = skin_piece(pieces(ch.neutral, ch.triangles), ch.landmarks)
    owner = np.full(ch.n_vertices, "", object)
    owner[skin] = "Head"
    for region, (a, b) in zip(z["region_names"], z["region_vertex_range"]):
        mesh = MULTIPART_MESHES.get(str(region))
        if mesh:
            ids = np.arange(a, b + 1)
            owner[ids[owner[ids] == ""]] = mesh
    if (owner == "").any():
        raise ValueError(f"{int((owner == '').sum())} vertices of ICT's head belong to no mesh")
    frame = face_frame(ch.neutral, ch.landmarks)
    T = ch.triangles
    meshes, truth_meshes = [], []
    for mesh in ["Head"] + list(dict.fromkeys(MULTIPART_MESHES.values())):
        ids = np.nonzero(owner == mesh)[0]
        remap = np.full(ch.n_vertices, -1, np.int64)
        remap[ids] = np.arange(len(ids))
        tri = remap[T[(owner[T] == mesh).all(1)]]
        N = ch.neutral[ids]
        deltas = {n: s[ids] - N for n, s in ch.blendshapes.items()}
        if mesh in ("EyeLeft", "EyeRight"):
            side = mesh[3:]
            c, _, _ = fit_sphere(N)
            for n in list(deltas):
                R = eye_rotation(n, side, eye_degrees, frame)
                if R is not None:
                    deltas[n] = ((N - c) @ R.T + c - N).astype(np.float32)
        meshes.append((mesh, N, tri, {}))
        truth_meshes.append((mesh, N, tri, deltas))
        if mesh == "Head":
            head_ids = ids
    root = Path(out) / name
    (root / "target").mkdir(parents=True, exist_ok=True)
    (root / "truth").mkdir(exist_ok=True)
    save_character_folder(source, root / "source")
    write_glb(root / "target" / f"{name}.glb", *meshes[0][1:3], name="Head", meshes=meshes[1:])
    write_glb(root / "truth" / "truth.glb", *truth_meshes[0][1:3], truth_meshes[0][3], name="Head",
              meshes=truth_meshes[1:])
    from .io import write_landmarks

    remap = np.full(ch.n_vertices, -1, np.int64)
    remap[head_ids] = np.arange(len(head_ids))
    write_landmarks(root / "target" / "landmarks.json", remap[ch.landmarks])
    info = {"kind": "synthetic", "identity": identity, "preset": preset, "rig": "none", "given": "neutral",
            "multipart": {m: int(len(v)) for m, v, _, _ in meshes}, "eye_degrees_truth": eye_degrees,
            "target_vertices": int(len(head_ids))}
    (root / "case.json").write_text(json.dumps(info, indent=1))
    return root
