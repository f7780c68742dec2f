"""The cutting task: where a trial starts, when it ends, and the outcome metrics.

The dm_control ``Task`` of the rig: it gives meaning to a run of the physics (initialise the
episode, check termination after each control step, accumulate metrics) and holds no timing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cutlab.rig.config import RigConfig
from cutlab.rig.cutting import S_IN_CONTACT
from cutlab.rig.interface import TaskContext
from cutlab.rig.objects import ObjectInstance
from cutlab.rig.physics import RigPhysics

CUT_THROUGH = "cut_through"
TIME_LIMIT = "time_limit"
PROTECTIVE_STOP = "protective_stop"
NUMERICAL_FAULT = "numerical_fault"
OUTCOMES = (CUT_THROUGH, TIME_LIMIT, PROTECTIVE_STOP, NUMERICAL_FAULT)
#: :func:`task_update`'s codes of the outcomes: 1 + their index in OUTCOMES (0: going on).
END_CUT_THROUGH, END_TIME_LIMIT, END_PROTECTIVE_STOP, END_NUMERICAL_FAULT = 1, 2, 3, 4


#: Slots of the running metrics (SI units; NaN: not yet): first contact (s, when the material first
#: pushed on the knife), peak |F_s| (N, measured), time above the force-critical threshold (s), the
#: current run above the stop force (s), protective stops, the depth (m) and time (s) when the cut
#: last advanced by ``stall_progress``, when a stalled trial was ended early (s), and the end (s).
(M_CONTACT, M_PEAK, M_CRITICAL, M_OVER_STOP, M_STOPS, M_PROGRESS_DEPTH, M_PROGRESS_TIME, M_STOPPED_EARLY,
 M_END) = range(9)
#: Slots of the limits vector (:attr:`CuttingTask.limits`).
(L_DT, L_CRITICAL, L_STOP_FORCE, L_STOP_DURATION, L_TIME_LIMIT, L_CUT_THROUGH_Z, L_STALL_WINDOW,
 L_STALL_PROGRESS) = range(8)


def new_metrics() -> np.ndarray:
    """A trial's metrics before its first sample (``M_*`` slots)."""
    m = np.zeros(9)
    m[[M_CONTACT, M_STOPPED_EARLY, M_END]] = np.nan
    return m


# _nrt=False: allocates nothing (see cutlab.rig.cutting.cutting_step).
@njit(cache=True, _nrt=False)
def task_update(t: float, force: np.ndarray, healthy: bool, in_contact: bool, edge_height: float,
                depth: float, limits: np.ndarray, m: np.ndarray) -> int:
    """One control step's sample at ``t`` (s): update the metrics ``m`` in place and return 0 to go
    on, or the outcome the trial ends with, as ``1 +`` its index in :data:`OUTCOMES`.

    Args:
        force: the measured ``F_s`` (N), 3; healthy: no numerical fault; in_contact: the material
            pushes on the knife; edge_height: world z of the edge (m); depth: the cut depth (m),
            read only by the stall check; limits: ``L_*`` slots.
    """
    dt = limits[L_DT]
    f = math.sqrt(force[0] * force[0] + force[1] * force[1] + force[2] * force[2])
    if not (math.isfinite(f) and healthy):
        m[M_END] = t
        return END_NUMERICAL_FAULT
    if math.isnan(m[M_CONTACT]) and in_contact:
        m[M_CONTACT] = t
    if f > m[M_PEAK]:
        m[M_PEAK] = f
    if f > limits[L_CRITICAL]:
        m[M_CRITICAL] += dt
    m[M_OVER_STOP] = m[M_OVER_STOP] + dt if f > limits[L_STOP_FORCE] else 0.0
    if edge_height <= limits[L_CUT_THROUGH_Z]:
        m[M_END] = t
        return END_CUT_THROUGH
    if m[M_OVER_STOP] >= limits[L_STOP_DURATION] - 1e-9:
        m[M_STOPS] += 1.0
        m[M_END] = t
        return END_PROTECTIVE_STOP
    if t >= limits[L_TIME_LIMIT] - 1e-9:
        m[M_END] = t
        return END_TIME_LIMIT
    if limits[L_STALL_WINDOW] > 0.0 and not math.isnan(m[M_CONTACT]):
        # Stalled: the cut has advanced by less than stall_progress over stall_window.
        if depth >= m[M_PROGRESS_DEPTH] + limits[L_STALL_PROGRESS] or m[M_PROGRESS_TIME] < m[M_CONTACT]:
            m[M_PROGRESS_DEPTH], m[M_PROGRESS_TIME] = depth, t
        elif t - m[M_PROGRESS_TIME] >= limits[L_STALL_WINDOW] - 1e-9:
            # Decided: no progress for the window, so the trial would reach its time limit at
            # this depth. It ends now with the outcome and the clock it would have ended with.
            m[M_STOPPED_EARLY] = t
            m[M_END] = limits[L_TIME_LIMIT]
            return END_TIME_LIMIT
    return 0


def _optional(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


class CuttingTask:
    """Cut one object instance through on the rig."""

    def __init__(self, config: RigConfig, instance: ObjectInstance):
        self.config = c = config
        self.instance = instance
        #: The running metrics (``M_*`` slots), updated in place by :func:`task_update`.
        self.metrics = new_metrics()
        self.outcome: str | None = None
        self.limits = np.array([1.0 / c.control_rate, c.critical_force, c.stop_force, c.stop_duration,
                                c.time_limit, c.table_height + c.cut_through_margin, c.stall_window,
                                c.stall_progress])

    @property
    def end_time(self) -> float | None:
        """When the trial ended (s; the time limit for a trial ended early as stalled), or None."""
        return _optional(self.metrics[M_END])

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

    def after_step(self, physics: RigPhysics, t: float, force: np.ndarray, depth: float) -> str | None:
        """Update the metrics with the sample at time ``t`` (s) and return an outcome if the
        trial ends here (``None`` to go on). ``force`` is the measured ``F_s`` (N), ``depth`` the
        cut depth now (m, ``physics.cut.cut_depth()``: the caller logs it anyway)."""
        code = task_update(t, np.asarray(force, dtype=float), physics.healthy(),
                           physics.cut.state[S_IN_CONTACT] > 0.0, physics.edge_height(), depth,
                           self.limits, self.metrics)
        return self.ended(code)

    def ended(self, code: int) -> str | None:
        """The outcome of a :func:`task_update` code (None: going on), recorded."""
        if code:
            self.outcome = OUTCOMES[code - 1]
        return self.outcome if code else None

    def _end(self, outcome: str, t: float) -> str:
        self.outcome = outcome
        self.metrics[M_END] = t
        return outcome

    def results(self, physics: RigPhysics) -> dict:
        """Outcome metrics (docs/evaluation.md; cutting rate in mm/s: height cut over the time from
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
        contact = _optional(m[M_CONTACT])
        in_contact = t_end - contact if contact is not None else 0.0
        rate = 1e3 * depth / in_contact if in_contact > 0 else 0.0
        return {
            "completed": completed,
            "outcome": self.outcome,
            "cut_time_s": in_contact if completed else None,
            "cutting_rate_mm_s": rate,
            "cut_depth_mm": 1e3 * depth,
            "object_height_mm": 1e3 * height,
            "contact_time_s": contact,
            "peak_force_n": float(m[M_PEAK]),
            "critical_time_s": float(m[M_CRITICAL]),
            "protective_stops": int(m[M_STOPS]),
            "stopped_early_s": _optional(m[M_STOPPED_EARLY]),
        }
