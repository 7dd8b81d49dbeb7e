"""The main job: load the pair, run a backend, score, write the run folder, track the run.

One stage per line in :func:`run`; the run folder is :mod:`framework.run_folder`, the tracking of
a run :mod:`framework.tracking`, sweeps (``python run.py -m``) :mod:`framework.sweep`.
"""
from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from . import arkit, head_motion, orientation, parts, reach, seams, symmetry
from .character import Character
from .demo import DEMO_GROUNDTRUTH, DEMO_SOURCE, DEMO_TARGET
from .errors import InputError, ResourceError, TrainingError, check_choice
from .evaluation import evaluate
from .io import load_character, load_shapes
from .processes import Timer
from .registry import create_from_config, load_plugins
from .run_folder import write_run_folder
from .tracking import log_run, make_tracker

__all__ = ["run", "generate", "cli_job", "resolve_inputs", "fill_landmarks", "latent_parts_mean_latent",
           "DEMO_SOURCE", "DEMO_TARGET", "DEMO_GROUNDTRUTH"]

#: the checkout's Hydra configs, the ones run.py composes
CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _to_dict(cfg) -> dict[str, Any]:
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)
    except ImportError:
        pass
    return dict(cfg)


def resolve_inputs(cfg: dict[str, Any]) -> tuple[Character, Character, dict[str, np.ndarray] | None]:
    """Source, target and ground truth from the config (the embedded demo pair by default)."""
    src_path = (cfg.get("source") or {}).get("path")
    tgt = cfg.get("target") or {}
    tgt_path, gt_path = tgt.get("path"), tgt.get("groundtruth")
    skin = [k for k, v in (tgt.get("parts") or {}).items() if v == "skin"]
    if len(skin) > 1:
        raise InputError("target.parts", f"names {len(skin)} skins ({', '.join(skin)}); one mesh carries the face")
    source = load_character(src_path or DEMO_SOURCE)
    target = load_character(tgt_path or DEMO_TARGET, head=skin[0] if skin else None)
    if gt_path is None and tgt_path is None:
        gt_path = DEMO_GROUNDTRUTH
    truth = load_shapes(gt_path, target) if gt_path else None
    return source, target, truth


#: the values of the run's ``landmarks`` setting
LANDMARK_MODES = ("auto", "fill", "off")


def check_settings(cfg: dict[str, Any]) -> None:
    """The run's own word settings (``landmarks``, ``parts``, ``symmetry``, ``head_motion``,
    ``glitches``), checked before any work: a bad one is an :class:`InputError` naming it and the
    words it takes."""
    check_choice("landmarks", cfg.get("landmarks", "auto"), LANDMARK_MODES)
    check_choice("parts", cfg.get("parts", "auto"), parts.MODES)
    symmetry.mode(cfg)
    head_motion.mode(cfg)
    reach.mode(cfg)


def fill_landmarks(cfg: dict[str, Any], characters: dict[str, Character]) -> dict[str, tuple[Character, dict]]:
    """Detect the 68 landmarks of the characters that have no ``landmarks.json``, and turn every
    character that faces another way than +Z with Y up to face so (``characters`` gets the
    turned copies; :mod:`framework.orientation`; the outputs are turned back when written).

    ``landmarks``:
    - ``auto`` (default): when a character has none, both characters get detected landmarks
      (a stored set on the other side is set aside, and the run says so): the detector's own
      conventions then hold on both sides, which measured better than mixing stored and detected
      landmarks (examples/landmark_accuracy.py --transfer);
    - ``fill``: detect only the missing ones;
    - ``off``: detect nothing (backends that need landmarks then say which file to supply).

    Returns side -> (character, detection report) for the characters that got landmarks here.
    """
    from .orientation import describe, facing_turn, turn_character

    mode = check_choice("landmarks", cfg.get("landmarks", "auto"), LANDMARK_MODES)

    def turn(side, R, how):
        if R is not None:
            ch = characters[side]
            print(f"blendforge: {side} '{ch.name}' {describe(R)} ({how}): turned to face +Z with Y up for the work; "
                  f"its outputs are written as it faces")
            characters[side] = turn_character(ch, R)

    for side, ch in list(characters.items()):
        if ch.landmarks is not None:
            turn(side, facing_turn(ch.neutral, ch.landmarks), "from its landmarks")
    missing = [side for side, ch in characters.items() if ch.landmarks is None]
    if mode == "off" or not missing:
        return {}
    # the missing ones first: if one of them fails, that is the error to report
    todo = missing + ([side for side in characters if side not in missing] if mode == "auto" else [])
    from .errors import InputError
    from .landmarks import detect_landmarks_any_facing

    found = {}
    for side in todo:
        ch = characters[side]
        why = "has no landmarks.json" if side in missing else \
            "has a landmarks.json, set aside so that both sides use the detector's landmarks (landmarks=fill keeps it)"
        print(f"blendforge: {side} '{ch.name}' {why}: detecting its 68 landmarks on a render (MediaPipe FaceLandmarker)")
        try:
            ids, rep, R = detect_landmarks_any_facing(ch)
        except InputError as e:
            if side in missing:
                raise
            print(f"  detection failed ({e}); keeping its landmarks.json")
            continue
        turn(side, R, "its face was found so")
        ch = characters[side]
        ch.landmarks = ids
        print(f"  found on renders of the {rep['render']}; {rep['rays_missed']} of 68 points fell into a hole and took "
              f"the nearest visible vertex; check landmarks/{side}_landmarks.png in the output folder")
        found[side] = (ch, rep)
    agree_on_openings(found)
    return found


