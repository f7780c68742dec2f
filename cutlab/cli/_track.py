"""The tracking options of ``train`` and ``eval``: ``--track`` and ``--track-uri`` (also read from
the environment, ``CUTLAB_TRACK`` and ``CUTLAB_TRACK_URI``, to track every command of a shell)."""

from __future__ import annotations

from typing import Annotated

import typer

from cutlab.workflows.tracking import TrackedRun, TrackingConfig, ready

TrackOption = Annotated[str, typer.Option(
    "--track", envvar="CUTLAB_TRACK", help="Also log to a tracking store: none or mlflow (params, "
    "per-epoch metrics, artifacts; needs cutlab\\[track]; docs/tracking.md).")]
TrackUriOption = Annotated[str | None, typer.Option(
    "--track-uri", envvar="CUTLAB_TRACK_URI", help="MLflow tracking URI (default: "
    "sqlite:///<home>/mlflow.db).")]


def tracking_of(track: str, uri: str | None) -> TrackingConfig:
    """The typed tracking configuration of the two options (a bad backend is a ConfigError, a
    backend not installed an InputError), checked before the command's work."""
    return ready(TrackingConfig(backend=track, uri=uri))


def tracked_lines(tracked: TrackedRun | None) -> list[str]:
    """Where tracking put a run or campaign (nothing when tracking is off)."""
    if tracked is None:
        return []
    return [f"tracked: MLflow run {tracked.mlflow_run_id} in experiment {tracked.experiment!r} "
            f"at {tracked.uri}"]
