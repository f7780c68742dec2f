"""The trial runner: rates, the control loop, recording and logging (the dm_control
``Environment`` of the rig). Physics runs at ``physics_rate``, control and logging at
``control_rate``; the runner owns nothing about the material or the controller's law."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cutlab import __version__
from cutlab.config import to_table
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryController
from cutlab.rig.interface import Action, Controller, Observation
from cutlab.rig.objects import ObjectClass, sample_instance
from cutlab.rig.physics import RigPhysics
from cutlab.rig.sensor import ForceTorqueSensor
from cutlab.rig.task import CuttingTask
from cutlab.trial import TrialRecord

RIG_VERSION = "1"


@dataclass(frozen=True)
class TrialOutcome:
    """What one trial came to (the outcome metrics of docs/evaluation.md).

    Attributes:
        object, seed: the class and the instance seed.
        completed: cut through; ``outcome``: "cut_through", "time_limit", "protective_stop" or
            "numerical_fault".
        cut_time_s: s from first contact to cut-through (None: not through).
        cutting_rate_mm_s: the height cut over the time from first contact (an incomplete trial:
            the depth reached over its time in contact).
        cut_depth_mm, object_height_mm: depth reached and the instance's height (mm).
        contact_time_s: s of first contact (None: never touched).
        peak_force_n: peak |F_s| (N); critical_time_s: s spent above the critical force.
        protective_stops: the supervisor's stops.
        stopped_early_s: when a stalled trial was ended early (None: it ran to its end).
        depth_fraction: the share of the height cut (1 for a completion).
        time_to_90_s: s from first contact to 90 % of the height (None: never reached).
        reference_force_p95_n: 95th percentile of the commanded |F_r| from first contact on (N).
        sim_time_s: simulated time (s); wall_time_s: its wall-clock time (s), None until the trial
            has ended (the trial's log holds its outcome without it: logs of a trial are
            byte-identical, run after run).
    """

    object: str
    seed: int
    completed: bool
    outcome: str
    cut_time_s: float | None
    cutting_rate_mm_s: float
    cut_depth_mm: float
    object_height_mm: float
    contact_time_s: float | None
    peak_force_n: float
    critical_time_s: float
    protective_stops: int
    stopped_early_s: float | None
    depth_fraction: float
    time_to_90_s: float | None
    reference_force_p95_n: float
    sim_time_s: float
    wall_time_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON data: every field by name (``wall_time_s`` once measured)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if self.wall_time_s is None:
            del out["wall_time_s"]
        return out


@dataclass
class TrialResult:
    """The outcome and the recorded signals of one trial."""

    outcome: TrialOutcome
    record: TrialRecord
    mjcf: str
    log_sha256: str | None = None


def _seed_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent random streams for the instance jitter and the sensor, from one seed."""
    inst, sensor = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(inst), np.random.default_rng(sensor)


def _progress_metrics(outcome: dict[str, Any], depth: np.ndarray, f_ref: np.ndarray, dt: float
                      ) -> dict[str, Any]:
    """What the rate hides (an incomplete trial's rate is its depth over its whole contact time):
    the fraction of the height cut, the time from first contact to 90 % of the height (None if
    never reached), and the 95th percentile of the commanded |F_r| (N) from first contact on (the
    force a controller actually asked for; over the whole trial if it never touched).

    Args:
        depth: ``k`` crack depth (m) per control step; f_ref: ``k x 3`` reference force (N).
    """
    height_mm = outcome["object_height_mm"]
    height = 1e-3 * height_mm
    fraction = 1.0 if outcome["completed"] else min(1.0, outcome["cut_depth_mm"] / height_mm)
    contact = outcome["contact_time_s"]
    first = 0 if contact is None else round(contact / dt)
    reached = np.flatnonzero(depth >= 0.9 * height - 1e-12)
    t90 = None
    if contact is not None:
        if reached.size:
            t90 = max(0.0, reached[0] * dt - contact)
        elif outcome["completed"]:  # through before the crack grid read 90 %: the cut's time
            t90 = outcome["cut_time_s"]
    force = np.linalg.norm(f_ref[first:] if first < len(f_ref) else f_ref, axis=1)
    return {"depth_fraction": float(fraction), "time_to_90_s": t90,
            "reference_force_p95_n": float(np.percentile(force, 95)) if force.size else 0.0}


def run_trial(object_class: ObjectClass, controller: Controller, seed: int,
              config: RigConfig | None = None, log_path: str | Path | None = None) -> TrialResult:
    """Run one trial: draw the instance from ``seed``, tare, control until the task ends.

    Args:
        object_class: the class to cut (jittered per seed).
        controller: reset and stepped by the runner.
        seed: the trial's seed (instance and sensor noise); recorded in the metadata.
        config: rig configuration (defaults if None).
        log_path: if given, the trial is written there as a canonical MCAP log.
    """
    session = TrialSession(object_class, seed, config, controller.start_offset())
    obs = session.observe()
    controller.reset(obs, session.context)
    done = session.apply(controller.act(obs))
    if not done and type(controller) is FixedTrajectoryController and session.can_run_fixed():
        session.run_fixed(controller)  # the same steps, in one compiled loop
        done = True
    while not done:
        done = session.apply(controller.act(session.observe()))
    return session.finish(controller.name, controller.params(), controller, log_path)