def agree_on_openings(found: dict[str, tuple[Character, dict]]) -> None:
    """Where both sides' landmarks were detected, a feature's points stay on its opening's rim
    (:func:`framework.landmarks.snap_to_openings`) only if both meshes have that opening: a rim
    on one side and the detector's point on the other do not mean the same place (the ICT source's
    hollow eyes onto the MakeHuman head's closed lids: both sides detected, deformation
    transfer 1.049 -> 1.082 with the source's lids alone on their rims). Says what it did."""
    from .landmarks import unsnap

    sides = [rep.get("openings", []) for _, rep in found.values()]
    shared = set.intersection(*map(set, sides)) if sides else set()
    for side, (ch, rep) in found.items():
        alone = [f for f in rep.get("openings", []) if f not in shared]
        if alone:
            ch.landmarks = unsnap(ch.landmarks, rep["unsnapped"], alone)
            rep["openings"] = [f for f in rep["openings"] if f in shared]
            print(f"  {side}: the detector's points kept for the {', '.join(alone)} (the other mesh has no such opening)")
        if rep.get("openings"):
            print(f"  {side}: lids and inner lips placed on the rims of the mesh's own openings: {', '.join(rep['openings'])}")


def make_backend(cfg: dict[str, Any]):
    """The configured backend with its components (extractor, converter, ... for ``latent``);
    the top-level ``device``, ``cache_dir`` and ``seed`` go to every chosen plugin that takes
    them (``cfg["seeded"]`` lists the ones the seed reached)."""
    used = backend_parts(cfg)
    cfg["seeded"] = [f"{k}.seed" for k in used if "seed" in cfg[k]]
    for key in ("device", "cache_dir", "seed"):
        if cfg.get(key) is not None:
            for kind in used:
                if key in cfg[kind]:
                    cfg[kind][key] = cfg[key]
    backend = _configured("backend", cfg["backend"])
    if backend.components:
        backend.use_components({k: _configured(k, cfg.get(k) or {"_name_": default})
                                for k, default in backend.components.items()})
    return backend


def _configured(kind: str, node):
    """A plugin made from its config; a setting it refuses (a value out of range, a keyword it
    does not take) is an input error naming the setting's group, not a traceback."""
    try:
        return create_from_config(kind, node)
    except InputError:
        raise
    except (ValueError, TypeError) as e:
        name = dict(node).get("_name_", "?")
        raise InputError(f"{kind}={name}", f"{e} (check the {kind}.* settings)") from e


def backend_parts(cfg: dict[str, Any]) -> list[str]:
    """The config groups this run's backend uses: ``backend`` and, for ``latent``, its parts."""
    from .registry import get

    comps = getattr(get("backend", cfg["backend"]["_name_"]), "components", None) or {}
    return [k for k in ("backend", *comps) if isinstance(cfg.get(k), dict)]


