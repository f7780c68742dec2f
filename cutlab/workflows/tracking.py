"""Run tracking in MLflow (the optional extra ``cutlab[track]``): training runs and campaigns.

cutlab's own records (``runs/<id>/``, ``reports/<id>/``) stay the source of truth; tracking copies
what they hold into an MLflow tracking store so that a researcher browses, filters and compares
them with the tools they know (``mlflow ui --backend-store-uri sqlite:///<home>/mlflow.db``):

- a training run: its configuration as params (``model.hidden``, ``train.lr``, ``dataset.ref``,
  ...), the loss per epoch per stage as metrics (``full/val_mse`` at step = epoch), the held-out
  position RMSE per horizon block (``eval/model_rmse_mm`` at step = block), and run.json,
  metrics.parquet, the figures, evaluation.json and the model package as artifacts;
- a campaign: its protocol as params, per class and controller the mean cutting rate (mm/s),
  completions and trials as metrics (``cake/mpc/rate_mm_s``), and campaign.json,
  results.parquet, the report and its figures as artifacts.

Each cutlab record is one MLflow run, tagged ``cutlab.kind`` and ``cutlab.id``. Tracking is logged
when the command finishes, from the files on disk; tracking the same record again replaces its
MLflow run (tracking is idempotent: one MLflow run per cutlab run or campaign).

The default store is MLflow's SQLite store in the home (``<home>/mlflow.db``, artifacts under
``<home>/mlartifacts/``); ``uri`` names another (``http://host:5000`` for a tracking server).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cutlab.config import ConfigError, flatten, to_table
from cutlab.errors import CutlabError
from cutlab.paths import Home

#: Tracking backends: "none" (the default) or "mlflow".
BACKENDS = ("none", "mlflow")
#: Where MLflow's own rules cap a param value (characters).
_PARAM_LIMIT = 6000
#: MLflow's cap on the entries of one log_batch call.
_BATCH = 1000


@dataclass(frozen=True)
class TrackingConfig:
    """Where and whether to track.

    Attributes:
        backend: "none" or "mlflow".
        uri: the MLflow tracking URI; None: ``sqlite:///<home>/mlflow.db``.
        experiment: the MLflow experiment (made on first use).
    """

    backend: str = "none"
    uri: str | None = None
    experiment: str = "cutlab"

    def validate(self) -> TrackingConfig:
        if self.backend not in BACKENDS:
            raise ConfigError("tracking.backend", f" = {self.backend!r}: use one of {', '.join(BACKENDS)}")
        if not self.experiment.strip():
            raise ConfigError("tracking.experiment", ": must not be empty")
        return self

    @property
    def enabled(self) -> bool:
        return self.backend != "none"


@dataclass(frozen=True)
class TrackedRun:
    """An MLflow run that tracking wrote: where, and its id (for MLflow's client)."""

    uri: str
    experiment: str
    mlflow_run_id: str
    kind: str
    cutlab_id: str


#: Tracking URI schemes MLflow's client takes (a bare path is a file store).
URI_SCHEMES = ("file", "sqlite", "http", "https", "postgresql", "mysql", "mssql", "databricks")


class TrackingError(CutlabError):
    """Tracking failed after the command's own work was saved (exit code 1)."""


def ready(cfg: TrackingConfig) -> TrackingConfig:
    """``cfg`` validated, its backend importable and its URI of a scheme MLflow takes: checked
    before a command's long work, so that a campaign does not run for an hour to fail at tracking it."""
    cfg = cfg.validate()
    if cfg.backend == "mlflow" and cfg.uri is not None:
        scheme = cfg.uri.split("://", 1)[0].split("+", 1)[0] if "://" in cfg.uri else ""
        if scheme and scheme not in URI_SCHEMES:
            raise ConfigError("tracking.uri", f" = {cfg.uri!r}: MLflow takes {', '.join(URI_SCHEMES)} URIs "
                              "(or a folder path)")
    if cfg.backend == "mlflow" and cfg.uri is not None and cfg.uri.startswith(("http://", "https://")):
        _probe(cfg.uri)
    if cfg.backend == "mlflow":
        try:
            import mlflow.tracking  # noqa: F401
        except ImportError:
            raise ConfigError("tracking.backend", _MISSING) from None
    return cfg


def _probe(uri: str, timeout_s: float = 5.0) -> None:
    """An MLflow server answers at ``uri`` (its ``/health``): asked once, before the work, because
    MLflow's client retries an unreachable server for minutes."""
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(f"{uri.rstrip('/')}/health", timeout=timeout_s):
            pass
    except urllib.error.HTTPError:
        return  # something answers (a proxy, a server without /health): MLflow's client says more
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", exc)
        raise ConfigError("tracking.uri", f" = {uri!r}: no MLflow server answers there ({reason})") from None


_MISSING = " = 'mlflow': MLflow is not installed (pip install 'cutlab[track]')"


def tracking_uri(home: Home, cfg: TrackingConfig) -> str:
    return cfg.uri or f"sqlite:///{home.root.resolve() / 'mlflow.db'}"


@contextlib.contextmanager
def _quiet(uri: str, saved: Path) -> Iterator[None]:
    """MLflow's store migrations log INFO lines (alembic) on first use: not the user's business. A
    failure of the store (unreachable, refusing) is a :class:`TrackingError` saying that what the
    command made is saved in ``saved``."""
    from mlflow.exceptions import MlflowException

    loggers = [logging.getLogger(n) for n in ("alembic", "mlflow")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        yield
    except (MlflowException, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise TrackingError(f"tracking in MLflow at {uri} failed ({type(exc).__name__}: {first}); "
                            f"{saved} is saved: the same command again tracks it") from None
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _client(home: Home, cfg: TrackingConfig) -> tuple[Any, str, str]:
    """MLflow's client, the experiment's id and the tracking URI."""
    try:
        from mlflow.tracking import MlflowClient
    except ImportError:
        raise ConfigError("tracking.backend", _MISSING) from None
    uri = tracking_uri(home, cfg)
    client = MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name(cfg.experiment)
    if exp is not None:
        return client, exp.experiment_id, uri
    # With a SQLite store MLflow would put artifacts in ./mlruns of whatever folder the command
    # runs in: keep them in the home beside the database.
    location = (home.root.resolve() / "mlartifacts").as_uri() if cfg.uri is None else None
    return client, client.create_experiment(cfg.experiment, artifact_location=location), uri


def _params(table: Any) -> dict[str, str]:
    """A nested table as MLflow params: dotted keys, values as text (lists comma-joined), each
    within MLflow's length limit."""
    return {k: (",".join(str(x) for x in v) if isinstance(v, list | tuple) else str(v))[:_PARAM_LIMIT]
            for k, v in flatten(table).items()}


def _fresh_run(client: Any, exp_id: str, kind: str, cutlab_id: str, tags: dict[str, str]) -> str:
    """A new MLflow run for ``cutlab_id``, replacing one that tracking wrote before."""
    found = client.search_runs([exp_id], filter_string=f"tags.`cutlab.kind` = '{kind}' and "
                               f"tags.`cutlab.id` = '{cutlab_id}'")
    for old in found:
        client.delete_run(old.info.run_id)
    run = client.create_run(exp_id, run_name=cutlab_id,
                            tags={"cutlab.kind": kind, "cutlab.id": cutlab_id, **tags})
    return run.info.run_id


def _log(client: Any, run_id: str, params: dict[str, str], metrics: list[tuple[str, float, int]]) -> None:
    import time

    from mlflow.entities import Metric, Param

    now = int(time.time() * 1000)
    ps = [Param(k, v) for k, v in params.items()]
    ms = [Metric(k, float(v), now, int(step)) for k, v, step in metrics]
    for i in range(0, len(ps), 100):  # MLflow takes at most 100 params per batch
        client.log_batch(run_id, params=ps[i:i + 100])
    for i in range(0, len(ms), _BATCH):
        client.log_batch(run_id, metrics=ms[i:i + _BATCH])


def _artifacts(client: Any, run_id: str, folder: Path, names: tuple[str, ...]) -> None:
    for name in names:
        path = folder / name
        if path.is_dir():
            client.log_artifacts(run_id, str(path), artifact_path=name)
        elif path.is_file():
            client.log_artifact(run_id, str(path))


def track_training(home: Home, run_dir: Path, cfg: TrackingConfig) -> TrackedRun | None:
    """Copy the training run in ``run_dir`` into MLflow (None when tracking is off)."""
    import pyarrow.parquet as pq

    from cutlab.model.cv import CvDoc
    from cutlab.model.evaluate import PLOT, EvaluationDoc
    from cutlab.model.package import PACKAGE_DIR
    from cutlab.model.runs import DONE, RunDoc
    from cutlab.model.train import CURVES, METRICS

    cfg = ready(cfg)  # installed, reachable: before any MLflow import below
    if not cfg.enabled:
        return None
    doc = RunDoc.load(run_dir)
    with _quiet(tracking_uri(home, cfg), run_dir):
        client, exp_id, uri = _client(home, cfg)
        run_id = _fresh_run(client, exp_id, "training", doc.run_id,
                            {"cutlab.dataset": doc.dataset.ref, "cutlab.status": doc.status})
        params = _params(to_table(doc.config))
        d = doc.dataset
        params.update({"dataset.ref": d.ref, "dataset.pre": d.pre, "dataset.input": str(d.input),
                       "dataset.block_size": str(d.block_size), "dataset.rate_hz": str(d.rate_hz),
                       "seed": str(doc.seed), "stages": ",".join(doc.stages_requested),
                       "parent": str(doc.parent)})
        metrics: list[tuple[str, float, int]] = []
        if (run_dir / METRICS).is_file():
            for r in pq.read_table(run_dir / METRICS).to_pylist():
                metrics.append((f"{r['stage']}/{r['split']}_{r['metric']}", r["value"], r["epoch"]))
        for stage, best in doc.best_val().items():
            if best is not None:
                metrics.append((f"{stage}/best_val", best, 0))
        if EvaluationDoc.exists_in(run_dir):
            ev = EvaluationDoc.load(run_dir)
            for method, values in ev.horizon_rmse_mm.items():
                metrics += [(f"eval/{method}_rmse_mm", v, b) for b, v in enumerate(values, start=1)]
        _log(client, run_id, params, metrics)
        _artifacts(client, run_id, run_dir, (RunDoc.FILE, METRICS, CURVES, EvaluationDoc.FILE, PLOT,
                                             CvDoc.FILE, PACKAGE_DIR))
        client.set_terminated(run_id, "FINISHED" if doc.status == DONE else "KILLED")
    return TrackedRun(uri, cfg.experiment, run_id, "training", doc.run_id)


def track_campaign(home: Home, folder: Path, cfg: TrackingConfig) -> TrackedRun | None:
    """Copy the campaign in ``folder`` (``reports/<id>/``) into MLflow (None when tracking is off)."""
    from cutlab.eval.protocol import RESULTS, CampaignDoc, summary_table
    from cutlab.eval.report.write import FIGURES, REPORT_HTML, REPORT_MD
    from cutlab.eval.stored import load_results

    cfg = ready(cfg)
    if not cfg.enabled:
        return None
    doc = CampaignDoc.load(folder)
    results = load_results(folder)
    with _quiet(tracking_uri(home, cfg), folder):
        client, exp_id, uri = _client(home, cfg)
        run_id = _fresh_run(client, exp_id, "campaign", folder.name, {"cutlab.runs": ",".join(doc.runs)})
        params = _params(to_table(doc.protocol))
        metrics: list[tuple[str, float, int]] = []
        for r in summary_table(results):
            key = f"{r.object}/{r.controller}"
            metrics += [(f"{key}/rate_mm_s", r.rate_mean, 0), (f"{key}/completed", r.completed, 0),
                        (f"{key}/trials", r.trials, 0)]
            if r.rate_std is not None:
                metrics.append((f"{key}/rate_std_mm_s", r.rate_std, 0))
        _log(client, run_id, params, metrics)
        _artifacts(client, run_id, folder, (CampaignDoc.FILE, RESULTS, REPORT_MD, REPORT_HTML, FIGURES))
        client.set_terminated(run_id, "FINISHED")
    return TrackedRun(uri, cfg.experiment, run_id, "campaign", folder.name)


__all__ = ["BACKENDS", "URI_SCHEMES", "TrackedRun", "TrackingConfig", "TrackingError", "ready",
           "track_campaign", "track_training", "tracking_uri"]
