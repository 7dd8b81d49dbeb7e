"""The run folder: everything one run writes, in one place, written atomically.

    blendshapes/<arkitName>.obj   target vertex order and polygons, one per generated shape
    <target>.glb, <target>.usdc   the neutral with the shapes as named morph targets / blend shapes
    arkit_mapping.json            shape -> GLB morph target, OBJ, USD path, Live Link Face column
    metrics.json                  per-shape and summary metrics (when ground truth is known) and the
                                  backend's report: the same for the same inputs, config and seed
    timings.json, memory.json     seconds and peak resident memory (MB) per stage (apart, so that
                                  metrics.json repeats exactly)
    shape_sources.json            where each shape came from (backends that say)
    config.yaml                   the resolved config
    grid.png, report.html         source / result / ground truth at a glance
    landmarks/, expressions/      detected landmarks, transferred expressions (when there are)

A failed or interrupted run leaves no folder (and an earlier good one where it was).
"""
from __future__ import annotations

import dataclasses
import html
import json
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from . import arkit
from .character import Character
from .errors import BlendforgeError
from .io import atomic_folder, write_character_glb, write_objs
from .orientation import as_read, turn_points, turn_shapes


def write_run_folder(out_dir: Path, cfg: dict[str, Any], source: Character, target: Character,
                     shapes: dict[str, np.ndarray], truth: dict[str, np.ndarray] | None,
                     metrics: dict[str, Any], landmarks: dict[str, tuple[Character, dict]],
                     expressions: tuple[dict, dict] | None, timer, moved=None) -> None:
    """Write the run folder of one run (see the module docstring); ``metrics`` gains the
    lists of detected landmarks and expressions and the timings, as written.

    A target turned for the work (``target.turn``) is written as it was read: its files get the
    shapes turned back; the pictures show it turned, facing the camera."""
    title = f"{metrics['backend']}: {source.name} -> {target.name}"
    back = None if target.turn is None else target.turn.T
    with atomic_folder(out_dir) as tmp:
        with timer("write"):
            if moved is not None and back is not None:
                moved = dataclasses.replace(moved, mesh_shapes={k: turn_shapes(v, back) for k, v in moved.mesh_shapes.items()})
            write_outputs(tmp, as_read(target), turn_shapes(shapes, back), moved)
            from omegaconf import OmegaConf

            (tmp / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(cfg)))
        for side, (ch, rep) in landmarks.items():
            from .io import write_landmarks
            from .landmarks import landmark_picture

            (tmp / "landmarks").mkdir(exist_ok=True)
            write_landmarks(tmp / "landmarks" / f"{side}_landmarks.json", ch.landmarks)
            landmark_picture(ch, ch.landmarks, rep).save(tmp / "landmarks" / f"{side}_landmarks.png")
        metrics["landmarks_detected"] = sorted(landmarks)
        if landmarks:
            # the features whose points were moved onto the rims of the mesh's own holes, per side
            metrics["landmarks_on_openings"] = {side: list(rep.get("openings", [])) for side, (_, rep) in landmarks.items()}
        if expressions:
            from .expressions import expressions_picture

            (tmp / "expressions").mkdir()
            write_objs({tmp / "expressions" / f"{n}.obj": (turn_points(x, back), f"blendforge: expression {n} of {target.name}")
                        for n, x in expressions[1].items()}, target.polygons, target.texcoords, target.face_texcoords)
            expressions_picture(source, target, *expressions,
                                title=f"{metrics['backend']}: expression transfer").save(tmp / "expressions.png")
            metrics["expressions"] = list(expressions[1])
        with timer("picture"):
            from .evaluation import grid_picture

            grid_picture(source, target, shapes, truth, title=title).save(tmp / "grid.png")
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=1))
        if metrics["report"].get("sources"):  # where each shape came from (also an MLflow artifact)
            (tmp / "shape_sources.json").write_text(json.dumps(metrics["report"]["sources"], indent=1))
        metrics["timings"] = timer.seconds
        (tmp / "timings.json").write_text(json.dumps(timer.seconds, indent=1))
        (tmp / "memory.json").write_text(json.dumps({"peak_resident_mb": timer.peak_mb}, indent=1))
        write_report(tmp, metrics)