def transfer_expressions(cfg: dict[str, Any], backend, source: Character, target: Character, welded=None):
    """(source poses, target results) for ``expressions=``, or None. ``welded``: the
    (source, target) the backend works on with their :class:`framework.seams.Weld` (the
    results are given back on ``target``'s own vertices)."""
    if not cfg.get("expressions"):
        return None
    from .expressions import load_expressions

    poses = load_expressions(str(cfg["expressions"]), source)
    if welded is None:
        return poses, backend.transfer_expressions(source, target, poses)
    (work_s, weld_s), (work_t, weld_t) = welded
    work_poses = poses if weld_s is None else {n: weld_s.take(x) for n, x in poses.items()}
    return poses, seams.unweld(backend.transfer_expressions(work_s, work_t, work_poses), weld_t)


def run(cfg) -> dict[str, Any]:
    """Run the main job from a (Hydra) config; returns the metrics dict written to metrics.json
    (plus ``timings``, ``output_dir`` and ``run_id``). Whatever the run caches without a folder of
    its own goes where its ``cache_dir`` says (:func:`framework.cache.for_run`)."""
    from .cache import for_run

    with for_run(cfg.get("cache_dir")):
        return _run(cfg)


def _run(cfg) -> dict[str, Any]:
    load_plugins()
    cfg, timer = _to_dict(cfg), Timer()
    check_settings(cfg)                   # a bad setting stops the run before the long work
    with timer("load"):
        source, target, truth = resolve_inputs(cfg)
    with timer("landmarks"):
        sides = {"source": source, "target": target}
        found_landmarks = fill_landmarks(cfg, sides)
        source, target = sides["source"], sides["target"]
        truth = orientation.turn_shapes(truth, target.turn)
    with timer("head motion"):
        # metrics key -> side -> what was taken out of its animation: the head's motion, then the frames
        # beyond an expression's reach (after the head's motion: a turn moves the back of the head far)
        cleaned = {"head_motion": {}, "glitches": {}}
        for side in sides:
            for key, step in (("head_motion", head_motion), ("glitches", reach)):
                sides[side], rep = step.for_run(cfg, sides[side], side=side)
                if rep is not None:
                    cleaned[key][side] = rep
        source, target = sides["source"], sides["target"]
    backend, bname = make_backend(cfg), cfg["backend"]["_name_"]
    out_dir = Path(cfg.get("output_dir") or "outputs/run")
    with make_tracker(cfg.get("tracking")).start(f"{bname}:{source.name}->{target.name}", cfg) as trk:
        print(f"blendforge: {bname}: {source.name} ({source.n_vertices} vertices, {len(source.blendshapes)} "
              f"ARKit shapes) -> {target.name} ({target.n_vertices} vertices)", flush=True)
        backend.log = trk.log_metric
        np.random.seed(int(cfg.get("seed") or 0))
        with timer("parts"):
            heads = parts.find_heads(cfg, source, target)
        skin_s, skin_t = (heads[0].skin, heads[1].skin) if heads else (source, target)
        (work_s, _), (work_t, weld_t) = welded = seams.weld(skin_s), seams.weld(skin_t)
        for side, (ch, w) in zip(("source", "target"), welded):
            if w is not None:
                apart = (f"; {w.kept_apart} pairs on the lips' and lids' lines left apart (no shape moves them, and a "
                         f"closed mouth or eye may be two surfaces that touch)" if w.kept_apart else "")
                print(f"blendforge: {side} '{ch.name}': {w.copies} vertices are coincident copies (seams) of others, "
                      f"welded for the work; the outputs give each copy its vertex's shapes{apart}", flush=True)
        with timer("transfer"):
            shapes = backend.transfer(work_s, work_t)
        with timer("symmetry"):
            shapes, mirrored = symmetry.for_run(cfg, work_t, shapes)
        shapes = seams.unweld(shapes, weld_t)
        with timer("parts"):
            shapes, moved = parts.complete(heads, shapes, cfg)
        report = _jsonable(backend.report_)
        for k in [k for k in report if k.startswith("time/")]:  # seconds go to timings.json
            timer.seconds["transfer/" + k[5:]] = report.pop(k)
        for k in [k for k in report if k.startswith("memory/")]:  # and memory to memory.json
            timer.peak_mb["transfer/" + k[7:].removesuffix("_mb")] = report.pop(k)
        metrics: dict[str, Any] = {"backend": bname, "source": source.name, "target": target.name,
                                   "shapes": list(shapes), "seed": cfg.get("seed"), "seeded": cfg["seeded"],
                                   "report": report}
        if mirrored is not None:
            metrics["symmetry"] = mirrored
            if isinstance(report.get("sources"), dict):
                report["sources"] = symmetry.annotate(report["sources"], mirrored)
        metrics.update({key: done for key, done in cleaned.items() if done})
        turned = {side: orientation.describe(ch.turn) for side, ch in sides.items() if ch.turn is not None}
        if turned:
            metrics["turned"] = turned
        if moved is not None:
            metrics["parts"] = {name: {**info, **moved.report.get(name, {})} for name, info in moved.head.report().items()}
            metrics["penetration"] = moved.penetration
        with timer("evaluate"):
            metrics.update(evaluate(shapes, truth, target) if truth else {})
            gt_path = (cfg.get("target") or {}).get("groundtruth")
            if moved is not None and gt_path:
                mesh_truth = {k: orientation.turn_shapes(v, target.turn)
                              for k, v in parts.mesh_truth_of(gt_path, target).items()}
                metrics["part_scores"] = parts.score_parts(moved, shapes, truth, mesh_truth)
        with timer("expressions"):
            expressions = transfer_expressions(cfg, backend, skin_s, skin_t, welded)
            if expressions and heads:
                expressions = (expressions[0], parts.complete(heads, expressions[1], cfg, collisions=False)[0])
        write_run_folder(out_dir, cfg, source, target, shapes, truth, metrics, found_landmarks, expressions, timer,
                         moved)
        log_run(trk, metrics, out_dir)
        metrics["output_dir"], metrics["run_id"] = str(out_dir), trk.run_id
    _print_summary(metrics)
    if cfg.get("viewer"):
        from .viewer import ViewerServer

        ViewerServer(out_dir, int(cfg.get("viewer_port") or 8765)).serve_forever()
    return metrics


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        if isinstance(v, np.ndarray):
            v = v.tolist()
        out[k] = v
    return out


