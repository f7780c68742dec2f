"""The cutting task: where a trial starts, when it ends, and the outcome metrics.

The dm_control ``Task`` of the rig: it gives meaning to a run of the physics (initialise the
episode, check termination after each control step, accumulate metrics) and holds no timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import TaskContext
from cutlab.rig.cutting import S_IN_CONTACT
from cutlab.rig.objects import ObjectInstance
from cutlab.rig.physics import RigPhysics

CUT_THROUGH = "cut_through"
TIME_LIMIT = "time_limit"
PROTECTIVE_STOP = "protective_stop"
NUMERICAL_FAULT = "numerical_fault"
OUTCOMES = (CUT_THROUGH, TIME_LIMIT, PROTECTIVE_STOP, NUMERICAL_FAULT)


@dataclass
class TaskMetrics:
    """Running metrics of one trial (SI units)."""

    contact_time: float | None = None  # s, first time the material pushed on the knife
    peak_force: float = 0.0  # N, max |F_s| (measured)
    critical_time: float = 0.0  # s, time with |F_s| above the force-critical threshold
    over_stop_force: float = 0.0  # s, current run of |F_s| above the stop force
    protective_stops: int = 0
    progress_depth: float = 0.0  # m, cut depth when the cut last advanced by stall_progress
    progress_time: float = 0.0  # s, and when
    stopped_early: float | None = None  # s, when a stalled trial was ended before its time limit


class CuttingTask:
    """Cut one object instance through on the rig."""

    def __init__(self, config: RigConfig, instance: ObjectInstance):
        self.config = config
        self.instance = instance
        self.metrics = TaskMetrics()
        self.outcome: str | None = None
        self.end_time: float | None = None

    def context(self) -> TaskContext:
        """What the controller may know: nominal geometry (not the instance's jitter)."""
        c = self.config
        return TaskContext(
            table_height=c.table_height,
            saw_centre_y=0.0,
            object_top=c.table_height + self.instance.base_class.shape.height,
            control_dt=1.0 / c.control_rate,
        )

    def initial_edge_position(self, offset: np.ndarray) -> np.ndarray:
        """Edge start: above the instance's real top (free air for the tare), plus the
        controller's offset from the sawing centre (m, world)."""
        c = self.config
        top = c.table_height + self.instance.object_class.shape.height
        return np.array([0.0, 0.0, top + c.start_clearance]) + offset

    def after_step(self, physics: RigPhysics, t: float, force: np.ndarray) -> str | None:
        """Update the metrics with the sample at time ``t`` (s) and return an outcome if the
        trial ends here (``None`` to go on). ``force`` is the measured ``F_s`` (N)."""
        c = self.config
        m = self.metrics
        dt = 1.0 / c.control_rate
        f = math.sqrt(float(force[0]) ** 2 + float(force[1]) ** 2 + float(force[2]) ** 2)
        if not (math.isfinite(f) and physics.healthy()):
            return self._end(NUMERICAL_FAULT, t)
        if m.contact_time is None and physics.cut.state[S_IN_CONTACT] > 0.0:
            m.contact_time = t
        m.peak_force = max(m.peak_force, f)
        if f > c.critical_force:
            m.critical_time += dt
        m.over_stop_force = m.over_stop_force + dt if f > c.stop_force else 0.0
        if physics.edge_height() <= c.table_height + c.cut_through_margin:
            return self._end(CUT_THROUGH, t)
        if m.over_stop_force >= c.stop_duration - 1e-9:
            m.protective_stops += 1
            return self._end(PROTECTIVE_STOP, t)
        if t >= c.time_limit - 1e-9:
            return self._end(TIME_LIMIT, t)
        if c.stall_window > 0.0 and m.contact_time is not None and self._stalled(physics, t):
            # Decided: no progress for the window, so the trial would reach its time limit at
            # this depth. It ends now with the outcome and the clock it would have ended with.
            m.stopped_early = t
            return self._end(TIME_LIMIT, c.time_limit)
        return None

    def _stalled(self, physics: RigPhysics, t: float) -> bool:
        """Whether the cut has advanced by less than ``stall_progress`` over ``stall_window``."""
        c, m = self.config, self.metrics
        depth = physics.cut.cut_depth()
        if depth >= m.progress_depth + c.stall_progress or m.progress_time < m.contact_time:
            m.progress_depth, m.progress_time = depth, t
            return False
        return t - m.progress_time >= c.stall_window - 1e-9

    def _end(self, outcome: str, t: float) -> str:
        self.outcome = outcome
        self.end_time = t
        return outcome

    def results(self, physics: RigPhysics) -> dict:
        """Outcome metrics as in DESIGN.md (cutting rate in mm/s: height cut over the time from
        first contact; for an incomplete trial, the depth reached over the time in contact). A
        trial ended early as stalled reports what it would have reached by its time limit: the
        same depth over the full time, outcome ``time_limit``; ``stopped_early_s`` says when it
        stopped (None: it ran to its end). Its peak force and force-critical time are those up to
        the stop (a lower bound)."""
        m = self.metrics
        completed = self.outcome == CUT_THROUGH
        height = physics.cut.object_top
        depth = height if completed else physics.cut.cut_depth()
        t_end = self.end_time or 0.0
        in_contact = t_end - m.contact_time if m.contact_time is not None else 0.0
        rate = 1e3 * depth / in_contact if in_contact > 0 else 0.0
        return {
            "completed": completed,
            "outcome": self.outcome,
            "cut_time_s": in_contact if completed else None,
            "cutting_rate_mm_s": rate,
            "cut_depth_mm": 1e3 * depth,
            "object_height_mm": 1e3 * height,
            "contact_time_s": m.contact_time,
            "peak_force_n": m.peak_force,
            "critical_time_s": m.critical_time,
            "protective_stops": m.protective_stops,
            "stopped_early_s": m.stopped_early,
        }
