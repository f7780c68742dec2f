"""The paper's fixed-trajectory admittance controller (its data-collection controller).

Admittance control (:mod:`cutlab.rig.admittance`, the tracking form) around a sawing trajectory:
quintic strokes making a triangular wave on Y, a steady or stepped descent on Z. It implements the
controller interface of :mod:`cutlab.rig.interface`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from cutlab.errors import InputError
from cutlab.rig import admittance
from cutlab.rig.interface import Action, Observation, TaskContext


@dataclass(frozen=True)
class FixedTrajectoryConfig:
    """Gains and trajectory of the fixed-trajectory admittance controller.

    Defaults follow the real YuMi runs (../shared/real-cutting/descriptions.csv: K_a 1e-3 to
    1e-2, sawing range 3-5 cm, strokes of 2-4 s, Z decrements of 1-2 cm per stroke). K_p and F_d
    were not recorded, but the logged reference force identifies them: regressing
    ``K_a F_r,y + pd_dot,y`` on ``e_y`` over the runs gives K_p = 1.00 1/s and F_d,y = 0 N with
    R^2 > 0.998, and the Z reference descends by one decrement per stroke.
    """

    k_a: float = admittance.K_A  # m/(s N), compliance on Y and Z
    kp_x: float = admittance.KP_X  # 1/s, set-point stiffness on X (zero compliance)
    kp_y: float = 1.0  # 1/s
    kp_z: float = 1.0  # 1/s
    fd_y: float = 0.0  # N, desired force on Y
    fd_z: float = 0.0  # N, desired force on Z (positive: pressing down)
    sawing_range: float = 0.04  # m, peak to peak
    stroke_duration: float = 3.0  # s, one way (a repetition is out and back)
    # m per stroke. The real runs commanded 1-2 cm per stroke but the contact held the arm to
    # 1-3 mm/s; the default commands what they achieved (1.7 mm/s at 3 s strokes).
    z_decrement: float = 0.005
    # Repetitions of the sawing wave; 0: as many as bring p_d,z to the table minus the overshoot.
    repetitions: int = 0
    descent: str = "steady"  # "steady" (constant rate) or "stepped" (a quintic step per stroke)
    # m, how far below the table the final desired Z lies: the press left at the end,
    # K_p * overshoot / K_a (4 N at the defaults), finishes a cut against face friction.
    overshoot: float = 0.02
    # N, |F_r| limit on Y and Z, applied as the MPC applies its own (u = K_a (F_s - clip(F_r)));
    # 0: none. A campaign sets it to hold the baseline to the MPC's bound (a like-for-like test).
    force_bound: float = 0.0

    def gains(self) -> np.ndarray:
        """The law's gains as :func:`cutlab.rig.admittance.tracking_command` reads them."""
        return admittance.tracking_gains(self.k_a, (self.kp_x, self.kp_y, self.kp_z),
                                         (0.0, self.fd_y, self.fd_z), self.force_bound)

    def validate(self) -> FixedTrajectoryConfig:
        if self.descent not in ("steady", "stepped"):
            raise InputError(f"controller.descent: expected 'steady' or 'stepped', got {self.descent!r}")
        for key in ("k_a", "sawing_range", "stroke_duration", "z_decrement"):
            if not getattr(self, key) > 0:
                raise InputError(f"controller.{key}: must be positive")
        for key in ("kp_x", "kp_y", "kp_z", "overshoot", "force_bound"):
            if getattr(self, key) < 0:
                raise InputError(f"controller.{key}: must not be negative")
        if self.repetitions < 0:
            raise InputError("controller.repetitions: must not be negative")
        return self


# The trajectory is compiled (numba), as the law is: the rig's trial loop for this controller runs
# both without returning to Python (cutlab.rig.stepping), and the controller's own act() calls the
# same functions, so both paths compute the same numbers.
# _nrt=False: these allocate nothing, so they skip numba's reference counting of their array
# arguments (see cutlab.rig.cutting.cutting_step).

@njit(cache=True, _nrt=False)
def quintic(tau: float) -> tuple[float, float]:
    """Minimum-jerk 5th-order polynomial ``s(tau)`` and ``ds/dtau`` for ``tau`` in [0, 1]
    (clamped outside): ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``."""
    tau = min(max(tau, 0.0), 1.0)
    # Products, not powers: exact IEEE operations, the same in Python and compiled code.
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    rest = 1.0 - tau
    ds = 30.0 * t2 * (rest * rest)
    return s, ds


#: Slots of a trajectory vector (:attr:`SawingTrajectory.vector`).
TR_STROKE, TR_RANGE, TR_DECREMENT, TR_STEADY, TR_DURATION, TR_Z_FINAL = range(6)