class TrialSession:
    """One trial, a control step at a time: :meth:`observe`, then :meth:`apply` an action, until
    it says the task ended; then :meth:`finish`. :func:`run_trial` drives it with a controller;
    :mod:`cutlab.envs` with an agent's actions (the same trial, step for step).

    Args:
        object_class, seed, config: as :func:`run_trial`.
        start_offset: where the knife starts relative to the task's nominal start (m, 3): the
            controller's ``start_offset()``.
    """

    def __init__(self, object_class: ObjectClass, seed: int, config: RigConfig | None,
                 start_offset: np.ndarray):
        self.object_class, self.seed = object_class, seed
        self.config = config = config or RigConfig()
        inst_rng, sensor_rng = _seed_streams(seed)
        self.instance = instance = sample_instance(object_class, inst_rng, seed, config.instance_draw)
        self.physics = physics = RigPhysics(config, instance)
        # The trial loop's wall time (logging included) starts once the model is built.
        self.wall0 = time.perf_counter()
        self.task = CuttingTask(config, instance)
        self.substeps = config.substeps
        self.dt = 1.0 / config.control_rate
        self.sensor = ForceTorqueSensor(config.sensor, sensor_rng, self.dt)

        physics.place_edge(self.task.initial_edge_position(start_offset))
        # Tare in free air, holding still: what the sensor reads then is the knife's weight.
        n_tare = config.sensor.tare_samples
        tare_f, tare_t = np.zeros((n_tare, 3)), np.zeros((n_tare, 3))
        for i in range(n_tare):
            physics.step(self.substeps)
            tare_f[i], tare_t[i] = physics.wrench_on_knife()
        self.sensor.tare(tare_f, tare_t)
        self.t_offset = physics.time

        self.n_max = n_max = round(config.time_limit * config.control_rate) + 1
        self.pos = np.zeros((n_max, 3))
        self.force = np.zeros((n_max, 3))
        self.torque = np.zeros((n_max, 3))
        self.f_ref = np.zeros((n_max, 3))
        self.u_log = np.zeros((n_max, 3))
        self.p_d = np.zeros((n_max, 3))
        self.cut_depth = np.zeros(n_max)
        self.cut_force = np.zeros((n_max, 3))
        self.fk_edge = np.zeros((n_max, 3))
        self.has_pd = False
        self.context = self.task.context()
        self.steps = 0  # control steps applied
        self._obs: Observation | None = None

    def observe(self) -> Observation:
        """What the controller sees now (the sensor is read once per control step)."""
        if self._obs is None:
            raw_f, raw_t = self.physics.wrench_on_knife()
            f, tq = self.sensor.read(raw_f, raw_t)
            self._obs = Observation(t=self.steps * self.dt, position=self.physics.edge_position(), force=f,
                                    torque=tq)
        return self._obs

    def apply(self, action: Action) -> bool:
        """Log this step with ``action`` and, unless the task ended, advance the physics one
        control period under it; returns whether the trial is over."""
        obs, k, physics = self.observe(), self.steps, self.physics
        u = np.asarray(action.cmd_vel, dtype=float)
        if not math.isfinite(u[0] + u[1] + u[2]):
            u = np.zeros(3)  # never send a NaN (or an infinity) to the robot: hold still
        self.pos[k], self.force[k], self.torque[k] = obs.position, obs.force, obs.torque
        self.f_ref[k], self.u_log[k] = action.reference_force, u
        if action.desired_position is not None:
            self.p_d[k] = action.desired_position
            self.has_pd = True
        self.cut_depth[k] = physics.cut.cut_depth()
        self.cut_force[k] = physics.applied_cutting_force()
        self.fk_edge[k] = physics.kinematic_edge_position()
        self.steps = k + 1
        self._obs = None
        ended = self.task.after_step(physics, obs.t, obs.force, self.cut_depth[k]) is not None
        if ended or self.steps >= self.n_max:
            if self.task.outcome is None:
                self.task._end("time_limit", obs.t)
            return True
        physics.set_velocity_command(u)
        physics.step(self.substeps)
        return False

    def can_run_fixed(self) -> bool:
        """Whether :meth:`run_fixed` can run here (MuJoCo's library found for the compiled loop)."""
        from cutlab.rig import stepping

        return stepping.fixed_trial is not None

    def run_fixed(self, controller: FixedTrajectoryController) -> None:
        """Run the rest of the trial under the (reset) fixed-trajectory controller in one compiled
        loop: the steps :meth:`observe`, ``controller.act`` and :meth:`apply` take, the same
        numbers (a test compares the logs byte for byte)."""
        from cutlab.rig import stepping

        if controller.trajectory is None:
            raise RuntimeError("reset() must be called before run_fixed()")
        sensor, task = self.sensor, self.task
        noise = sensor.noise_ahead(self.n_max - self.steps)
        log = stepping.TrialLog(self.pos, self.force, self.torque, self.f_ref, self.u_log, self.p_d,
                                self.cut_depth, self.cut_force, self.fk_edge)
        k, code, used = stepping.fixed_trial(stepping.FixedTrial(
            self.physics.views, self.physics.arm_views, self.steps, self.n_max, self.substeps, self.dt,
            sensor.offset_force, sensor.offset_torque, sensor.bias, noise, sensor.levels,
            controller.trajectory.start, controller.trajectory.vector, controller.gains, task.limits,
            task.metrics, log))
        sensor.used(used)
        self.steps, self.has_pd, self._obs = k, True, None
        if task.ended(code) is None:  # at the step limit
            task._end("time_limit", (k - 1) * self.dt)

    def finish(self, controller_name: str, controller_params: dict[str, Any], controller: Any = None,
               log_path: str | Path | None = None) -> TrialResult:
        """The trial's outcome and record (and log): call once :meth:`apply` has returned True."""
        k, dt, config, physics = self.steps, self.dt, self.config, self.physics
        metrics = {"object": self.object_class.name, "seed": self.seed, **self.task.results(physics)}
        metrics.update(_progress_metrics(metrics, self.cut_depth[:k], self.f_ref[:k], dt))
        outcome = TrialOutcome(**metrics, sim_time_s=(k - 1) * dt)
        record = TrialRecord(
            t_ns=np.round(np.arange(k) * dt * 1e9).astype(np.int64),
            position=self.pos[:k],
            orientation=np.tile([0.0, 0.0, 0.0, 1.0], (k, 1)),
            force=self.force[:k],
            torque=self.torque[:k],
            reference_force=self.f_ref[:k],
            cmd_vel=self.u_log[:k],
            desired_position=self.p_d[:k] if self.has_pd else None,
            sim={"cut_depth": self.cut_depth[:k], "cutting_force": self.cut_force[:k],
                 "fk_edge_position": self.fk_edge[:k]},
            metadata={
                "source": "sim",
                "object": self.object_class.name,
                "object_instance": self.instance.metadata(),
                "controller": {"name": controller_name, "params": controller_params},
                "seed": self.seed,
                "rates": {"physics_hz": config.physics_rate, "control_hz": config.control_rate},
                # Stamps are the simulation's: t = 0 at the first control step, not a wall clock.
                "clock": "simulated: 0 ns at the first control step",
                "rig": to_table(config),
                "rig_version": RIG_VERSION,
                "cutlab_version": __version__,
                "tare_time_s": self.t_offset,
                "outcome": outcome.to_dict(),
            },
        )
        # Controllers with per-step diagnostics (the MPC's latency, cost, fallbacks) log them as aux
        # series on their own clock, and the MPC its plans (/cutlab/plan, for viewers).
        aux_series = getattr(controller, "aux_series", None)
        if aux_series is not None:
            record.aux = aux_series()
        plans = getattr(controller, "plans", None)
        if plans is not None:
            record.plans = plans()
        result = TrialResult(outcome=outcome, record=record, mjcf=physics.mjcf)
        if log_path is not None:
            from cutlab.logs.trial_mcap import write_trial

            result.log_sha256 = write_trial(log_path, record, mjcf=physics.mjcf)
        result.outcome = dataclasses.replace(outcome, wall_time_s=time.perf_counter() - self.wall0)
        return result


