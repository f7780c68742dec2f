"""Replay a real run on the rig with that run's own controller, and compare the two.

The rig's knife starts where the real log starts: on the object, sawing around the object's centre,
and either just in contact (``start = "contact"``: the edge on the object's top, tared there) or
pressed in to the log's own starting force (``start = "preload"``: the real runs begin pre-loaded,
a median 0.6 N on carrot and 1.0 N on potato, up to 2.9 N; the rig presses with ``F_z`` under force
control until it reads the same, at most :data:`PRELOAD_MAX`, and the replay's clock starts there).
The real run's desired sawing position (its ``desired_y`` aux series) and its identified gains and
descent drive a replay controller for the logged duration. Positions are compared relative to
their start, so the robot's frame does not matter. The log gives no object pose, so the starting
depth is not read from it: under ``preload`` it is what the material's indentation at that force
makes it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from cutlab.errors import InputError
from cutlab.gains import GainSource, IdentifiedController, identify
from cutlab.rig import admittance
from cutlab.rig.config import RigConfig
from cutlab.rig.interface import Action, Observation, TaskContext
from cutlab.rig.objects import ObjectClass
from cutlab.rig.runner import run_trial
from cutlab.trial import TrialLog, TrialRecord

METRICS = ("descent_rate", "peak_fz", "peak_fy", "y_amplitude")
#: How a replay starts: just in contact, or pressed to the log's starting force.
STARTS = ("contact", "preload")
#: s, the longest a replay presses towards the log's starting force before its clock starts.
PRELOAD_MAX = 3.0
#: s, the start of a real log whose median F_z is its pre-load.
PRELOAD_WINDOW = 0.1


@dataclass(frozen=True)
class RealRun:
    """What a replay needs from one real run (robot frame; times in s from the log's start)."""

    run: str
    t: np.ndarray  # pose times
    y: np.ndarray
    z: np.ndarray
    tf: np.ndarray  # wrench times
    fy: np.ndarray
    fz: np.ndarray
    desired_t: np.ndarray
    desired_y: np.ndarray
    controller: IdentifiedController
    duration: float
    start: str = "contact"  # one of STARTS

    @property
    def saw_centre(self) -> float:
        return 0.5 * (float(self.desired_y.max()) + float(self.desired_y.min()))

    @property
    def preload(self) -> float:
        """N, the log's starting F_z (median over its first :data:`PRELOAD_WINDOW`; 0 if it pulls)."""
        first = self.fz[self.tf <= self.tf[0] + PRELOAD_WINDOW]
        return max(float(np.median(first)), 0.0) if len(first) else 0.0


def real_run(log: TrialLog, run_id: str, gain: GainSource = "identified", start: str = "contact") -> RealRun:
    """Extract a replayable run from a stored real trial (needs pose and wrench, and either the
    logged reference force and desired trajectory or a description's gains).

    ``gain`` chooses the K_a of the replay: the one the run's logs identify (default) or the one
    its description states (:mod:`cutlab.gains`); ``start`` how the replay starts (:data:`STARTS`).
    """
    if start not in STARTS:
        raise InputError(f"replay start {start!r}: expected one of {', '.join(STARTS)}")
    log.require_pose(f"run {run_id}", "a replay on the rig")
    params = log.info.controller_params
    try:
        ctrl = identify(log, params.get("k_a"), params.get("z_decrement"), params.get("stroke_duration"),
                        gain)
    except InputError as exc:
        raise InputError(f"run {run_id}: {exc}") from exc
    pose, wrench = log.series["ee_pose"], log.series["wrench"]
    t0 = max(int(pose.t_ns[0]), int(wrench.t_ns[0]))
    t1 = min(int(pose.t_ns[-1]), int(wrench.t_ns[-1]))
    desired = log.aux.get("desired_y")
    if desired is not None and len(desired) >= 2:
        dt, dy = (desired.t_ns - t0) * 1e-9, desired.values[:, 0]
    else:  # no logged trajectory: the nominal triangular wave of the description
        dt, dy = _nominal_wave(params, pose.values[0, 1], (t1 - t0) * 1e-9)
    return RealRun(
        run=run_id,
        t=(pose.t_ns - t0) * 1e-9, y=pose.values[:, 1], z=pose.values[:, 2],
        tf=(wrench.t_ns - t0) * 1e-9, fy=wrench.values[:, 1], fz=wrench.values[:, 2],
        desired_t=dt, desired_y=dy, controller=ctrl, duration=(t1 - t0) * 1e-9, start=start,
    )


def _nominal_wave(params: dict, y0: float, duration: float) -> tuple[np.ndarray, np.ndarray]:
    from cutlab.rig.controllers import quintic

    T, a = float(params.get("stroke_duration", 3.0)), float(params.get("sawing_range", 0.04))
    t = np.arange(0.0, duration + 0.01, 0.01)
    k = np.floor(t / T).astype(int)
    s = np.array([quintic(r)[0] for r in (t - k * T) / T])
    y = np.where(k % 2 == 0, y0 + a * s, y0 + a * (1.0 - s))
    return t, y


class ReplayController:
    """The real run's admittance controller, in rig coordinates (offsets applied)."""

    name = "replay"

    def __init__(self, run: RealRun, y_offset: float, z_offset: float, kp_x: float = admittance.KP_X,
                 preload: float = 0.0):
        self.run = run
        self.y_offset = y_offset
        self.z_offset = z_offset
        self.kp_x = kp_x
        self.preload = preload
        #: s, when the replay's clock started (the pre-load reached); None while pressing.
        self.t0: float | None = None if preload > 0 else 0.0
        c = run.controller
        # While pre-loading: Y held where it is, Z under force control to the log's F_z.
        self._press = admittance.tracking_gains(c.k_a, (kp_x, c.k_p, 0.0), (0.0, 0.0, preload))
        self._hold = np.zeros(3)
        self._t = run.desired_t
        self._yd = run.desired_y + y_offset
        self._yd_dot = np.gradient(self._yd, self._t) if len(self._t) > 1 else np.zeros(1)
        # The tracking form of the law: K_p on Y and Z as identified, the X set point held at kp_x.
        self._gains = admittance.tracking_gains(c.k_a, (kp_x, c.k_p, c.k_p), (0.0, c.fd_y, 0.0))
        self._x0 = 0.0

    def start_offset(self) -> np.ndarray:
        return np.array([0.0, self.run.y[0] + self.y_offset, 0.0])

    def params(self) -> dict[str, Any]:
        return {"run": self.run.run, **self.run.controller.to_dict(), "start": self.run.start,
                "preload_n": self.preload, "replay_start_s": self.t0}

    def reset(self, obs: Observation, context: TaskContext) -> None:
        self._x0 = float(obs.position[0])
        self._hold = np.asarray(obs.position, dtype=float).copy()

    def desired(self, t: float) -> tuple[float, float, float, float]:
        """(y_d, yd_dot, z_d, zd_dot) at time t (s)."""
        c = self.run.controller
        yd = float(np.interp(t, self._t, self._yd))
        ydd = float(np.interp(t, self._t, self._yd_dot))
        zd = c.zd0 + self.z_offset - c.vz * t
        return yd, ydd, zd, -c.vz

    def act(self, obs: Observation) -> Action:
        if self.t0 is None:
            if obs.force[2] < self.preload and obs.t < PRELOAD_MAX:
                u, f_r = np.empty(3), np.empty(3)
                admittance.tracking_command(np.asarray(obs.position, dtype=float),
                                            np.asarray(obs.force, dtype=float), self._hold, np.zeros(3),
                                            self._press, u, f_r)
                return Action(cmd_vel=u, reference_force=f_r, desired_position=self._hold.copy())
            # Pressed in: the replay starts here, the real run's first Z mapped to this one.
            self.t0 = float(obs.t)
            self.z_offset = float(obs.position[2]) - float(self.run.z[0])
        yd, ydd, zd, zdd = self.desired(obs.t - self.t0)
        pd, vd = np.array([self._x0, yd, zd]), np.array([0.0, ydd, zdd])
        u, f_r = np.empty(3), np.empty(3)
        admittance.tracking_command(np.asarray(obs.position, dtype=float), np.asarray(obs.force, dtype=float),
                                    pd, vd, self._gains, u, f_r)
        return Action(cmd_vel=u, reference_force=f_r, desired_position=pd)


def replay(run: RealRun, obj: ObjectClass, seed: int = 0, config: RigConfig | None = None
           ) -> TrialRecord:
    """Simulate the run on the rig; returns the sim record (rig coordinates)."""
    preload = run.preload if run.start == "preload" else 0.0
    extra = PRELOAD_MAX if preload > 0 else 0.0
    config = dataclasses.replace(config or RigConfig(), time_limit=run.duration + extra, start_clearance=0.0)
    # Saw around the object's centre (y = 0), start with the edge on its top.
    y_offset = -run.saw_centre
    top = config.table_height + obj.shape.height  # nominal; the instance may differ slightly
    z_offset = top - float(run.z[0])
    ctrl = ReplayController(run, y_offset, z_offset, preload=preload)
    return run_trial(obj, ctrl, seed, config).record


def replayed_part(run: RealRun, sim: TrialRecord
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The part of a replay that stands beside the log: (times from the replay's start (s), FK
    positions (m), forces (N), desired positions (m) or None), without a pre-load phase and no
    longer than the log."""
    ts = sim.t_ns * 1e-9
    t0 = (sim.metadata.get("controller", {}).get("params", {}) or {}).get("replay_start_s") or 0.0
    if not t0:  # started in contact: the whole trial is the replay (it ran for the log's duration)
        return ts, sim.sim.get("fk_edge_position", sim.position), sim.force, sim.desired_position
    keep = (ts >= t0 - 1e-9) & (ts <= t0 + run.duration + 1e-9)
    pos = sim.sim.get("fk_edge_position", sim.position)[keep]
    desired = sim.desired_position[keep] if sim.desired_position is not None else None
    return ts[keep] - ts[keep][0], pos, sim.force[keep], desired


def compare(run: RealRun, sim: TrialRecord) -> dict[str, float]:
    """Per-run figures of sim and real, their ratios (sim/real), and trace RMS differences.

    The real positions come from the arm's forward kinematics, which does not see the compliance
    of the wrist, sensor and knife mount; the sim is compared on the same footing (its
    ``fk_edge_position``: wrist plus nominal edge offset, without the holder's deflection).
    """
    ts, pos, force, desired = replayed_part(run, sim)
    real = {
        "descent_rate": 1e3 * (run.z[-1] - run.z[0]) / run.duration,
        "peak_fz": float(np.abs(run.fz).max()),
        "peak_fy": float(np.abs(run.fy).max()),
        "y_amplitude": 1e3 * float(np.ptp(run.y)),
    }
    dur = max(ts[-1], 1e-9)
    simv = {
        "descent_rate": 1e3 * (pos[-1, 2] - pos[0, 2]) / dur,
        "peak_fz": float(np.abs(force[:, 2]).max()),
        "peak_fy": float(np.abs(force[:, 1]).max()),
        "y_amplitude": 1e3 * float(np.ptp(pos[:, 1])),
    }
    out: dict[str, float] = {}
    for k in METRICS:
        out[f"real_{k}"] = real[k]
        out[f"sim_{k}"] = simv[k]
        out[f"{k}_ratio"] = simv[k] / real[k] if abs(real[k]) > 1e-12 else float("nan")
    # Direction dependence of the lateral force (the real runs push harder one way, e.g. a
    # knife not square to the sawing axis): mean |F_y| on +Y strokes over that on -Y strokes.
    yd_dot = np.gradient(run.desired_y, run.desired_t) if len(run.desired_t) > 1 else np.zeros(1)
    out["real_fy_asymmetry"] = _asymmetry(run.fy, np.interp(run.tf, run.desired_t, yd_dot))
    sim_yd = desired[:, 1] if desired is not None else pos[:, 1]
    out["sim_fy_asymmetry"] = _asymmetry(force[:, 1], np.gradient(sim_yd, ts))
    fz_real = np.interp(ts, run.tf, run.fz)
    fy_real = np.interp(ts, run.tf, run.fy)
    out["rms_fz"] = float(np.sqrt(np.mean((force[:, 2] - fz_real) ** 2)))
    out["rms_fy"] = float(np.sqrt(np.mean((force[:, 1] - fy_real) ** 2)))
    out["real_rms_fz"] = float(np.sqrt(np.mean(fz_real ** 2)))
    out["real_rms_fy"] = float(np.sqrt(np.mean(fy_real ** 2)))
    return out


#: The terms of :func:`lateral_terms`.
LATERAL_TERMS = ("offset", "fz_coupling", "direction", "r2_gain_fz")


def lateral_terms(fy: np.ndarray, fz: np.ndarray, yd_dot: np.ndarray) -> dict[str, float]:
    """The lateral force as ``F_y = offset + fz_coupling F_z + direction sign(yd_dot)`` (N, N/N, N;
    least squares over one run), and how much of F_y's variance the F_z term explains beyond the
    other two (``r2_gain_fz``). ``direction`` is the friction that opposes each stroke; a blade or
    sensor tilted in the Y-Z plane would show as a ``fz_coupling`` shared by a setup's runs."""
    d = np.sign(yd_dot) * (np.abs(yd_dot) > 1e-4)
    full = np.column_stack([np.ones_like(fz), fz, d])
    coef, *_ = np.linalg.lstsq(full, fy, rcond=None)
    without = np.column_stack([np.ones_like(fz), d])
    c2, *_ = np.linalg.lstsq(without, fy, rcond=None)
    ss = max(float(((fy - fy.mean()) ** 2).sum()), 1e-30)
    r_full, r_without = fy - full @ coef, fy - without @ c2
    return {"offset": float(coef[0]), "fz_coupling": float(coef[1]), "direction": float(coef[2]),
            "r2_gain_fz": float(r_without @ r_without - r_full @ r_full) / ss}


def lateral(run: RealRun, sim: TrialRecord | None = None) -> dict[str, float]:
    """:func:`lateral_terms` of the real run, or of its replay ``sim``."""
    if sim is None:
        yd = np.interp(run.tf, run.desired_t, np.gradient(run.desired_y, run.desired_t))
        return lateral_terms(run.fy, run.fz, yd)
    ts, pos, force, desired = replayed_part(run, sim)
    yd = desired[:, 1] if desired is not None else pos[:, 1]
    return lateral_terms(force[:, 1], force[:, 2], np.gradient(yd, ts))


def _asymmetry(fy: np.ndarray, direction: np.ndarray) -> float:
    """Mean |F_y| while the desired Y moves up over the mean while it moves down (nan if one is
    missing)."""
    up, down = direction > 1e-4, direction < -1e-4
    if not up.any() or not down.any():
        return float("nan")
    lo = float(np.abs(fy[down]).mean())
    return float(np.abs(fy[up]).mean()) / lo if lo > 0 else float("nan")
