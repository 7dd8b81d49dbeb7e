"""Experiment tracking. The only module that imports mlflow.

``make_tracker({"_name_": "mlflow", "uri": ..., "experiment": ...})`` or ``{"_name_": "none"}``.
The default store is ``sqlite:///mlruns.db`` (MLflow 3 refuses the plain ``./mlruns`` file
store); any MLflow tracking URI works (``postgresql://...``, ``http://server:5000``).
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts/lists -> {"a.b.0": value}."""
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(d, (list, tuple)):
        if all(not isinstance(v, (dict, list, tuple)) for v in d):
            out[prefix[:-1]] = list(d)
        else:
            for i, v in enumerate(d):
                out.update(flatten(v, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = d
    return out


class NullTracker:
    """Tracks nothing (``tracking=none``)."""

    run_id: str | None = None

    @contextmanager
    def start(self, run_name: str, params: dict[str, Any]) -> Iterator["NullTracker"]:
        yield self

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        pass

    def log_metric(self, key: str, value: float, step: int | None = None) -> None:
        pass

    def log_artifacts(self, folder: Path) -> None:
        pass


class MLflowTracker(NullTracker):
    """Logs a run to MLflow.

    Args:
        uri: tracking URI (``sqlite:///mlruns.db`` by default, relative to the working folder).
        experiment: experiment name.
        artifact_location: where a new experiment stores artifacts (a folder or URI).
    """

    def __init__(self, uri: str = "sqlite:///mlruns.db", experiment: str = "blendforge",
                 artifact_location: str = "mlartifacts"):
        self.uri = uri
        self.experiment = experiment
        self.artifact_location = artifact_location

    def _mlflow(self):
        try:
            import mlflow
        except ImportError:
            raise ImportError("tracking=mlflow needs mlflow: pip install mlflow "
                              "(or run with tracking=none)") from None
        return mlflow

    @contextmanager
    def start(self, run_name: str, params: dict[str, Any]):
        """One MLflow run: FINISHED when the block ends, KILLED on Ctrl-C or SIGTERM, FAILED on an
        error. Runs this host left RUNNING when killed outright (SIGKILL) are marked KILLED first."""
        mlflow = self._mlflow()
        import logging
        import os
        import socket

        logging.getLogger("alembic").setLevel(logging.WARNING)
        mlflow.set_tracking_uri(self.uri)
        if mlflow.get_experiment_by_name(self.experiment) is None:
            loc = self.artifact_location
            if "://" not in loc:
                loc = Path(loc).resolve().as_uri()
            mlflow.create_experiment(self.experiment, artifact_location=loc)
        exp = mlflow.set_experiment(self.experiment)
        host = socket.gethostname()
        self._end_orphans(mlflow, exp.experiment_id, host)
        run = mlflow.start_run(run_name=run_name, tags={"blendforge.host": host,
                                                        "blendforge.pid": str(os.getpid())})
        try:
            self.run_id = run.info.run_id
            flat = {k: (str(v)[:500] if v is not None else "null") for k, v in flatten(params).items()}
            items = list(flat.items())
            for i in range(0, len(items), 100):
                mlflow.log_params(dict(items[i:i + 100]))
            yield self
        except KeyboardInterrupt:
            mlflow.end_run("KILLED")
            raise
        except BaseException:
            mlflow.end_run("FAILED")
            raise
        mlflow.end_run("FINISHED")

    @staticmethod
    def _end_orphans(mlflow, experiment_id: str, host: str) -> None:
        """Mark KILLED the RUNNING runs of dead blendforge processes on this host."""
        from .processes import pid_alive

        client = mlflow.tracking.MlflowClient()
        for r in client.search_runs([experiment_id], "attributes.status = 'RUNNING'", max_results=200):
            tags = r.data.tags
            if tags.get("blendforge.host") != host or not tags.get("blendforge.pid", "").isdigit():
                continue
            if not pid_alive(int(tags["blendforge.pid"])):
                client.set_terminated(r.info.run_id, "KILLED")

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        clean = {k: float(v) for k, v in metrics.items()
                 if isinstance(v, (int, float)) and math.isfinite(float(v))}
        if clean:
            self._mlflow().log_metrics(clean, step=step)

    def log_metric(self, key: str, value: float, step: int | None = None) -> None:
        self.log_metrics({key: value}, step)

    def log_artifacts(self, folder: Path) -> None:
        self._mlflow().log_artifacts(str(folder))


def log_run(trk: NullTracker, metrics: dict[str, Any], folder: Path) -> None:
    """Everything a finished run tracks: timings, the backend's numbers and histograms, the
    per-shape errors and cosines, the summaries, and the run folder as artifacts."""
    trk.log_metrics({f"time/{k}": v for k, v in metrics.get("timings", {}).items()})
    report = metrics.get("report", {})
    trk.log_metrics({k: v for k, v in report.items() if isinstance(v, (int, float)) and not isinstance(v, bool)})
    for k, v in report.items():  # histograms (lists of counts): one step per bin
        if k.endswith(("histogram_counts", "histogram")) and isinstance(v, list):
            for b, c in enumerate(v):
                trk.log_metric(k, float(c), step=b)
    per = metrics.get("per_shape", {})
    trk.log_metrics({f"bs_err/{n}": m["rel"] for n, m in per.items()})
    trk.log_metrics({f"bs_cos/{n}": m["cos"] for n, m in per.items()})
    trk.log_metrics({f"{sub}/{k}": v for sub, s in metrics.get("summary", {}).items() for k, v in s.items()})
    for kind, s in (metrics.get("part_scores") or {}).items():  # whole heads: per kind of part
        trk.log_metrics({f"part/{kind}/{k}": v for k, v in s.items() if isinstance(v, (int, float))})
        trk.log_metrics({f"part/{kind}/bs_err/{n}": m["rel"] for n, m in s.get("per_shape", {}).items()})
    for part, shapes in (metrics.get("penetration") or {}).items():
        trk.log_metric(f"penetration/{part.replace('/', '.')}", max(shapes.values()))
    trk.log_artifacts(folder)


def make_tracker(cfg: dict[str, Any] | None) -> NullTracker:
    """A tracker from a config node with ``_name_`` in {"mlflow", "none"}."""
    cfg = dict(cfg or {"_name_": "none"})
    name = cfg.pop("_name_", "none")
    if name in ("none", None, False):
        return NullTracker()
    if name == "mlflow":
        return MLflowTracker(**cfg)
    raise ValueError(f"unknown tracking '{name}'; known: mlflow, none")


def read_run_metrics(uri: str, run_id: str) -> dict[str, float]:
    """The latest value of every metric of a run, read back from the store."""
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=uri)
    return dict(client.get_run(run_id).data.metrics)
