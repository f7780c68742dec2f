"""Trials as jobs for a process pool: one function runs one trial and returns its results row.

Shared by baseline tuning, MPC tuning and evaluation campaigns. Each worker process runs torch on
one thread (workers are the parallelism; one thread per MPC is also what the latency benchmark
measures), and loads a model once.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cutlab.eval.controllers import MPC_VARIANTS, ControllerSpec, build
from cutlab.paths import sidecar_path
from cutlab.rig.config import RigConfig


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


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def _latency_stats(ctrl: Any) -> dict[str, Any]:
    steps = getattr(ctrl, "steps", None)
    if steps is None:
        return {"mpc_latency_p50_ms": math.nan, "mpc_latency_p99_ms": math.nan, "mpc_steps": 0,
                "mpc_fallbacks": 0, "mpc_stalls": 0}
    lat = np.array([s.latency_s for s in steps], dtype=float) * 1e3
    return {"mpc_latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else math.nan,
            "mpc_latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else math.nan,
            "mpc_steps": len(steps),
            "mpc_fallbacks": int(sum(s.fallback for s in steps)),
            "mpc_stalls": int(sum(s.stall for s in steps))}


def run_job(job: TrialJob) -> dict[str, Any]:
    """Run one trial (top-level, so pools can pickle it); write its log and MPC sidecar if asked."""
    from cutlab.atomic import write_bytes_atomic
    from cutlab.rig.objects import get_object
    from cutlab.rig.runner import run_trial

    spec = job.controller
    if spec.name in MPC_VARIANTS:  # the optimizer's sampling follows the trial's seed
        spec = dataclasses.replace(spec, config=dataclasses.replace(spec.config, seed=job.seed))
    ctrl = build(spec)
    res = run_trial(get_object(job.object, job.objects_files), ctrl, job.seed, job.rig,
                    log_path=job.log_path)
    row: dict[str, Any] = {"key": job.key, "controller": job.controller.name, **res.outcome,
                           **_latency_stats(ctrl)}
    if job.log_path is not None and hasattr(ctrl, "sidecar"):
        import io

        buf = io.BytesIO()
        np.savez(buf, **ctrl.sidecar())
        write_bytes_atomic(Path(sidecar_path(job.log_path)), buf.getvalue())
    return row


def run_jobs(jobs: Iterable[TrialJob], workers: int = 0,
             on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run jobs in ``workers`` processes (0: all cores; 1: in this process) and return their rows
    in completion order; ``on_done(row)`` is called as each finishes (it may persist the row, so a
    killed run keeps every finished trial)."""
    jobs = list(jobs)
    rows: list[dict[str, Any]] = []
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(jobs) <= 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for job in jobs:
                rows.append(run_job(job))
                if on_done:
                    on_done(rows[-1])
        finally:
            torch.set_num_threads(threads)
        return rows
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), initializer=_init_worker) as pool:
        futures = [pool.submit(run_job, job) for job in jobs]
        try:
            for fut in as_completed(futures):
                rows.append(fut.result())
                if on_done:
                    on_done(rows[-1])
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return rows
