"""Sweeps (``python run.py -m ...``): one run folder per job, one summary row per job.

``python run.py -m target.path=A,B,C output_dir=DIR`` writes ``DIR/<A's name>/``, ``DIR/<B's
name>/`` ... (two targets with one name get their parent folder's name too), and a sweep over
other keys adds the swept values: ``DIR/<target>/backend=wrap/``. ``DIR/sweep_summary.md`` has one
row per job; a job that fails says why in its row, and the others go on. The same holds under
``hydra/launcher=joblib`` and ``hydra/launcher=ray``: the jobs' rows travel through a folder of
job records that the sweep's callback (:class:`SweepSummary`) makes in ``on_multirun_start`` and
reads in ``on_multirun_end``; its address and the sweep's layout reach jobs in other processes
through the ``BLENDFORGE_SWEEP`` environment variable (set before any worker starts).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

SWEEP_ENV = "BLENDFORGE_SWEEP"

#: overrides that say where a run reads or writes, not what it chooses: left out of run names
PLACES = ("output_dir", "tracking", "source.path", "target.path", "target.groundtruth", "viewer", "hydra")

try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra is a dependency
    _HydraCallback = object


def in_multirun() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except (ImportError, ValueError):
        return False


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def _is_place(key: str) -> bool:
    return key.startswith(PLACES)


def _job_overrides() -> list[tuple[str, str]]:
    from hydra.core.hydra_config import HydraConfig

    return [(_key(o), o.split("=", 1)[1]) for o in HydraConfig.get().overrides.task if "=" in o]


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.=," else "_" for c in name).strip(".") or "_"


def _sweep_info() -> dict[str, Any]:
    try:
        return json.loads(os.environ.get(SWEEP_ENV) or "{}")
    except json.JSONDecodeError:
        return {}


def character_names(paths: list[str]) -> dict[str, str]:
    """path -> a folder name for its run: the file or folder name (without suffix), with parent
    folder names put in front until every path's name is unique."""
    def parts(p):
        q = Path(p).expanduser().resolve()
        return [q.stem if q.suffix.lower() in (".glb", ".gltf", ".vrm", ".npz", ".obj") else q.name] + \
            [a.name for a in q.parents if a.name]

    split = {p: parts(p) for p in dict.fromkeys(paths)}
    depth = dict.fromkeys(split, 1)
    while True:
        names = {p: "_".join(reversed(s[:depth[p]])) for p, s in split.items()}
        groups: dict[str, list[str]] = {}
        for p, n in names.items():
            groups.setdefault(n, []).append(p)
        grow = [p for g in groups.values() if len(g) > 1 for p in g if depth[p] < len(split[p])]
        if not grow:
            return {p: _safe(n) for p, n in names.items()}
        for p in grow:
            depth[p] += 1


def job_output_dir(cfg) -> str:
    """The run folder of this job: ``output_dir`` in a single run; in a multirun
    ``output_dir/<target name>/<swept overrides>`` (either part left out where empty)."""
    if not in_multirun():
        return str(cfg.output_dir)
    from hydra.core.hydra_config import HydraConfig

    info, overrides = _sweep_info(), _job_overrides()
    parts = []
    if "target.path" in dict(overrides):
        tp = str(cfg.target.path)
        parts.append(info.get("names", {}).get(tp) or character_names([tp])[tp])
    if "swept" in info:
        sub = ",".join(f"{k}={v}" for k, v in overrides if k in info["swept"] and not _is_place(k))
    else:  # a job started without the sweep's callback (a remote worker): Hydra's own name
        sub = HydraConfig.get().job.override_dirname
    if sub:
        parts.append(_safe(sub))
    if not parts:
        parts.append(f"job{HydraConfig.get().job.num}")
    return str(Path(str(cfg.output_dir)).joinpath(*parts))


