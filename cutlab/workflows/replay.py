"""``cutlab replay``: a trained model against one recorded trial log, open loop.

Two questions about a log the model has not driven (a real run, an ingested bag, a rig trial):

* **How well does the model predict it?** The log is resampled and cut into blocks exactly as
  preprocessing does (the run's block size, rate and input), every window of ``H + 1`` consecutive
  blocks is predicted from its first block and its measured inputs, and the per-horizon position
  RMSE (mm) is tabled against the zero-motion, constant-velocity and linear ARX baselines: the
  table ``cutlab runs evaluate`` gives on the same windows (the ARX fitted on the run's own
  training data).
* **What would the MPC have chosen?** The log's pose and wrench samples are streamed through the
  run's MPC (:mod:`cutlab.mpc.deploy`) at the model's rate: each plan's reference force, predicted edge
  path, cost and latency, as if it had been running on that robot (open loop: the robot did not
  follow these plans).

Outputs go to ``reports/replay-<run>-<trial>/``: ``replay.json``, ``replay.md``, the plans as an MPC
sidecar (``plans.mpc.npz``) and ``replay.rrd``, the log with the plans in the Rerun viewer.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cutlab.atomic import sha256_file, write_bytes_atomic, write_json_atomic, write_text_atomic
from cutlab.errors import InputError
from cutlab.model.evaluate import Evaluation, evaluate_windows, format_table
from cutlab.mpc.controller import MpcConfig
from cutlab.mpc.realtime import DEFAULT_THREADS
from cutlab.paths import Home
from cutlab.progress import Progress
from cutlab.rig.interface import TaskContext
from cutlab.trial import TrialLog


@dataclass(frozen=True)
class ReplayConfig:
    """What to replay.

    Attributes:
        run: the training run whose model (and MPC) is replayed.
        log: the trial log (.mcap), or a stored trial's id (or id prefix).
        horizon: blocks predicted per window (0: the model's training horizon).
        plans: also stream the log through the MPC.
        mpc: the MPC's configuration for the plans.
        context: the task as the MPC should know it; None: estimated from the log (table at the
            lowest edge height, sawing centre at the median Y, object top at the edge height of
            first contact).
        threads: torch threads of the MPC (0: torch's default; :mod:`cutlab.mpc.realtime`).
    """

    run: str
    log: Path
    horizon: int = 0
    plans: bool = True
    mpc: MpcConfig = field(default_factory=MpcConfig)
    context: TaskContext | None = None
    threads: int = DEFAULT_THREADS


@dataclass(frozen=True)
class ReplayResult:
    """What a replay measured (``replay.json``)."""

    run: str
    log: str
    folder: str
    windows: int
    horizon: int
    horizon_rmse_mm: dict[str, tuple[float, ...]]
    plans: int
    plan_latency_ms_p50: float | None
    plan_latency_ms_p99: float | None
    context: dict[str, float] | None
    recording: str | None
    threads: int | None = None  # torch threads the MPC planned with
    latency_warning: str | None = None  # the plans' p99 exceeded the time between plans

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def log_windows(log: TrialLog, block_size: int, rate_hz: float, input_kind: str, horizon: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """The windows of ``horizon + 1`` consecutive blocks of one log, as preprocessing cuts them:
    states ``(N, H+1, M, 6)`` (relative position m, force N), inputs ``(N, H+1, M, 3)`` (N)."""
    from cutlab.data.windows import window_starts
    from cutlab.preprocess.blocking import cut_blocks
    from cutlab.preprocess.resample import resample

    if input_kind == "reference_force" and len(log.series.get("reference_force") or ()) < 2:
        raise InputError("the model reads the reference force, which this log does not hold")
    blocks = cut_blocks(resample(log, rate_hz), block_size, input_kind)
    b = len(blocks)
    starts = window_starts(np.zeros(b, np.int64), np.arange(b, dtype=np.int64), horizon)
    if not len(starts):
        raise InputError(f"{b} blocks of {block_size} samples at {rate_hz:g} Hz: fewer than the "
                         f"{horizon + 1} consecutive blocks of one window")
    rows = starts[:, None] + np.arange(horizon + 1)
    return blocks.state[rows].astype(np.float64), blocks.input[rows].astype(np.float64)


def estimated_context(log: TrialLog, control_dt: float, contact_force: float) -> TaskContext:
    """A task context from the log itself (see :class:`ReplayConfig`)."""
    pose, wrench = log.require_pose("the log", "estimating the task context"), log.series["wrench"]
    z, y = pose.values[:, 2], pose.values[:, 1]
    pressed = np.flatnonzero(np.linalg.norm(wrench.values[:, :3], axis=1) > contact_force)
    if pressed.size:
        at = np.searchsorted(pose.t_ns, wrench.t_ns[pressed[0]])
        top = float(z[min(at, len(z) - 1)])
    else:
        top = float(z.max())
    return TaskContext(table_height=float(z.min()), saw_centre_y=float(np.median(y)), object_top=top,
                       control_dt=control_dt)


def replay(home: Home, cfg: ReplayConfig, progress: Progress | None = None) -> ReplayResult:
    """Replay ``cfg.log`` against ``cfg.run``'s model; writes the report folder (see the module doc).

    Raises:
        InputError: no such run or log, a log too short for one window, a model that reads an input
            the log lacks.
    """
    from cutlab.logs.trial_mcap import read_log
    from cutlab.model.package import load_model, package_path
    from cutlab.model.runs import RunDoc, run_dir_of
    from cutlab.store.trials import trial_log

    if cfg.horizon < 0:
        raise InputError(f"--horizon {cfg.horizon}: must be >= 0")
    path = trial_log(home, Path(cfg.log))
    cfg = dataclasses.replace(cfg, log=path)
    run_dir = run_dir_of(home, cfg.run)
    cfg = dataclasses.replace(cfg, run=run_dir.name)  # the whole id, whatever prefix named it
    doc = RunDoc.load(run_dir)
    net, package = load_model(package_path(run_dir))
    log = read_log(path)
    log.require_pose(str(path), "replay (the model predicts positions)")
    h = int(cfg.horizon or package.horizon)
    states, inputs = log_windows(log, package.block_size, package.rate_hz, package.input, h)
    ev: Evaluation = evaluate_windows(net, package, states, inputs, doc.blocks_folder(home),
                                      doc.dataset.fold, progress=progress)
    trial = sha256_file(cfg.log)[:12]
    out = home.reports / f"replay-{cfg.run}-{trial}"
    out.mkdir(parents=True, exist_ok=True)
    planned: dict[str, Any] = {"plans": 0}
    if cfg.plans:
        planned = _plans(home, cfg, log, package.rate_hz, out, progress)
    result = ReplayResult(run=cfg.run, log=str(cfg.log), folder=str(out), windows=ev.windows, horizon=h,
                          horizon_rmse_mm={k: tuple(v) for k, v in ev.horizon_rmse_mm.items()},
                          plans=planned["plans"], plan_latency_ms_p50=planned.get("p50"),
                          plan_latency_ms_p99=planned.get("p99"), context=planned.get("context"),
                          recording=planned.get("recording"), threads=planned.get("threads"),
                          latency_warning=planned.get("warning"))
    write_json_atomic(out / "replay.json", result.to_dict())
    write_text_atomic(out / "replay.md", _markdown(result))
    return result


def _plans(home: Home, cfg: ReplayConfig, log: TrialLog, rate_hz: float, out: Path,
           progress: Progress | None = None) -> dict[str, Any]:
    """Stream the log through the run's MPC; the plans as a sidecar and a recording; their count,
    latency (p50, p99 ms), the context, the recording, the threads and any latency warning."""
    import io
    import warnings

    from cutlab.mpc.deploy import Deployment, drive
    from cutlab.mpc.realtime import RealtimeWarning
    from cutlab.viz.recording import TrialEntry, trial_root, write_recording

    context = cfg.context or estimated_context(log, 1.0 / rate_hz, cfg.mpc.contact_force)
    mpc = Deployment.from_run(home, cfg.run, context, cfg.mpc, threads=cfg.threads)
    with warnings.catch_warnings():  # the result carries it (mpc.warning): said once, by the command
        warnings.simplefilter("ignore", RealtimeWarning)
        drive(mpc, log, progress=progress)
    steps = mpc.steps
    t_start = max(int(log.series["ee_pose"].t_ns[0]), int(log.series["wrench"].t_ns[0]))
    side = mpc.controller.sidecar()
    side["t_ns"] = t_start + side["t_ns"]  # the log's clock
    buf = io.BytesIO()
    np.savez(buf, **side)
    sidecar = out / "plans.mpc.npz"
    write_bytes_atomic(sidecar, buf.getvalue())
    rrd = out / "replay.rrd"
    label = trial_root(log.info).removeprefix("/trials/")
    write_recording(rrd, [TrialEntry(label=label, mcap=Path(cfg.log), sidecar=sidecar)],
                    recording_name=f"replay {cfg.run} on {label}")
    p50, p99 = mpc.latency_ms()
    return {"plans": len(steps), "p50": p50, "p99": p99, "recording": str(rrd), "threads": mpc.threads,
            "warning": mpc.warning,
            "context": {k: float(getattr(context, k)) for k in ("table_height", "saw_centre_y", "object_top",
                                                                "control_dt")}}


def _markdown(r: ReplayResult) -> str:
    lines = [f"# Replay of {r.run} on {Path(r.log).name}", "",
             f"{r.windows} windows of {r.horizon + 1} blocks; position RMSE (mm) per predicted block:", ""]
    lines += format_table(r.horizon_rmse_mm, indent="    ")
    if r.plans:
        lines += ["", f"The MPC, streamed the log open loop, planned {r.plans} times; plan latency "
                      f"p50 {r.plan_latency_ms_p50:.2f} ms, p99 {r.plan_latency_ms_p99:.2f} ms "
                      f"({r.threads} torch thread{'s' if r.threads != 1 else ''})."
                  + (f" **{r.latency_warning}**" if r.latency_warning else ""),
                  f"Task context: {r.context}."]
    return "\n".join(lines) + "\n"
