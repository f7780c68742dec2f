"""Trials as jobs for a backend (:mod:`cutlab.parallel`): one function runs one trial and returns its
results row and its log's bytes; the driver writes the log.

Shared by baseline tuning, MPC tuning and evaluation campaigns. Each worker runs torch on one
thread (workers are the parallelism; one thread per MPC is also what the latency benchmark
measures), and loads a model once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cutlab.atomic import write_bytes_atomic
from cutlab.eval.specs import MPC_VARIANTS, ControllerSpec, ShippedModel, build, install_models, ship_models
from cutlab.parallel import Backend, run_unordered
from cutlab.paths import sidecar_path
from cutlab.rig.config import RigConfig
from cutlab.rig.objects import ObjectClass
from cutlab.rig.runner import TrialOutcome


@dataclass(frozen=True)
class TrialJob:
    """One trial: object class, instance seed, controller, rig; where its log goes (None: no log)."""

    object: str
    seed: int
    controller: ControllerSpec
    log_path: str | None = None
    rig: RigConfig = field(default_factory=RigConfig)
    objects_files: tuple[str, ...] = ()
    key: str = ""  # the caller's identifier of the job (returned in the row)


@dataclass(frozen=True)
class MpcStepStats:
    """The MPC's per-step statistics over a trial (NaN latencies and zero counts for a controller
    without MPC steps): median and 99th-percentile plan latency (ms), steps, fallbacks to the
    safe action, detected stalls, stall escapes."""

    latency_p50_ms: float = math.nan
    latency_p99_ms: float = math.nan
    steps: int = 0
    fallbacks: int = 0
    stalls: int = 0
    escapes: int = 0

    @classmethod
    def of(cls, ctrl: Any) -> MpcStepStats:
        steps = getattr(ctrl, "steps", None)
        if steps is None:
            return cls()
        lat = np.array([s.latency_s for s in steps], dtype=float) * 1e3
        return cls(latency_p50_ms=float(np.percentile(lat, 50)) if lat.size else math.nan,
                   latency_p99_ms=float(np.percentile(lat, 99)) if lat.size else math.nan,
                   steps=len(steps), fallbacks=int(sum(s.fallback for s in steps)),
                   stalls=int(sum(s.stall for s in steps)), escapes=int(sum(s.escape for s in steps)))

    def to_dict(self) -> dict[str, Any]:
        """As results.parquet's columns name them (``mpc_latency_p50_ms``, ``mpc_steps``, ...)."""
        return {f"mpc_{f.name}": getattr(self, f.name) for f in dataclasses.fields(self)}


def controlled_depth_fraction(ctrl: Any, cut_depth: np.ndarray) -> float:
    """The share of a trial's cut depth done under a planner's control (the MPC's, the push's): the
    depth cut from the step it took over on over the final depth; 0 if it never took over, NaN for a
    controller without a start-up (it is in control throughout) or a trial that cut nothing.

    Args:
        ctrl: the trial's controller (its ``control_index``, the step it took over at).
        cut_depth: the crack depth per control step (m), the trial's ``/cutlab/sim/cut_depth``.
    """
    if not hasattr(ctrl, "control_index") or not len(cut_depth) or cut_depth[-1] <= 0:
        return math.nan
    k = ctrl.control_index
    if k is None:
        return 0.0
    return float((cut_depth[-1] - cut_depth[min(k, len(cut_depth) - 1)]) / cut_depth[-1])


@dataclass(frozen=True)
class JobRow:
    """A finished trial job: the caller's key, the controller's name, the trial's outcome, the
    MPC's step statistics and the share of the cut done under the planner's control."""

    key: str
    controller: str
    outcome: TrialOutcome
    mpc: MpcStepStats
    controlled_depth_fraction: float = math.nan

    def record(self) -> dict[str, Any]:
        """The row as JSON data, as results.parquet and the tuning journal hold it: ``key``,
        ``controller``, the outcome's fields, the MPC's statistics, ``controlled_depth_fraction``."""
        return {"key": self.key, "controller": self.controller, **self.outcome.to_dict(),
                **self.mpc.to_dict(), "controlled_depth_fraction": self.controlled_depth_fraction}