def _print_summary(m: dict[str, Any]) -> None:
    print(f"wrote {len(m['shapes'])} ARKit blendshapes to {m['output_dir']}")
    for sub, s in m.get("summary", {}).items():
        print(f"  {sub:7s} rel_mean {s['rel_mean']:.3f}  rel_median {s['rel_median']:.3f}  "
              f"rel_global {s['rel_global']:.3f}  cos_mean {s['cos_mean']:.3f}  ({s['n_shapes']} shapes)")
    if m.get("parts"):
        kinds = [v["kind"] for v in m["parts"].values()]
        print("  parts: " + ", ".join(f"{kinds.count(k)} {k}" for k in parts.KINDS if k in kinds) +
              " besides the skin (metrics.json 'parts' says which and why)")
    for kind, s in (m.get("part_scores") or {}).items():
        print(f"  {kind:7s} rel_mean {s['rel_mean']:.3f}  rel_global {s['rel_global']:.3f}  cos_mean {s['cos_mean']:.3f}"
              f"  ({s['n_shapes']} shapes moving it)")
    rep = m.get("report", {})
    if "registration/motion/explained_start" in rep:
        q0, q, k = (rep[f"registration/motion/{x}"] for x in ("explained_start", "explained", "rounds"))
        if rep.get("registration/motion/left_out"):
            print(f"  registration: {rep['registration/motion/left_out']} rig shapes left out as no expressions (the "
                  f"source's shapes explain them far less than the rest)")
        if k:
            print(f"  registration slid by the target's rig: {100 * rep['registration/motion/slide']:.2f}% of the head "
                  f"on average, its source shapes' mixes now explain {q:.3f} of the rig (the landmarks': {q0:.3f})")
        else:
            low = q0 < rep.get("registration/motion/min_explained", 0.0)
            why = (f"the source's motions explain only {q0:.3f} of its rig: another artist's" if low else
                   f"no slide explained it better than the landmarks' {q0:.3f}")
            print(f"  registration from the landmarks alone ({why})")
    if "hybrid/wrap_share" in rep:
        w, ex, ev = rep["hybrid/wrap_share"], rep.get("hybrid/explained") or {}, rep["hybrid/evidence"]
        why = (f"the mix that explains most of {ev}; explained at each wrap share: "
               + ", ".join(f"{k}: {v:.3f}" for k, v in ex.items())) if ex else f"evidence: {ev}"
        print(f"  geometric transfer: {w:.2f} x wrap + {1 - w:.2f} x deformation transfer ({why})")
    if "rig/shapes_from_rig" in rep:
        if rep.get("rig/kind") == "controllers recovered from the animation":
            print(f"  the target's rig: {rep['rig/atoms']} controllers recovered from its animation (the frames "
                  f"that show one alone, each at the largest weight it has alone)")
        elif "rig/recovered_controllers" in rep:
            print(f"  the target's rig: {rep['rig/atoms']} of its animation's frames, not the "
                  f"{rep['rig/recovered_controllers']} controllers recovered from it (the transfers explain those as "
                  f"from another artist's source: threshold scale {rep['rig/recovered_threshold_scale']:.2f})")
        if rep.get("rig/not_expressions"):
            out = rep["rig/not_expressions"]
            switch = "backend.drop_outliers" if m.get("backend") == "rig_regions" else "+backend.rig.drop_outliers"
            print(f"  left out of the rig, not expressions (the transfers explain them far less than the rest; "
                  f"{switch}=false keeps them): " + ", ".join(f"{n} ({e:.2f})" for n, e in out.items()))
        if rep.get("rig/style/applied"):
            print(f"  the transfers restyled as the target's rig moves: {100 * rep['rig/style/mean_change']:.0f}% "
                  f"changed on average (at most {100 * rep['rig/style/max_change']:.0f}%), their mixes now explain "
                  f"{rep['rig/style/explained_after']:.3f} of the rig ({rep['rig/style/explained_before']:.3f} before)")
        elif rep.get("rig/style/blinks_only"):
            print("  the transfers not restyled by the rig: its shapes are blinks alone, which say how far the "
                  "eyes close, not how the rest of the face moves")
        elif rep.get("rig/style/applied") is False:
            print(f"  the transfers not restyled by the rig: they explain it only as another artist's (threshold "
                  f"scale {rep['rig/style/threshold_scale']:.2f}, below {rep['rig/style/min_scale']:.2f})")
        print(f"  the target's rig made {rep['rig/shapes_from_rig']} shapes, helped {rep['rig/shapes_blended']}, "
              f"left {rep['rig/shapes_geometric']} to the geometric transfer (per shape: shape_sources.json)")
        if rep.get("rig/threshold_scale", 1.0) < 1.0:
            print(f"  the transfers explain only {rep['rig/transfer_explains_rig']:.2f} of the target's rig: the shares "
                  f"of a shape's transfer the rig must explain are scaled by {rep['rig/threshold_scale']:.2f} (calibrate)")
        named = rep.get("rig/named") or {}
        grown = {n: g for n, g in (rep.get("rig/grown") or {}).items() if n not in named}
        if named:
            whence = ("the controllers named so" if rep.get("rig/blinks_from", "names") == "names" else
                      "the controllers recovered from its performance that close one eye alone")
            print(f"  the artist's blinks, from {whence}: "
                  + ", ".join(f"{n} = {w} (x{rep['rig/grown'][n]:.2f} the transfer's size)" for n, w in named.items()))
        kept = rep.get("rig/kept_size") or {}
        if kept:
            print("  the target's own ARKit shapes, kept as the artist made them, claim the controllers that make "
                  "them: " + ", ".join(n if g == 1.0 else f"{n} (x{g:.2f} the transfer's size)" for n, g in kept.items()))
        if grown:
            print("  at their controller's size (farther than the transfer): "
                  + ", ".join(f"{n} x{g:.2f}" for n, g in grown.items()))
        if rep.get("rig/grown_shared"):
            print("  grown as the shape they move like: "
                  + ", ".join(f"{n} x{g:.2f} ({p})" for n, (g, p) in rep["rig/grown_shared"].items()))
        if rep.get("rig/sized_down"):
            down = rep["rig/sized_down"]
            switch = "backend.size_trust" if m.get("backend") == "rig_regions" else "+backend.rig.size_trust"
            print(f"  another artist's rig: {len(down)} shapes it does not make (or makes in part) move "
                  f"{min(down.values()):.2f}-{max(down.values()):.2f} x as far as their transfer (threshold scale "
                  f"{rep['rig/size_trust']:.2f}; {switch}=false keeps the transfer's size)")
    elif rep.get("dictionary/taken"):
        print(f"  the target's animation uses {rep['dictionary/atoms_used']:.0%} of the ARKit shapes: "
              f"shapes refined by its dictionary (per shape: shape_sources.json)")
        start, default = rep.get("dictionary/start"), rep.get("dictionary/start_default")
        if start and start != default:
            first = rep[f"dictionary/fit_residual_from/{default}"]
            print(f"  its dictionary started from {start.replace('_', ' ')}, not {default}: it reproduces the "
                  f"animation's frames {1 - rep['dictionary/fit_residual'] / first:.0%} better "
                  f"(residual {rep['dictionary/fit_residual']:.3f} vs {first:.3f}; dictionary_start_margin)")
    if rep.get("blend/latent_skipped"):
        print(f"  the learned member did not run ({rep['blend/latent_skipped'][:240]}): the shapes are "
              f"rig_regions' alone")
    elif rep.get("blend/latent_weight"):
        w = rep["blend/latent_weight"]
        alone = [n for n, v in (rep.get("blend/latent_weights") or {}).items() if v <= 0]
        print(f"  each shape: {1 - w:.2f} x rig_regions + {w:.2f} x the learned pipeline"
              + (f", but {len(alone)} rig_regions' alone (the target's own, or at their controller's size)"
                 if alone else ""))
    missing = [n for n in arkit.ARKIT_NAMES if n not in m["shapes"]]
    if missing:
        shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
        print(f"  not generated, the source has no {shown} ({len(m['shapes'])} of 52 ARKit shapes made)")


