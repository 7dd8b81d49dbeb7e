"""The main job: load the pair, run a backend, score, write the run folder, track the run.

Run folder (written atomically, a failed run leaves nothing)::

    blendshapes/<arkitName>.obj   target vertex order and polygons, one per generated shape
    <target>.glb                  the neutral with the shapes as named morph targets
    metrics.json                  per-shape and summary metrics (when ground truth is known),
                                  timings, the backend's report
    config.yaml                   the resolved config
    grid.png, report.html         source / result / ground truth at a glance
"""
from __future__ import annotations

import html
import json
import sys
import time
from contextlib import contextmanager
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from . import arkit
from .character import Character
from .evaluation import evaluate, grid_picture
from .io import atomic_folder, load_character, load_shapes, write_character_glb, write_obj
from .registry import create_from_config, load_plugins
from .tracking import make_tracker

DATA = files("framework") / "data"
DEMO_SOURCE = DATA / "demo_source_ict.npz"
DEMO_TARGET = DATA / "demo_target_stylized.npz"
DEMO_GROUNDTRUTH = DATA / "demo_target_groundtruth.npz"


def _to_dict(cfg) -> dict[str, Any]:
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)
    except ImportError:
        pass
    return dict(cfg)


class Timer:
    """Seconds per stage."""

    def __init__(self):
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str):
        t = time.perf_counter()
        yield
        self.seconds[stage] = self.seconds.get(stage, 0.0) + time.perf_counter() - t


def resolve_inputs(cfg: dict[str, Any]) -> tuple[Character, Character, dict[str, np.ndarray] | None]:
    """Source, target and ground truth from the config (the embedded demo pair by default)."""
    src_path = (cfg.get("source") or {}).get("path")
    tgt = cfg.get("target") or {}
    tgt_path, gt_path = tgt.get("path"), tgt.get("groundtruth")
    source = load_character(src_path or DEMO_SOURCE)
    target = load_character(tgt_path or DEMO_TARGET)
    if gt_path is None and tgt_path is None:
        gt_path = DEMO_GROUNDTRUTH
    truth = load_shapes(gt_path, target) if gt_path else None
    return source, target, truth


def fill_landmarks(cfg: dict[str, Any], characters: dict[str, Character]) -> dict[str, tuple[Character, dict]]:
    """Detect the 68 landmarks of the characters that have no ``landmarks.json``.

    ``landmarks``:
    - ``auto`` (default): when a character has none, both characters get detected landmarks
      (a stored set on the other side is set aside, and the run says so): the detector's own
      conventions then hold on both sides, which measured better than mixing stored and detected
      landmarks (examples/landmark_accuracy.py --transfer);
    - ``fill``: detect only the missing ones;
    - ``off``: detect nothing (backends that need landmarks then say which file to supply).

    Returns side -> (character, detection report) for the characters that got landmarks here.
    """
    mode = str(cfg.get("landmarks", "auto")).lower()
    if mode not in ("auto", "fill", "off"):
        raise ValueError(f"landmarks must be 'auto', 'fill' or 'off', got '{mode}'")
    missing = [side for side, ch in characters.items() if ch.landmarks is None]
    if mode == "off" or not missing:
        return {}
    # the missing ones first: if one of them fails, that is the error to report
    todo = missing + ([side for side in characters if side not in missing] if mode == "auto" else [])
    from .errors import InputError
    from .landmarks import detect_landmarks

    found = {}
    for side in todo:
        ch = characters[side]
        why = "has no landmarks.json" if side in missing else \
            "has a landmarks.json, set aside so that both sides use the detector's landmarks (landmarks=fill keeps it)"
        print(f"blendforge: {side} '{ch.name}' {why}: detecting its 68 landmarks on a render (MediaPipe FaceLandmarker)")
        try:
            ids, rep = detect_landmarks(ch)
        except InputError as e:
            if side in missing:
                raise
            print(f"  detection failed ({e}); keeping its landmarks.json")
            continue
        ch.landmarks = ids
        print(f"  found on renders of the {rep['render']}; {rep['rays_missed']} of 68 points fell into a hole and took "
              f"the nearest visible vertex; check landmarks/{side}_landmarks.png in the output folder")
        found[side] = (ch, rep)
    return found