def record_job(cfg, base: str, result: dict[str, Any] | None = None, error: str | None = None,
               kind: str = "ok", seconds: float = 0.0) -> dict[str, Any]:
    """Write this job's row for the sweep summary (and return it)."""
    from hydra.core.hydra_config import HydraConfig

    hc = HydraConfig.get()
    shown = " ".join(f"{k}={v}" for k, v in _job_overrides() if not _is_place(k))
    tp = (cfg.get("target") or {}).get("path")
    row = {"job": int(hc.job.num), "run": shown, "target": str(tp) if tp else "(demo target)",
           "backend": str(cfg.backend._name_), "status": "ok" if error is None else kind,
           "error": error, "output_dir": None if error else str(cfg.output_dir), "base": base,
           "summary": (result or {}).get("summary", {}), "seconds": round(seconds, 2)}
    records = _sweep_info().get("records")
    if records and Path(records).is_dir():
        (Path(records) / f"job{row['job']:05d}.json").write_text(json.dumps(row))
    return row


def sweep_table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of a sweep's jobs (rows as :func:`record_job` writes them)."""
    lines = ["| run | target | backend | status | rel_mean | rel_median | rel_global | cos_mean | seconds |",
             "|---|---|---|---|---|---|---|---|---|"]
    f = lambda x: f"{x:.3f}" if isinstance(x, float) else "-"  # noqa: E731
    for r in rows:
        a = r.get("summary", {}).get("all", {})
        status = "ok" if r["status"] == "ok" else f"failed: {r['error']}".replace("|", "\\|").replace("\n", " ")
        target = Path(r["target"]).name if r["target"] != "(demo target)" else r["target"]
        lines.append(f"| {r['run'] or '(defaults)'} | {target} | {r['backend']} | {status} | "
                     f"{f(a.get('rel_mean'))} | {f(a.get('rel_median'))} | {f(a.get('rel_global'))} | "
                     f"{f(a.get('cos_mean'))} | {r.get('seconds', 0):.1f} |")
    return "\n".join(lines)


class SweepSummary(_HydraCallback):
    """Hydra callback: lays out the sweep's run folders, prints and writes ``sweep_summary.md``
    when the sweep ends, and ends the command with status 2 (input errors) or 1 when a job failed."""

    def on_multirun_start(self, config, **kwargs) -> None:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        overrides = OverridesParser.create().parse_overrides(list(config.hydra.overrides.task))
        swept, targets = [], []
        for o in overrides:
            key = o.get_key_element().lstrip("+~")
            try:
                values = list(o.sweep_string_iterator()) if o.is_sweep_override() else [o.get_value_element_as_str()]
            except Exception:  # interval(...) and other sweeper-made values: not enumerable, but swept
                values = [None, None]
            if o.is_sweep_override() and len(values) > 1:
                swept.append(key)
            if key == "target.path":
                targets += [v for v in values if v is not None]
        self.records = tempfile.mkdtemp(prefix="blendforge-sweep-")
        os.environ[SWEEP_ENV] = json.dumps({"records": self.records, "swept": swept,
                                            "names": character_names(targets) if targets else {}})

    def on_multirun_end(self, config, **kwargs) -> None:
        records = getattr(self, "records", None)
        if not records:
            return
        rows = [json.loads(p.read_text()) for p in sorted(Path(records).glob("job*.json"))]
        shutil.rmtree(records, ignore_errors=True)
        os.environ.pop(SWEEP_ENV, None)
        if not rows:
            return
        table = sweep_table(rows)
        print("\nsweep summary (relative error |R-G|/|G-N|, lower is better)\n" + table)
        bases = [r["base"] for r in rows]
        out = Path(os.path.commonpath([str(Path(b).resolve()) for b in bases]))
        out.mkdir(parents=True, exist_ok=True)
        (out / "sweep_summary.md").write_text(table + "\n")
        (out / "sweep_summary.json").write_text(json.dumps(rows, indent=1))
        failed = [r for r in rows if r["status"] != "ok"]
        print(f"wrote {out / 'sweep_summary.md'}: {len(rows) - len(failed)} of {len(rows)} jobs ran")
        if failed:
            print(f"blendforge: {len(failed)} of {len(rows)} jobs failed (their rows say why)", file=sys.stderr)
            sys.stdout.flush()
            raise SystemExit(2 if all(r["status"] in ("input", "resource") for r in failed) else 1)