#: config groups that are parts of the seed's latent pipeline: choosing one means that pipeline
LATENT_PARTS = ("extractor", "converter", "miner", "features")


def generate(*overrides: str, source=None, target=None, groundtruth=None, output_dir=None,
             backend: str | None = None, tracking: str | None = "none") -> dict[str, Any]:
    """``python run.py OVERRIDES`` from Python: the same config, the same stages around the backend
    (landmarks, a head's facing, seams, parts, the symmetry stage, scores) and the same run folder.
    A backend's own ``transfer`` called on two characters does only the transfer.

    Args:
        overrides: as on the command line (``"backend=rig_regions"``, ``"backend.calibrate=0.9"``,
            ``"extractor=vae"``, which means ``backend=latent`` as in run.py).
        source, target, groundtruth, output_dir: paths (``source.path``, ``target.path``,
            ``target.groundtruth``, ``output_dir``); None: the config's (the demo pair).
        backend: the backend's name; None: the config's default (``blend``).
        tracking: ``"none"`` (the default here), ``"mlflow"``, or None for the config's.

    Returns:
        The metrics written to metrics.json, plus ``timings``, ``output_dir`` and ``run_id``.

    Raises:
        InputError: an input or setting that cannot be used (before any run folder is written;
            the command line prints this as its one-line error).
    """
    from .batch import hydra_quote

    args = list(overrides)
    for key, path in (("source.path", source), ("target.path", target), ("target.groundtruth", groundtruth),
                      ("output_dir", output_dir)):
        if path is not None:
            args.append(f"{key}={hydra_quote(str(path))}")   # spaces, commas, '=' in a path
    args += [f"{key}={name}" for key, name in (("backend", backend), ("tracking", tracking)) if name is not None]
    if not (CONFIGS / "config.yaml").exists():
        raise InputError(CONFIGS, "generate() composes the checkout's configs/ as run.py does; it is not there "
                                  "(an installed copy without its checkout)")
    return run(compose_config(latent_parts_mean_latent(args)))