UNITS_IN_METRES = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001}


def write_outputs(folder: Path, target: Character, shapes: dict[str, np.ndarray]) -> None:
    """``blendshapes/<arkitName>.obj``, ``<target>.glb``, ``<target>.usdc`` and
    ``arkit_mapping.json``, all in the target's vertex order."""
    from .io.usd import write_usd

    (folder / "blendshapes").mkdir()
    for n, s in shapes.items():
        write_obj(folder / "blendshapes" / f"{n}.obj", s, target.polygons, target.texcoords,
                  target.face_texcoords, header=f"blendforge: ARKit blendshape {n} of {target.name}")
    write_character_glb(folder / f"{target.name}.glb", target, shapes)
    offsets = {n: s - target.neutral for n, s in shapes.items()}
    write_usd(folder / f"{target.name}.usdc", target.neutral, target.polygons, offsets,
              meters_per_unit=UNITS_IN_METRES.get(target.units))
    mapping = {"target": target.name, "vertices": target.n_vertices, "units": target.units,
               "shapes": [{"arkit": n, "glb_morph_target": k, "obj": f"blendshapes/{n}.obj",
                           "usd_blend_shape": f"/Root/Head/{n}",
                           "live_link_column": n[0].upper() + n[1:], "mirror": arkit.MIRROR[n]}
                          for k, n in enumerate(shapes)],
               "missing": [n for n in arkit.ARKIT_NAMES if n not in shapes]}
    (folder / "arkit_mapping.json").write_text(json.dumps(mapping, indent=1))