@njit(cache=True, _nrt=False)
def sawing_reference(t: float, start: np.ndarray, traj: np.ndarray, pd: np.ndarray, vd: np.ndarray) -> None:
    """Desired position ``pd`` (m) and velocity ``vd`` (m/s) at ``t`` s after reset, written in
    place (3 each), from the start position (3) and a trajectory vector (``TR_*`` slots)."""
    y, z = start[1], start[2]
    vy = vz = 0.0
    if t < traj[TR_DURATION]:
        T = traj[TR_STROKE]
        k, r = divmod(t, T)
        s, ds = quintic(r / T)
        a = traj[TR_RANGE]
        if int(k) % 2 == 0:  # outward stroke
            y += a * s
            vy = a * ds / T
        else:
            y += a * (1.0 - s)
            vy = -a * ds / T
        if traj[TR_STEADY] != 0.0:
            z -= traj[TR_DECREMENT] * t / T
            vz = -traj[TR_DECREMENT] / T
        else:  # a quintic step of one decrement during each stroke
            z -= traj[TR_DECREMENT] * (k + s)
            vz = -traj[TR_DECREMENT] * ds / T
        if z < traj[TR_Z_FINAL]:
            z, vz = traj[TR_Z_FINAL], 0.0
    else:
        z = traj[TR_Z_FINAL]
    pd[0], pd[1], pd[2] = start[0], y, z
    vd[0], vd[1], vd[2] = 0.0, vy, vz


class SawingTrajectory:
    """Desired Y/Z of the fixed controller: a triangular sawing wave of quintic strokes on Y (a
    repetition is out and back) and a descent of one Z decrement per stroke, steady or stepped,
    starting from the position at reset."""

    def __init__(self, cfg: FixedTrajectoryConfig, start: np.ndarray, z_final: float):
        self.cfg = cfg
        self.start = np.array(start, dtype=float)
        z_span = max(self.start[2] - z_final, 0.0)
        reps = cfg.repetitions or max(1, math.ceil(z_span / (2.0 * cfg.z_decrement)))
        self.repetitions = reps
        self.z_final = max(z_final, self.start[2] - 2 * reps * cfg.z_decrement)
        self.duration = reps * 2.0 * cfg.stroke_duration
        #: The trajectory as :func:`sawing_reference` reads it (``TR_*`` slots).
        self.vector = np.array([cfg.stroke_duration, cfg.sawing_range, cfg.z_decrement,
                                1.0 if cfg.descent == "steady" else 0.0, self.duration, self.z_final])

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Desired position (m) and velocity (m/s) at time ``t`` after reset, 3 each."""
        pd, vd = np.empty(3), np.empty(3)
        sawing_reference(t, self.start, self.vector, pd, vd)
        return pd, vd


class FixedTrajectoryController:
    """The paper's data-collection controller: admittance control around a sawing trajectory."""

    name = "fixed"

    def __init__(self, config: FixedTrajectoryConfig | None = None):
        self.config = c = (config or FixedTrajectoryConfig()).validate()
        self.trajectory: SawingTrajectory | None = None
        self.gains = c.gains()

    def start_offset(self) -> np.ndarray:
        # The wave runs from y0 to y0 + range and back: start half a range before the centre.
        return np.array([0.0, -0.5 * self.config.sawing_range, 0.0])

    def params(self) -> dict[str, Any]:
        return dataclasses.asdict(self.config)

    def reset(self, obs: Observation, context: TaskContext) -> None:
        z_final = context.table_height - self.config.overshoot
        self.trajectory = SawingTrajectory(self.config, obs.position, z_final)

    def act(self, obs: Observation) -> Action:
        if self.trajectory is None:
            raise RuntimeError("reset() must be called before act()")
        pd, pd_dot = self.trajectory(obs.t)
        u, f_r = np.empty(3), np.empty(3)
        admittance.tracking_command(np.asarray(obs.position, dtype=float), np.asarray(obs.force, dtype=float),
                                    pd, pd_dot, self.gains, u, f_r)
        return Action(cmd_vel=u, reference_force=f_r, desired_position=pd)


def make_controller(name: str, overrides: dict[str, Any] | None = None) -> FixedTrajectoryController:
    """A controller by name with field overrides (``{"k_a": 0.008}``; errors name ``controller.<key>``)."""
    from cutlab.config import with_overrides

    if name != "fixed":
        raise InputError(f"unknown controller '{name}' (known: fixed)")
    cfg = with_overrides(FixedTrajectoryConfig(), overrides or {}, "controller")
    return FixedTrajectoryController(cfg)