def compose_config(overrides: list[str], hydra_config: bool = False):
    """The checkout's config with ``overrides`` applied, as Hydra composes it for run.py.

    Raises:
        InputError: an override Hydra cannot apply -- a misspelt backend or setting, a value of the
            wrong type, a sweep without ``--multirun``, bad grammar -- in one line naming the override
            and what it takes (Hydra's own message is several lines, with its search path).
    """
    from hydra.errors import HydraException

    try:
        return _compose(list(overrides), hydra_config)
    except HydraException as e:
        raise _override_error(e, list(overrides)) from None


def _compose(overrides: list[str], hydra_config: bool = False):
    from hydra import compose, initialize_config_dir

    load_plugins()  # registers every plugin's config before Hydra composes
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return compose("config", overrides=overrides, return_hydra_config=hydra_config)


def _override_key(arg: str) -> str:
    """The key an override sets: ``backend.rig.calibrate`` for ``+backend.rig.calibrate=0.9``."""
    return arg.split("=", 1)[0].lstrip("+~")


def check_overrides(argv: list[str]) -> None:
    """run.py's check before Hydra runs the job: a command line whose overrides Hydra cannot apply
    ends in one line on stderr and exit status 2, like an input error. Left to Hydra: its flags
    (``--multirun``, ``--cfg``, ``--help``: sweeps and what they print are Hydra's),
    ``debug=true`` and ``HYDRA_FULL_ERROR=1``."""
    if os.environ.get("HYDRA_FULL_ERROR") == "1" or any(a.startswith("-") for a in argv) or \
            any(_override_key(a) == "debug" and a.split("=", 1)[-1].lower() == "true" for a in argv):
        return
    try:
        compose_config(argv, hydra_config=True)
    except InputError as e:
        print(f"blendforge: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def _override_error(e: Exception, overrides: list[str]) -> InputError:
    """Hydra's composition error as one line: the override it is about, and what it takes."""
    import difflib
    import re

    from hydra.errors import MissingConfigException

    def given(key: str) -> str:  # the override as typed, found by its key
        return next((a for a in overrides if _override_key(a) == key), key)

    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    if isinstance(e, MissingConfigException) and e.options and e.missing_cfg_file:
        group, _, name = str(e.missing_cfg_file).rpartition("/")
        near = difflib.get_close_matches(name, e.options, n=1)
        return InputError(given(group), f"no such {group.split('/')[-1]}"
                                        f"{f' (did you mean {near[0]}?)' if near else ''}; "
                                        f"choose one of {', '.join(e.options)}")
    m = re.match(r"(?:Could not override '([^']+)'|Error merging override ([^=\s]+)=)", lines[0]) if lines else None
    cause = e.__cause__
    if m:
        key = m.group(1) or m.group(2)
        first = str(cause).splitlines()[0] if cause is not None else ""
        if "not in" in first:  # no such key: say which the node has
            parent, _, leaf = key.rpartition(".")
            node = _node_at(parent, [a for a in overrides if _override_key(a) != key])
            keys = [k for k in node or {} if not k.startswith("_")]
            near = difflib.get_close_matches(leaf, keys, n=1)
            name = f"{parent}={node['_name_']}" if node and "_name_" in node else parent or "the config"
            has = f"; {name} takes {', '.join(keys)}" if keys else \
                f"; {parent} is empty until the run (a member's settings, each added with +)" if node == {} else ""
            return InputError(given(key), f"no such setting{f' (did you mean {near[0]}?)' if near else ''}{has} "
                                          f"(+{key}=... adds a new key)")
        return InputError(given(key), first or lines[0])  # a value of the wrong type: OmegaConf's line
    if lines and lines[0].startswith("Ambiguous value for argument"):
        arg = re.search(r"'(.+)'", lines[0])
        return InputError(arg.group(1) if arg else "command line", "a comma makes it a sweep: add --multirun "
                                                                  "(or quote it, key='a,b'; a list is key=[a,b])")
    keep = [ln for ln in lines if not ln.startswith(("See https://", "Config search path", "provider="))]
    return InputError("command line", "; ".join(keep) or type(e).__name__)


def _node_at(path: str, overrides: list[str]) -> dict | None:
    """The config node at ``path`` (dotted; '' the root) with ``overrides``, as a dict, or None."""
    from omegaconf import OmegaConf

    try:
        cfg = _compose(overrides)
    except Exception:  # the other overrides fail too: say less rather than guess
        return None
    node = OmegaConf.select(cfg, path) if path else cfg
    return OmegaConf.to_container(node) if OmegaConf.is_dict(node) else None


def latent_parts_mean_latent(argv: list[str]) -> list[str]:
    """Command-line overrides with ``backend=latent`` added when they choose a part of the
    latent pipeline (``extractor=vae converter=mlp``, the design card's command) or the seed's
    ``experiment=paper`` without choosing a backend; the default backend is ``blend``.
    """
    keys = [_override_key(a) for a in argv if "=" in a and not a.startswith("-")]
    if "backend" in keys:
        return list(argv)
    latent = any(k in LATENT_PARTS for k in keys) or any(
        a.split("=", 1)[1].split(",")[0] == "paper" for a in argv if a.lstrip("+").startswith("experiment="))
    if latent:
        print("blendforge: extractor/converter/miner/features or experiment=paper chosen without backend=: "
              "running the latent pipeline (backend=latent)", file=sys.stderr)
        # beside the other overrides: Hydra's parser takes them as one run of positionals
        first = next(i for i, a in enumerate(argv) if "=" in a and not a.startswith("-"))
        return list(argv[:first]) + ["backend=latent"] + list(argv[first:])
    return list(argv)


def cli_job(cfg) -> dict[str, Any]:
    """run.py's job: :func:`run` in the job's run folder, with what a user meets at the command line.

    - an input error (a file or folder that cannot be used) or a run that would not fit the
      machine's memory (said before the long work): one line on stderr, exit status 2, no
      traceback (``debug=true`` or ``HYDRA_FULL_ERROR=1`` show it), no run folder;
    - Ctrl-C or SIGTERM: no run folder, the MLflow run KILLED, exit status 130;
    - in a multirun, a failed job is one line (an input error) or its traceback (anything else) on
      stderr and a row of the sweep summary that says why; the other jobs go on.
    """
    from .sweep import in_multirun, job_output_dir, record_job

    base, cfg.output_dir = str(cfg.output_dir), job_output_dir(cfg)
    multirun, t0 = in_multirun(), time.perf_counter()
    debug = bool(cfg.get("debug")) or os.environ.get("HYDRA_FULL_ERROR") == "1"
    try:
        with _sigterm_as_interrupt():
            if cfg.get("objective") and (cfg.get("target") or {}).get("path") and \
                    not (cfg.get("target") or {}).get("groundtruth"):
                raise _no_truth(cfg.objective)  # before the run, not after minutes of it
            result = run(cfg)
            value = objective(cfg, result)
    except (InputError, ResourceError, TrainingError) as e:
        if debug:
            raise
        print(f"blendforge: error: {e}", file=sys.stderr)
        if not multirun:
            raise SystemExit(2) from None
        row = record_job(cfg, base, error=str(e), kind="input" if isinstance(e, InputError) else
                         "resource" if isinstance(e, ResourceError) else "training",
                         seconds=time.perf_counter() - t0)
        return objective(cfg, None) if cfg.get("objective") else row
    except KeyboardInterrupt:
        print(f"blendforge: interrupted: nothing written to {cfg.output_dir}", file=sys.stderr)
        if multirun:
            record_job(cfg, base, error="interrupted", kind="interrupted", seconds=time.perf_counter() - t0)
            raise
        raise SystemExit(130) from None
    except Exception as e:
        if not multirun or debug:
            raise
        import traceback

        traceback.print_exc()
        row = record_job(cfg, base, error=f"{type(e).__name__}: {e}", kind="error",
                         seconds=time.perf_counter() - t0)
        return objective(cfg, None) if cfg.get("objective") else row
    if multirun:
        record_job(cfg, base, result=result, seconds=time.perf_counter() - t0)
    return value


def objective(cfg, result: dict[str, Any] | None):
    """With ``objective=SUBSET.METRIC`` (``all.rel_mean``), the number a sweeper such as
    ``hydra/sweeper=optuna`` minimises; NaN for a failed job (the sweeper marks its trial failed)."""
    key = cfg.get("objective")
    if not key:
        return result
    if result is None:
        return float("nan")
    summary = result.get("summary")
    if not summary:
        raise _no_truth(key)
    sub, _, metric = str(key).partition(".")
    if metric not in summary.get(sub, {}):
        raise InputError(f"objective={key}", f"no such summary number; choose from "
                                             f"{', '.join(f'{a}.{b}' for a in summary for b in summary[a])}")
    return float(summary[sub][metric])


def _no_truth(key) -> InputError:
    return InputError(f"objective={key}", "needs ground truth to score against: give target.groundtruth=")


@contextmanager
def _sigterm_as_interrupt():
    """SIGTERM (``kill``, a scheduler's stop) unwinds like Ctrl-C: temporary folders removed,
    the tracked run marked KILLED."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