def write_report(folder: Path, metrics: dict[str, Any]) -> None:
    """A small HTML page: the grid picture, the summary and the per-shape table."""
    rows = []
    per = metrics.get("per_shape", {})
    sources = metrics.get("report", {}).get("sources") or {}
    src = lambda n: f"<td style='text-align:left'>{html.escape(str(sources.get(n, '')))}</td>" if sources else ""  # noqa: E731
    for n, m in sorted(per.items(), key=lambda kv: -kv[1]["rel"]):
        rows.append(f"<tr><td>{html.escape(n)}</td><td>{m['rel']:.3f}</td><td>{m['cos']:.3f}</td>"
                    f"<td>{m['mean_dist']:.4g}</td>{src(n)}</tr>")
    if not per:  # no ground truth: still say where each shape came from
        rows = [f"<tr><td>{html.escape(n)}</td><td>-</td><td>-</td><td>-</td>{src(n)}</tr>" for n in sources]
    summ = "".join(f"<tr><td>{k}</td>" + "".join(f"<td>{v:.4g}</td>" if isinstance(v, float) else f"<td>{v}</td>"
                                                 for v in s.values()) + "</tr>"
                   for k, s in metrics.get("summary", {}).items())
    head = "".join(f"<th>{k}</th>" for k in next(iter(metrics.get("summary", {}).values()), {}))
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>blendforge: {html.escape(metrics['target'])}</title>
<style>body{{font-family:sans-serif;margin:2em}}td,th{{padding:2px 8px;text-align:right}}td:first-child{{text-align:left}}</style></head>
<body><h1>{html.escape(metrics['backend'])}: {html.escape(metrics['source'])} &rarr; {html.escape(metrics['target'])}</h1>
<p>{len(metrics['shapes'])} ARKit shapes generated. Relative error |R-G|/|G-N| (1 = no better than the neutral).</p>
<img src="grid.png" style="max-width:100%">
<h2>Summary</h2><table><tr><th>subset</th>{head}</tr>{summ or '<tr><td>no ground truth given</td></tr>'}</table>
<h2>Per shape (worst first)</h2><table><tr><th>shape</th><th>rel</th><th>cos</th><th>mean dist</th>{"<th>made from</th>" if sources else ""}</tr>{''.join(rows)}</table>
{_landmarks_html(metrics)}{_backend_report_html(metrics.get("report", {}))}
<h2>Timings (s)</h2><pre>{html.escape(json.dumps(metrics['timings'], indent=1))}</pre></body></html>"""
    (folder / "report.html").write_text(page)


def _landmarks_html(metrics: dict[str, Any]) -> str:
    sides = metrics.get("landmarks_detected") or []
    if not sides:
        return ""
    imgs = "".join(f'<figure style="display:inline-block;margin:0 1em 0 0"><img src="landmarks/{s}_landmarks.png" '
                   f'width="384"><figcaption>{s}: landmarks/{s}_landmarks.json</figcaption></figure>' for s in sides)
    return (f"<h2>Detected landmarks</h2><p>A character had no landmarks.json, so these were found on renders "
            f"(MediaPipe FaceLandmarker; see the run's log for which side had one set aside). Fix a misplaced point "
            f"in the JSON and pass it back as that character's landmarks.json.</p>{imgs}")


def _backend_report_html(report: dict[str, Any]) -> str:
    """The backend's own report: plain values in a table, and the pair miner's distance
    histogram (``miner/histogram_counts`` over ``miner/histogram_edges``) as bars."""
    if not report:
        return ""
    rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.4g}</td></tr>" if isinstance(v, float) else
                   f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>"
                   for k, v in report.items() if isinstance(v, (int, float, str, bool)))
    bars = ""
    counts, edges = report.get("miner/histogram_counts"), report.get("miner/histogram_edges")
    if counts and edges and len(edges) == len(counts) + 1:
        top = max(max(counts), 1)
        bars = "<h3>Landmark distance of the mined pairs</h3><table>" + "".join(
            f'<tr><td>{a:.3g} - {b:.3g}</td><td style="text-align:left"><span style="display:inline-block;'
            f'background:#4a7;height:0.9em;width:{300 * c / top:.0f}px"></span> {c}</td></tr>'
            for a, b, c in zip(edges[:-1], edges[1:], counts)) + "</table>"
    return f"<h2>Backend report</h2><table>{rows}</table>{bars}"


def run(cfg) -> dict[str, Any]:
    """Run the main job from a (Hydra) config; returns the metrics dict written to metrics.json."""
    load_plugins()
    cfg = _to_dict(cfg)
    timer = Timer()
    with timer("load"):
        source, target, truth = resolve_inputs(cfg)
    with timer("landmarks"):
        found_landmarks = fill_landmarks(cfg, {"source": source, "target": target})
    for key in ("device", "cache_dir"):  # top-level settings apply to every chosen plugin that takes them
        if cfg.get(key) is not None:
            for kind in ("backend", "features", "extractor", "converter", "miner"):
                if isinstance(cfg.get(kind), dict) and key in cfg[kind]:
                    cfg[kind][key] = cfg[key]
    backend = create_from_config("backend", cfg["backend"])
    if backend.components:
        backend.use_components({k: create_from_config(k, cfg.get(k) or {"_name_": default})
                                for k, default in backend.components.items()})
    out_dir = Path(cfg.get("output_dir") or "outputs/run")
    tracker = make_tracker(cfg.get("tracking"))
    bname = cfg["backend"]["_name_"]
    print(f"blendforge: {bname}: {source.name} ({source.n_vertices} vertices, "
          f"{len(source.blendshapes)} ARKit shapes) -> {target.name} ({target.n_vertices} vertices)")
    with tracker.start(f"{bname}:{source.name}->{target.name}", cfg) as trk:
        backend.log = trk.log_metric
        np.random.seed(int(cfg.get("seed", 0)))
        with timer("transfer"):
            shapes = backend.transfer(source, target)
        metrics: dict[str, Any] = {"backend": bname, "source": source.name, "target": target.name,
                                   "shapes": list(shapes), "report": _jsonable(backend.report_)}
        if truth:
            with timer("evaluate"):
                ev = evaluate(shapes, truth, target)
            metrics.update(ev)
        expressions = None
        if cfg.get("expressions"):
            from .expressions import load_expressions

            with timer("expressions"):
                poses = load_expressions(str(cfg["expressions"]), source)
                expressions = (poses, backend.transfer_expressions(source, target, poses))
        with atomic_folder(out_dir) as tmp:
            with timer("write"):
                write_outputs(tmp, target, shapes)
                try:
                    from omegaconf import OmegaConf

                    (tmp / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(cfg)))
                except ImportError:
                    (tmp / "config.yaml").write_text(json.dumps(cfg, indent=1))
            for side, (ch, rep) in found_landmarks.items():
                from .io import write_landmarks
                from .landmarks import landmark_picture

                (tmp / "landmarks").mkdir(exist_ok=True)
                write_landmarks(tmp / "landmarks" / f"{side}_landmarks.json", ch.landmarks)
                landmark_picture(ch, ch.landmarks, rep).save(tmp / "landmarks" / f"{side}_landmarks.png")
            metrics["landmarks_detected"] = sorted(found_landmarks)
            if expressions:
                from .expressions import expressions_picture

                (tmp / "expressions").mkdir()
                for n, x in expressions[1].items():
                    write_obj(tmp / "expressions" / f"{n}.obj", x, target.polygons, target.texcoords,
                              target.face_texcoords, header=f"blendforge: expression {n} of {target.name}")
                expressions_picture(source, target, *expressions,
                                    title=f"{bname}: expression transfer").save(tmp / "expressions.png")
                metrics["expressions"] = list(expressions[1])
            with timer("picture"):
                grid_picture(source, target, shapes, truth,
                             title=f"{bname}: {source.name} -> {target.name}").save(tmp / "grid.png")
            metrics["timings"] = timer.seconds
            (tmp / "metrics.json").write_text(json.dumps(metrics, indent=1))
            if metrics["report"].get("sources"):  # where each shape came from (also an MLflow artifact)
                (tmp / "shape_sources.json").write_text(json.dumps(metrics["report"]["sources"], indent=1))
            write_report(tmp, metrics)
            trk.log_metrics({f"time/{k}": v for k, v in timer.seconds.items()})
            trk.log_metrics({k: v for k, v in metrics["report"].items()
                             if isinstance(v, (int, float)) and not isinstance(v, bool)})
            for k, v in metrics["report"].items():  # histograms (lists of counts): one step per bin
                if k.endswith(("histogram_counts", "histogram")) and isinstance(v, list):
                    for b, c in enumerate(v):
                        trk.log_metric(k, float(c), step=b)
            if truth:
                trk.log_metrics({f"bs_err/{n}": m["rel"] for n, m in metrics["per_shape"].items()})
                trk.log_metrics({f"bs_cos/{n}": m["cos"] for n, m in metrics["per_shape"].items()})
                trk.log_metrics({f"{sub}/{k}": v for sub, s in metrics["summary"].items()
                                 for k, v in s.items()})
            trk.log_artifacts(tmp)
        metrics["output_dir"] = str(out_dir)
        metrics["run_id"] = trk.run_id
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
    rep = m.get("report", {})
    if "rig/shapes_from_rig" in rep:
        print(f"  the target's rig made {rep['rig/shapes_from_rig']} shapes, helped {rep['rig/shapes_blended']}, "
              f"left {rep['rig/shapes_geometric']} to the geometric transfer (per shape: shape_sources.json)")
    elif rep.get("dictionary/taken"):
        print(f"  the target's animation uses {rep['dictionary/atoms_used']:.0%} of the ARKit shapes: "
              f"shapes refined by its dictionary (per shape: shape_sources.json)")
    missing = [n for n in arkit.ARKIT_NAMES if n not in m["shapes"]]
    if missing:
        shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
        print(f"  not generated, the source has no {shown} ({len(m['shapes'])} of 52 ARKit shapes made)")


def sweep_table(results: list[dict[str, Any]], overrides: list[str]) -> str:
    """A markdown table of a sweep's runs."""
    lines = ["| run | backend | rel_mean | rel_median | rel_global | cos_mean | seed20 rel | seed7 rel |",
             "|---|---|---|---|---|---|---|---|"]
    for ov, m in zip(overrides, results):
        s = m.get("summary", {})
        a = s.get("all", {})
        f = lambda x: f"{x:.3f}" if isinstance(x, float) else "-"  # noqa: E731
        lines.append(f"| {ov or '(defaults)'} | {m.get('backend')} | {f(a.get('rel_mean'))} | "
                     f"{f(a.get('rel_median'))} | {f(a.get('rel_global'))} | {f(a.get('cos_mean'))} | "
                     f"{f(s.get('seed20', {}).get('rel_mean'))} | {f(s.get('seed7', {}).get('rel_mean'))} |")
    return "\n".join(lines)


