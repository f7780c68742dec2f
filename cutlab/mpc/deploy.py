"""Running a trained MPC outside the rig: on a robot, or against a recorded stream.

A robot's driver feeds the samples it receives, each with its own time stamp, and asks for a
command once per control period of the model (its ``rate_hz``, 100 Hz for the paper's model)::

    from cutlab.mpc.deploy import Deployment
    from cutlab.rig.controllers import TaskContext

    mpc = Deployment.from_run(home, "potato-20261216-112616",
                              TaskContext(table_height=0.0, saw_centre_y=0.0, object_top=0.04,
                                          control_dt=0.01))
    # in the sensor callbacks:
    mpc.wrench(t_ns, force_xyz, torque_xyz)       # N, N m: tared, in the frame the model learnt
    mpc.pose(t_ns, edge_position_xyz)             # m: the knife edge centre, same frame
    # in a timer at the control rate:
    cmd = mpc.command(t_ns)                       # cmd.cmd_vel (m/s), cmd.reference_force (N)

Between samples the latest one is held (zero-order hold), as a robot's own controller holds its
inputs; the first command needs one sample of each. Until contact the paper's start-up controller
(the fixed trajectory of data collection) commands; then the MPC plans ``F_r`` every ``M`` commands
and applies it through the admittance law ``u = K_a (F_s − F_r)`` (:mod:`cutlab.mpc.controller`).
Each command carries its compute time; the per-plan diagnostics (cost, latency, fallback, stall)
are :attr:`Deployment.steps`. A deployment is real-time safe by default (:mod:`cutlab.mpc.realtime`):
it pins torch to one thread (``threads``), plans twice on zeros before the first command
(``warm_up``), and once 20 plans are in, warns (:class:`~cutlab.mpc.realtime.RealtimeWarning`) if
their p99 latency exceeds the time between plans (``M`` control periods).

:func:`drive` replays a recorded log through a deployment at the log's own pace (or faster, or
as fast as it computes), which is how the API is tested: on a rig trial's logged observations it
gives the commands the rig's own MPC gave.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cutlab.errors import InputError
from cutlab.mpc.controller import MpcConfig, MpcController, MpcStep
from cutlab.mpc.realtime import (
    DEFAULT_THREADS,
    MIN_PLANS,
    latency_ms,
    pin_torch_threads,
    wait_until,
    warn_if_over_budget,
)
from cutlab.paths import Home
from cutlab.progress import Progress, tell
from cutlab.rig.controllers import FixedTrajectoryConfig
from cutlab.rig.interface import Observation, TaskContext
from cutlab.trial import TrialLog


@dataclass(frozen=True)
class Command:
    """One control step's output.

    Attributes:
        t_ns: the time it was asked for (the caller's clock, ns).
        cmd_vel: ``u``, the velocity command of the knife edge (m/s, 3).
        reference_force: ``F_r`` (N, 3; X is 0).
        latency_s: this call's compute time (s): a planning step's is the plan's.
        planned: whether this step re-planned ``F_r``.
        mpc: whether the MPC is in control (False: the start-up controller, before contact).
    """

    t_ns: int
    cmd_vel: np.ndarray
    reference_force: np.ndarray
    latency_s: float
    planned: bool
    mpc: bool


class Deployment:
    """A trained MPC behind a sample-in, command-out interface (see the module docstring).

    Args:
        controller: the MPC (:func:`cutlab.mpc.controller.load_mpc` makes one from a model folder).
        context: what the controller may know of the task; ``control_dt`` must be the model's period.
        threads: torch intra-op threads, set for the process (0: leave torch's default).
        warm_up: plan twice on zeros first, so that the first real plan is not the slowest.
    """

    def __init__(self, controller: MpcController, context: TaskContext, threads: int = DEFAULT_THREADS,
                 warm_up: bool = True):
        self.controller = controller
        self.context = context
        self.threads = pin_torch_threads(threads)
        self.warm_up_s = controller.warm_up(context) if warm_up else []
        self.warning: str | None = None  # the latency watch's, once it spoke
        self._force: np.ndarray | None = None
        self._torque = np.zeros(3)
        self._position: np.ndarray | None = None
        self._t0: int | None = None
        self._last_t: int | None = None

    @classmethod
    def from_run(cls, home: Home | Path | str, run: str, context: TaskContext,
                 config: MpcConfig | None = None, startup: FixedTrajectoryConfig | None = None,
                 threads: int = DEFAULT_THREADS, warm_up: bool = True) -> Deployment:
        """The MPC of a finished training run (``runs/<run>/model``) of ``home``.

        Raises:
            InputError: no such run, or its model package is unreadable.
        """
        from cutlab.model.package import package_path
        from cutlab.model.runs import run_dir_of
        from cutlab.mpc.controller import load_mpc

        home = home if isinstance(home, Home) else Home(Path(home))
        return cls(load_mpc(package_path(run_dir_of(home, run)), config, startup), context, threads, warm_up)

    @property
    def rate_hz(self) -> float:
        """How often :meth:`command` must be called (the model's rate)."""
        return self.controller.predictor.rate_hz

    @property
    def plan_period_s(self) -> float:
        """Time between plans (s): ``M`` control periods, the budget of one plan."""
        return self.controller.m / self.rate_hz

    def latency_ms(self) -> tuple[float | None, float | None]:
        """(p50, p99) plan latency so far (ms); None before the first plan."""
        return latency_ms([s.latency_s for s in self.steps])

    @property
    def steps(self) -> list[MpcStep]:
        """Every plan so far: time, chosen ``F_r``, cost, latency, fallback, stall, predicted path."""
        return self.controller.steps

    def wrench(self, t_ns: int, force: np.ndarray, torque: np.ndarray | None = None) -> None:
        """A force/torque sample: ``F_s`` (N, 3), tared; torque (N m, 3) if measured."""
        f = np.asarray(force, dtype=float).reshape(3)
        if not np.all(np.isfinite(f)):
            raise InputError(f"wrench at t={t_ns} ns: force {f.tolist()} is not finite")
        self._force = f
        if torque is not None:
            self._torque = np.asarray(torque, dtype=float).reshape(3)

    def pose(self, t_ns: int, position: np.ndarray) -> None:
        """A position sample of the knife edge centre (m, 3)."""
        p = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise InputError(f"pose at t={t_ns} ns: position {p.tolist()} is not finite")
        self._position = p

    def command(self, t_ns: int) -> Command:
        """The command for time ``t_ns`` (call once per control period, times increasing).

        Raises:
            InputError: no wrench or no pose sample yet, or time went backwards.
        """
        if self._force is None or self._position is None:
            raise InputError("a command needs a wrench and a pose sample first")
        if self._last_t is not None and t_ns <= self._last_t:
            raise InputError(f"command at t={t_ns} ns: not after the previous one at {self._last_t} ns")
        start = time.perf_counter()
        ctrl = self.controller
        obs = Observation(t=0.0 if self._t0 is None else (t_ns - self._t0) * 1e-9,
                          position=self._position.copy(), force=self._force.copy(),
                          torque=self._torque.copy())
        if self._t0 is None:
            self._t0 = t_ns
            ctrl.reset(obs, self.context)
        plans = len(ctrl.steps)
        action = ctrl.act(obs)
        self._last_t = t_ns
        if self.warning is None and len(ctrl.steps) > plans and len(ctrl.steps) >= MIN_PLANS:
            self.warning = warn_if_over_budget([s.latency_s for s in ctrl.steps], self.plan_period_s)
        return Command(t_ns=t_ns, cmd_vel=np.asarray(action.cmd_vel, dtype=float),
                       reference_force=np.asarray(action.reference_force, dtype=float),
                       latency_s=time.perf_counter() - start, planned=len(ctrl.steps) > plans,
                       mpc=ctrl.takeover_index is not None)


def _samples(log: TrialLog) -> Iterator[tuple[int, str, np.ndarray]]:
    """The log's pose and wrench samples in time order (ties: pose first, as the rig reads both at
    once)."""
    pose, wrench = log.require_pose("the recorded stream", "deployment"), log.series["wrench"]
    t = np.concatenate([pose.t_ns, wrench.t_ns])
    kind = np.concatenate([np.zeros(len(pose), np.int8), np.ones(len(wrench), np.int8)])
    index = np.concatenate([np.arange(len(pose)), np.arange(len(wrench))])
    for i in np.lexsort((kind, t)):
        series = pose if kind[i] == 0 else wrench
        yield int(t[i]), ("pose", "wrench")[kind[i]], np.asarray(series.values[index[i]], dtype=float)


def drive(deployment: Deployment, log: TrialLog, pace: float = 0.0,
          progress: Progress | None = None, spin: bool = False) -> list[Command]:
    """Replay ``log``'s pose and wrench samples through ``deployment`` and ask for a command every
    control period from the first moment both have a sample; returns the commands.

    Args:
        pace: 1.0 plays the log in real time (the loop sleeps until each sample's time comes),
            2.0 twice as fast; 0 as fast as the commands compute.
        spin: with ``pace > 0``, busy-wait for each sample's time instead of sleeping: the core
            stays out of idle and the plans come back about a quarter sooner
            (:func:`cutlab.mpc.realtime.wait_until`), at the cost of that core in full.
        progress: ``progress("planning", seconds of the log done, seconds in all)``, about once a
            second of the log.
    """
    if pace < 0:
        raise InputError(f"pace {pace!r}: must be >= 0")
    period = round(1e9 / deployment.rate_hz)
    samples = list(_samples(log))
    if not samples:
        return []
    t_start = max(int(log.series["ee_pose"].t_ns[0]), int(log.series["wrench"].t_ns[0]))
    t_end = min(int(log.series["ee_pose"].t_ns[-1]), int(log.series["wrench"].t_ns[-1]))
    wall0, log0 = time.perf_counter(), samples[0][0]
    commands: list[Command] = []
    i, tick = 0, t_start
    while tick <= t_end:
        while i < len(samples) and samples[i][0] <= tick:
            t, kind, v = samples[i]
            if kind == "pose":
                deployment.pose(t, v[:3])
            else:
                deployment.wrench(t, v[:3], v[3:6])
            i += 1
        if pace > 0:  # wait until the log's clock reaches this tick
            wait_until(wall0 + (tick - log0) * 1e-9 / pace, spin)
        commands.append(deployment.command(tick))
        if len(commands) % round(deployment.rate_hz) == 0:  # about once a second of the log
            tell(progress, "planning", round((tick - t_start) * 1e-9), round((t_end - t_start) * 1e-9))
        tick += period
    tell(progress, "planning", round((t_end - t_start) * 1e-9), round((t_end - t_start) * 1e-9))
    return commands