@dataclass(frozen=True)
class TrialRequest:
    """One trial named as ``cutlab rig run`` names it.

    Attributes:
        object: the class's name (built-in, or from ``objects_files``).
        seed: the trial's seed (instance and sensor noise).
        controller: the controller's name (:func:`cutlab.rig.controllers.make_controller`) and
            ``controller_params`` its field overrides.
        rig: the rig.
        log: where to write the canonical MCAP log (None: not written).
        objects_files: extra object classes (TOML files).
    """

    object: str
    seed: int = 0
    controller: str = "fixed"
    controller_params: dict[str, Any] = dataclasses.field(default_factory=dict)
    rig: RigConfig = dataclasses.field(default_factory=RigConfig)
    log: Path | None = None
    objects_files: tuple[str, ...] = ()


def run_request(req: TrialRequest) -> TrialResult:
    """Run the trial ``req`` names.

    Raises:
        InputError: a negative seed, an unknown class or controller, a log in a folder that does not
            exist.
    """
    from cutlab.errors import InputError
    from cutlab.rig.controllers import make_controller
    from cutlab.rig.objects import get_object

    if req.seed < 0:
        raise InputError("--seed: must not be negative")
    obj = get_object(req.object, req.objects_files)
    ctrl = make_controller(req.controller, req.controller_params)
    if req.log is not None and req.log.parent and not req.log.parent.exists():
        raise InputError(f"--log {req.log}: folder {req.log.parent} does not exist")
    return run_trial(obj, ctrl, req.seed, req.rig, log_path=req.log)