UNITS_IN_METRES = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001}


def write_outputs(folder: Path, target: Character, shapes: dict[str, np.ndarray], moved=None) -> None:
    """``blendshapes/<arkitName>.obj``, ``<target>.glb``, ``<target>.usdc`` and
    ``arkit_mapping.json``, all in the target's vertex order.

    A glTF target's GLB is a copy of the input file with the shapes added to the head (materials,
    skins, nodes, the other meshes and the artist's own targets kept). With other meshes moved
    (``moved``, a :class:`framework.parts.PartsResult`): ``parts/<mesh>/<arkitName>.obj`` per moved
    mesh (its own vertex order), the shapes added to each in the GLB too, and the USD has one mesh
    per part. A target read from its own kind of file also gets that file back with the shapes in
    it: ``<target>.vrm`` (perfect-sync expressions), ``<target>.pmx``
    (:func:`framework.io.pmx.write_pmx_with_morphs`), ``<target>.fbx`` / ``.blend`` (:func:`_blender_file`)."""
    from .io.usd import write_usd

    (folder / "blendshapes").mkdir()
    write_objs({folder / "blendshapes" / f"{n}.obj": (s, f"blendforge: ARKit blendshape {n} of {target.name}")
                for n, s in shapes.items()}, target.polygons, target.texcoords, target.face_texcoords, target.groups)
    meshes = {m.name: m for m in target.meshes or []}
    moved_meshes = {k: v for k, v in (moved.mesh_shapes if moved is not None else {}).items() if k in meshes}
    mesh_offsets = {k: {n: x - meshes[k].neutral for n, x in v.items()} for k, v in moved_meshes.items()}
    for mname, mshapes in moved_meshes.items():
        d = folder / "parts" / _safe(mname)
        d.mkdir(parents=True)
        m = meshes[mname]
        write_objs({d / f"{n}.obj": (x, f"blendforge: ARKit blendshape {n} of {target.name}'s {mname}")
                    for n, x in mshapes.items()}, m.triangles)
    glb = folder / f"{target.name}.glb"
    copied = _from_gltf(target)
    vrm = copied and str(target.source).lower().endswith(".vrm")
    if copied:
        from .io.gltf import write_gltf_with_shapes

        fm = target.file_mesh
        edits = {fm["index"]: {n: s - target.neutral for n, s in shapes.items()}}
        mats, sizes = {fm["index"]: fm["matrix"]}, {fm["index"]: fm["primitive_sizes"]}
        for mname in moved_meshes:
            m = meshes[mname]
            edits[m.index] = mesh_offsets[mname]
            mats[m.index], sizes[m.index] = m.matrix, m.primitive_sizes
        clips = write_gltf_with_shapes(target.source, glb, edits, mats, sizes)
        if vrm:                                           # the same file, named for VRM apps
            shutil.copyfile(glb, folder / f"{target.name}.vrm")
    else:
        clips = []
        write_character_glb(glb, target, shapes)
    offsets = {n: s - target.neutral for n, s in shapes.items()}
    pmx = None
    if str(target.source).lower().endswith(".pmx") and Path(target.source).exists():
        from .io.pmx import write_pmx_with_morphs

        pmx = folder / f"{target.name}.pmx"
        write_pmx_with_morphs(target.source, pmx, offsets)
    own = _blender_file(folder, target, offsets, mesh_offsets)
    extra = [(_safe(k), meshes[k].neutral, meshes[k].triangles, mesh_offsets[k]) for k in moved_meshes]
    write_usd(folder / f"{target.name}.usdc", target.neutral, target.polygons, offsets,
              meters_per_unit=UNITS_IN_METRES.get(target.units), parts=extra)
    mapping = {"target": target.name, "vertices": target.n_vertices, "units": target.units,
               "shapes": [{"arkit": n, "glb_morph_target": k, "obj": f"blendshapes/{n}.obj",
                           "usd_blend_shape": f"/Root/Head/{n}",
                           "live_link_column": arkit.capitalized(n), "mirror": arkit.MIRROR[n]}
                          for k, n in enumerate(shapes)],
               "missing": [n for n in arkit.ARKIT_NAMES if n not in shapes]}
    if pmx is not None:
        mapping["pmx"] = (f"{pmx.name}: the input model with a vertex morph per shape, named as ARKit names it "
                          f"(after the model's own morphs; one it had under that very name is rewritten in place, "
                          f"one it had under another spelling, such as eyeBlink_L, is kept as it was)")
    if own is not None:
        mapping["blender_file"] = own
    if vrm:
        mapping["vrm"] = (f"{target.name}.vrm: the VRM with the shapes as morph targets and {len(clips)} expressions "
                          f"(blend shape clips) named as perfect sync names them (EyeBlinkLeft ...), each binding its "
                          f"shape on every mesh it moves; an expression the file had already is kept")
        mapping["vrm_expressions"] = clips
    if copied:
        mapping["shapes"] = [{k: v for k, v in e.items() if k != "glb_morph_target"} for e in mapping["shapes"]]
        mapping["glb_morph_targets"] = "by name (extras.targetNames): the file's own targets come first"
    if moved_meshes:
        mapping["parts"] = [{"mesh": k, "vertices": int(len(meshes[k].neutral)), "obj": f"parts/{_safe(k)}/",
                             "usd": f"/Root/{_safe(k)}"} for k in moved_meshes]
    (folder / "arkit_mapping.json").write_text(json.dumps(mapping, indent=1))