#: config groups that are parts of the seed's latent pipeline: choosing one means that pipeline
LATENT_PARTS = ("extractor", "converter", "miner", "features")


def latent_parts_mean_latent(argv: list[str]) -> list[str]:
    """Command-line overrides with ``backend=latent`` added when they choose a part of the
    latent pipeline (``extractor=vae converter=mlp``, the design card's command) or the seed's
    ``experiment=paper`` without choosing a backend; the default backend is ``rig_regions``.
    """
    keys = [a.split("=", 1)[0].lstrip("+~") for a in argv if "=" in a and not a.startswith("-")]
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
    """run.py's job: :func:`run` with the multirun's output folder, and an input error (a file
    or folder that cannot be used) ended as one line on stderr and exit status 2, no traceback.

    ``debug=true`` or ``HYDRA_FULL_ERROR=1`` show the traceback; in a multirun the error goes to
    Hydra so that the sweep goes on and its summary row says why the job failed.
    """
    import os

    from .errors import InputError

    cfg.output_dir = output_dir_for_job(cfg)
    try:
        return run(cfg)
    except InputError as e:
        if cfg.get("debug") or os.environ.get("HYDRA_FULL_ERROR") == "1" or _in_multirun():
            raise
        print(f"blendforge: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def _in_multirun() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except (ImportError, ValueError):
        return False


def output_dir_for_job(cfg) -> str:
    """In a Hydra multirun, each job writes to ``output_dir/<its overrides>``."""
    if _in_multirun():
        from hydra.core.hydra_config import HydraConfig

        job = HydraConfig.get().job
        sub = job.override_dirname or f"job{job.num}"
        return str(Path(cfg.output_dir) / sub.replace("/", "_"))
    return str(cfg.output_dir)


try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra is a dependency
    _HydraCallback = object


_PLACES = ("output_dir", "tracking", "source.path", "target.path", "target.groundtruth", "viewer")


class SweepSummary(_HydraCallback):
    """Hydra callback: prints a table of every job of a multirun when the sweep ends."""

    def __init__(self) -> None:
        self.results: list[dict[str, Any]] = []
        self.overrides: list[str] = []

    def on_job_end(self, config, job_return, **kwargs) -> None:
        try:
            value = job_return.return_value
        except Exception as e:  # a failed job: keep the table going
            value = {"backend": f"failed: {type(e).__name__}: {e}"}
        if isinstance(value, dict):
            self.results.append(value)
            # the table names a run by what it chose, not by where it wrote
            shown = [o for o in job_return.overrides or [] if not o.split("=", 1)[0].lstrip("+~").startswith(_PLACES)]
            self.overrides.append(" ".join(shown))

    def on_multirun_end(self, config, **kwargs) -> None:
        if self.results:
            table = sweep_table(self.results, self.overrides)
            print("\nsweep summary (relative error |R-G|/|G-N|, lower is better)\n" + table)
            out = Path(str(config.output_dir))
            if out.is_dir():
                (out / "sweep_summary.md").write_text(table + "\n")