@dataclass(frozen=True)
class JobOutput:
    """What a worker sends back: the results row, and the trial's log and MPC sidecar as bytes
    (the driver writes them: workers may run on machines that cannot see its folders)."""

    row: JobRow
    log: bytes | None = None
    sidecar: bytes | None = None


@dataclass(frozen=True)
class JobContext:
    """What every job of a batch shares, sent once per worker batch rather than read from the
    driver's files: the object classes the jobs name (parsed on the driver, extra TOML files
    included) and, for workers that cannot read the driver's folders, the model packages."""

    classes: dict[tuple[str, tuple[str, ...]], ObjectClass]
    models: dict[str, ShippedModel] = field(default_factory=dict)

    @classmethod
    def of(cls, jobs: list[TrialJob], ship: bool) -> JobContext:
        from cutlab.rig.objects import get_object

        classes = {(j.object, j.objects_files): get_object(j.object, j.objects_files) for j in jobs}
        folders = {d for j in jobs for d in (j.controller.model_dir, *j.controller.ensemble) if d}
        models = ship_models(folders) if ship else {}
        return cls(classes, models)


def run_job(job: TrialJob, context: JobContext | None = None) -> JobOutput:
    """Run one trial (top-level, so pools can pickle it); encode its log and sidecar if asked.
    Without a ``context`` the job reads its object class here."""
    from cutlab.logs.trial_mcap import encode_trial
    from cutlab.rig.objects import get_object
    from cutlab.rig.runner import run_trial

    if context is not None and context.models:
        install_models(context.models)
    spec = job.controller
    if spec.name in MPC_VARIANTS:  # the optimizer's sampling follows the trial's seed
        spec = dataclasses.replace(spec, config=dataclasses.replace(spec.config, seed=job.seed))
    ctrl = build(spec)
    obj = (context.classes[(job.object, job.objects_files)] if context is not None
           else get_object(job.object, job.objects_files))
    res = run_trial(obj, ctrl, job.seed, job.rig)
    row = JobRow(job.key, job.controller.name, res.outcome, MpcStepStats.of(ctrl),
                 controlled_depth_fraction(ctrl, res.record.sim["cut_depth"]))
    if job.log_path is None:
        return JobOutput(row)
    sidecar = None
    if hasattr(ctrl, "sidecar"):
        import io

        buf = io.BytesIO()
        np.savez(buf, **ctrl.sidecar())
        sidecar = buf.getvalue()
    return JobOutput(row, encode_trial(res.record, res.mjcf), sidecar)


def _save(job: TrialJob, out: JobOutput) -> None:
    """The driver's half of a job: the log, then its sidecar, each atomically (a row is written
    after both, so a trial with a row has its files)."""
    if job.log_path is None or out.log is None:
        return
    write_bytes_atomic(Path(job.log_path), out.log)
    if out.sidecar is not None:
        write_bytes_atomic(Path(sidecar_path(job.log_path)), out.sidecar)


def run_jobs(jobs: Iterable[TrialJob], backend: Backend | None = None,
             on_done: Callable[[JobRow], None] | None = None) -> list[JobRow]:
    """Run jobs on ``backend`` (default: a process per core) and return their rows in completion
    order; each job's log is written here as it finishes, then ``on_done(row)`` is called (it may
    persist the row, so a killed run keeps every finished trial)."""
    jobs = list(jobs)
    backend = backend or Backend()
    rows: list[JobRow] = []
    context = JobContext.of(jobs, ship=backend.name == "ray")
    done = run_unordered(run_job, jobs, backend, shared=context, one_thread=True)
    for i, out in done:
        _save(jobs[i], out)
        rows.append(out.row)
        if on_done:
            on_done(out.row)
    return rows