def _from_gltf(target: Character) -> bool:
    """Whether ``<target>.glb`` is a copy of the glTF the target was read from (an .fbx/.blend's
    too, through its exported GLB): its materials, skins, nodes, other meshes and own targets kept."""
    src = str(target.source or "")
    return bool(target.file_mesh) and src.lower().endswith((".glb", ".gltf", ".vrm")) and Path(src).exists()


def _blender_file(folder: Path, target: Character, offsets: dict[str, np.ndarray],
                  mesh_offsets: dict[str, dict[str, np.ndarray]]) -> str | None:
    """An .fbx / .blend target's file saved again as ``<target>.fbx`` / ``.blend`` with the shapes as
    shape keys of the head object (and of each moved part). A key of exactly that name is replaced
    (a rerun updates it); a shape the file has under another spelling (``eyeBlink_L``) is left as
    the artist made it and not added (two keys meaning one shape would make the file ambiguous), as
    are a part's own ARKit keys. What was written, or why not, for arkit_mapping.json; None for
    other targets. Blender failing here costs the file, not the run."""
    src = (target.file_mesh or {}).get("blender_file")
    if not src or not Path(src).exists():
        return None
    from .io.blender_file import write_with_shape_keys

    exact = set(target.file_mesh.get("target_names", []))     # the file's own spellings
    own = {n: d for n, d in offsets.items() if n not in target.blendshapes or n in exact}
    parts = {m.name: m for m in target.meshes or []}
    edits = {target.file_mesh["name"]: own}
    for k, shapes in mesh_offsets.items():
        edits[k] = {n: d for n, d in shapes.items() if n not in parts[k].blendshapes}
    edits = {k: v for k, v in edits.items() if v}
    if not edits:
        return f"not written: {Path(src).name} has every shape already"
    out = folder / f"{target.name}{Path(src).suffix.lower()}"
    try:
        write_with_shape_keys(src, out, edits)
    except BlendforgeError as e:
        warnings.warn(f"{out.name} not written: {e}", stacklevel=2)
        return f"not written: {e}"
    kept = sorted(set(offsets) - set(own))
    return (f"{out.name}: {Path(src).name} with a shape key per shape, named as ARKit names it, on "
            f"{', '.join(edits)}" + (f" (the shapes it had under other names, {', '.join(kept)}, left as they were)"
                                     if kept else ""))


def _safe(name: str) -> str:
    """A file and USD prim name for a mesh name."""
    import re

    out = re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or "mesh"
    return out if not out[0].isdigit() else "_" + out


def write_report(folder: Path, metrics: dict[str, Any]) -> None:
    """A small HTML page: the grid picture, the summary and the per-shape table."""
    rows = []
    per = metrics.get("per_shape", {})
    sources = metrics.get("report", {}).get("sources") or {}
    src = lambda n: f"<td style='text-align:left'>{html.escape(str(sources.get(n, '')))}</td>" if sources else ""  # noqa: E731
    for n, m in sorted(per.items(), key=lambda kv: -kv[1]["rel"]):
        size = f"{m['size']:.2f}" if "size" in m else "-"
        rows.append(f"<tr><td>{html.escape(n)}</td><td>{m['rel']:.3f}</td><td>{m['cos']:.3f}</td><td>{size}</td>"
                    f"<td>{m['mean_dist']:.4g}</td>{src(n)}</tr>")
    if not per:  # no ground truth: still say where each shape came from
        rows = [f"<tr><td>{html.escape(n)}</td><td>-</td><td>-</td><td>-</td><td>-</td>{src(n)}</tr>" for n in sources]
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
<h2>Per shape (worst first)</h2><p>size: how far the shape moves against the truth (2: twice as far).</p><table><tr><th>shape</th><th>rel</th><th>cos</th><th>size</th><th>mean dist</th>{"<th>made from</th>" if sources else ""}</tr>{''.join(rows)}</table>
{_parts_html(metrics)}{_landmarks_html(metrics)}{_backend_report_html(metrics.get("report", {}))}
<h2>Timings (s)</h2><pre>{html.escape(json.dumps(metrics['timings'], indent=1))}</pre></body></html>"""
    (folder / "report.html").write_text(page)


def _parts_html(metrics: dict[str, Any]) -> str:
    """Whole heads: each part's kind and why, its score per kind, and how far the skin passes
    into the closed parts."""
    parts = metrics.get("parts") or {}
    if not parts:
        return ""
    esc = html.escape
    pen = metrics.get("penetration") or {}
    def depth(n):
        return f"{max(pen[n].values()):.3f} ({esc(max(pen[n], key=pen[n].get))})" if n in pen else "-"

    rows = "".join(
        f"<tr><td>{esc(n)}</td><td>{esc(p['kind'])}</td><td>{p['vertices']}</td><td>{p.get('shapes_moved', 0)}</td>"
        f"<td>{depth(n)}</td><td style='text-align:left'>{esc(p.get('rule', ''))}: {esc(p['why'])}</td></tr>"
        for n, p in parts.items())
    scores = "".join(f"<tr><td>{esc(k)}</td><td>{s['rel_mean']:.3f}</td><td>{s['rel_global']:.3f}</td>"
                     f"<td>{s['cos_mean']:.3f}</td><td>{s['n_shapes']}</td></tr>"
                     for k, s in (metrics.get("part_scores") or {}).items())
    scores = (f"<h3>Error per kind of part</h3><table><tr><th>kind</th><th>rel mean</th><th>rel global</th>"
              f"<th>cos mean</th><th>shapes moving it</th></tr>{scores}</table>") if scores else ""
    return (f"<h2>Parts</h2><p>Pieces and meshes besides the skin, found from the landmarks; each moves by its "
            f"kind (set one with <code>target.parts={{NAME: KIND}}</code>). Penetration: the deepest skin vertex "
            f"inside the part beyond the neutral's own overlap, in eye distances, and its shape.</p>{scores}"
            f"<table><tr><th>part</th><th>kind</th><th>vertices</th><th>shapes moved</th><th>penetration</th>"
            f"<th>rule: why</th></tr>{rows}</table>")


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


