"""Identify the admittance controller a run was recorded with, from its own logs.

The data-collection controller commands ``v = K_a (F_s - F_r)`` with the reference force
``F_r = F_d - K_a^-1 (pd_dot - K_p e_p)`` (paper, eqs. 1-2), and the real runs logged ``F_r``
(f_ref), the desired sawing position ``p_d,y`` (trajectory.txt), the position and the wrench.
Everything the replay needs is identifiable from those logs, so a run's description is checked
against them rather than trusted:

* **reference-force law, Y** (exact: it is the controller's own arithmetic):
  ``F_r,y = F_d,y + (K_p / K_a) e_y - (1 / K_a) pd_dot,y`` is linear in ``[e_y, pd_dot,y, 1]``,
  so one least-squares fit gives ``K_a``, ``K_p`` and ``F_d,y`` (on the 34 runs of
  ../shared/real-cutting: K_a within 1 % of every description, K_p = 1.01-1.03 1/s,
  R^2 > 0.9999; the undescribed 12_05/25 gives K_a = 0.008);
* **reference-force law, Z**, with that ``K_p``, ``F_d,z = 0`` and a steady descent
  ``p_d,z = z_d0 - v t``: ``K_a F_r,z - K_p z = (v - K_p z_d0) + K_p v t`` gives ``v`` and ``z_d0``;
* **velocity law** (an independent check through the arm): the position moved over 0.1 s windows
  against the integral of ``F_s - F_r`` over the same window, allowing the arm a delay of up to
  0.15 s, gives the gain the arm realised and its R^2 per axis. On the real runs the YuMi realised
  0.6-1.0 of the commanded velocity, about 0.1 s late (``tracking`` and ``tracking_delay``).

A description whose ``K_a`` lies more than a factor :data:`GAIN_AGREEMENT` from the identified one
contradicts the logs (:func:`gain_conflict`); ingest and calibrate name such runs, and the replay
uses the identified gain unless asked for the described one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from cutlab.errors import InputError
from cutlab.trial import TrialLog

GainSource = Literal["identified", "described"]
#: A described K_a within this factor of the identified one agrees with the logs.
GAIN_AGREEMENT = 2.0
#: Window (s) of the velocity-law check: long enough to average the position's quantisation and
#: the wrench noise, short against a 2-3 s sawing stroke.
VELOCITY_WINDOW = 0.1
#: Longest delay (s) the velocity-law check allows the arm: a velocity interface such as YuMi's
#: EGM answers within ~0.1 s; longer shifts would start matching the periodic strokes instead.
MAX_DELAY = 0.15
_GRID_DT = 0.005  # s, the common clock of the velocity-law check (the logs run at 200-340 Hz)


@dataclass(frozen=True)
class VelocityCheck:
    """The velocity law ``v = K_a (F_s - F_r)`` as the arm realised it.

    Attributes:
        k_a: the realised gain (m/(s N)), both axes together.
        r2_y, r2_z: R^2 of the windowed fit per axis (1: the arm moved exactly as commanded).
        delay: the arm's delay (s) that fits best, within ``[0, MAX_DELAY]``.
    """

    k_a: float
    r2_y: float
    r2_z: float
    delay: float


@dataclass(frozen=True)
class IdentifiedController:
    """The fixed-trajectory controller of a run, in the robot's frame.

    Attributes:
        k_a: compliance the replay uses (m/(s N)): ``k_a_identified`` or ``k_a_described`` as
            ``gain_source`` says.
        k_p: stiffness (1/s).
        fd_y: desired force on Y (N).
        zd0: desired Z at the log's start (m).
        vz: desired descent rate (m/s, positive down).
        r2_y: R^2 of the Y reference-force fit (1: the law explains f_ref exactly).
        identified: False where the log lacks f_ref or the desired trajectory and defaults were
            used (then ``k_a`` is the described gain).
        gain_source: where ``k_a`` came from.
        k_a_identified: K_a of the reference-force law (None where not identifiable).
        k_a_described: K_a of the run's description (None without one).
        tracking: realised / identified gain of the velocity law (None where not checked).
        tracking_r2_y, tracking_r2_z, tracking_delay: that check's R^2 per axis and delay (s).
    """

    k_a: float
    k_p: float
    fd_y: float
    zd0: float
    vz: float
    r2_y: float
    identified: bool
    gain_source: GainSource = "described"
    k_a_identified: float | None = None
    k_a_described: float | None = None
    tracking: float | None = None
    tracking_r2_y: float | None = None
    tracking_r2_z: float | None = None
    tracking_delay: float | None = None

    def to_dict(self) -> dict[str, float | bool | str | None]:
        return asdict(self)


def r_squared(resid: np.ndarray, target: np.ndarray) -> float:
    """R^2 of ``target`` given the residuals ``resid`` (1: explained exactly)."""
    return 1.0 - float(resid @ resid) / max(float(((target - target.mean()) ** 2).sum()), 1e-30)


def _lstsq(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    return coef, r_squared(b - a @ coef, b)


def velocity_check(log: TrialLog) -> VelocityCheck | None:
    """Fit the velocity law on 0.1 s windows, searching the arm's delay (see the module doc).

    None where the log lacks the reference force or is shorter than a few windows.
    """
    pose, wrench, fref = log.series.get("ee_pose"), log.series["wrench"], log.series.get("reference_force")
    if fref is None or pose is None:
        return None
    t0 = max(int(pose.t_ns[0]), int(wrench.t_ns[0]), int(fref.t_ns[0]))
    t1 = min(int(pose.t_ns[-1]), int(wrench.t_ns[-1]), int(fref.t_ns[-1]))
    grid = np.arange(0.0, (t1 - t0) * 1e-9, _GRID_DT)
    n = round(VELOCITY_WINDOW / _GRID_DT)
    max_shift = round(MAX_DELAY / _GRID_DT)
    if len(grid) < 4 * n + max_shift:
        return None
    moved, pushed = [], []  # per axis: window displacement (m), window integral of F_s - F_r (N s)
    for axis in (1, 2):
        p = np.interp(grid, (pose.t_ns - t0) * 1e-9, pose.values[:, axis])
        x = (np.interp(grid, (wrench.t_ns - t0) * 1e-9, wrench.values[:, axis])
             - np.interp(grid, (fref.t_ns - t0) * 1e-9, fref.values[:, axis]))
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1])) * _GRID_DT])
        moved.append(p[n:] - p[:-n])
        pushed.append(integral[n:] - integral[:-n])
    best: VelocityCheck | None = None
    best_r2 = -math.inf
    for shift in range(max_shift + 1):
        m = [v[shift:] for v in moved]
        f = [v[:len(v) - shift] for v in pushed]
        mm, ff = np.concatenate(m), np.concatenate(f)
        k = float(ff @ mm) / max(float(ff @ ff), 1e-30)
        r2 = r_squared(mm - k * ff, mm)
        if r2 > best_r2:
            best_r2 = r2
            best = VelocityCheck(k, r_squared(m[0] - k * f[0], m[0]), r_squared(m[1] - k * f[1], m[1]),
                                 shift * _GRID_DT)
    return best


def identify(log: TrialLog, described_k_a: float | None = None, z_decrement: float | None = None,
             stroke_duration: float | None = None, gain: GainSource = "identified",
             check_velocity: bool = True) -> IdentifiedController:
    """Identify the run's controller on the pose clock (see the module docstring).

    Args:
        log: the run (needs ``ee_pose``; ``reference_force`` and aux ``desired_y`` to identify).
        described_k_a: K_a of the run's description (m/(s N)), if it has one.
        z_decrement, stroke_duration: the description's descent per stroke (m) and stroke time
            (s): the nominal descent where the log cannot identify one.
        gain: which K_a the replay uses: the identified one (default) or the described one.
        check_velocity: also run :func:`velocity_check` (the ``tracking`` fields; None without).

    Raises:
        InputError: the gain asked for is not available (no description, or a log that lacks
            f_ref or the desired trajectory and has no description either).
    """
    if described_k_a is not None and not described_k_a > 0:
        raise InputError(f"described K_a must be positive, got {described_k_a!r}")
    pose = log.require_pose("the log", "identifying the gains")
    t = pose.t_ns
    ts = (t - t[0]) * 1e-9
    y, z = pose.values[:, 1], pose.values[:, 2]
    fref = log.series.get("reference_force")
    desired = log.aux.get("desired_y")
    nominal_v = (z_decrement / stroke_duration) if z_decrement and stroke_duration else 0.0
    if fref is None or desired is None or len(desired) < 3:
        if described_k_a is None:
            raise InputError("the log has no reference force or desired trajectory to identify the "
                             "controller from, and no description gives K_a")
        if gain == "identified":
            gain = "described"  # nothing to identify: the description is all there is
        return IdentifiedController(described_k_a, 1.0, 0.0, float(z[0]), nominal_v, float("nan"), False,
                                    gain, None, described_k_a)
    yd = np.interp(t.astype(np.float64), desired.t_ns.astype(np.float64), desired.values[:, 0])
    yd_dot = np.gradient(yd, ts)
    fy = np.interp(t.astype(np.float64), fref.t_ns.astype(np.float64), fref.values[:, 1])
    fz = np.interp(t.astype(np.float64), fref.t_ns.astype(np.float64), fref.values[:, 2])
    (over_e, over_v, fd_y), r2 = _lstsq(np.column_stack([y - yd, yd_dot, np.ones_like(ts)]), fy)
    # The desired velocity enters f_ref as -pd_dot / K_a: a coefficient that is not clearly
    # negative (a log without sawing, or not this law) identifies no gain.
    k_a_id = -1.0 / over_v if over_v < 0 and math.isfinite(over_v) else None
    if gain == "identified" and k_a_id is not None:
        k_a, k_p = k_a_id, over_e * k_a_id
    elif described_k_a is not None:
        gain = "described"
        k_a = described_k_a
        # With a given K_a the Y law is K_a F_r,y + pd_dot = K_a F_d,y + K_p e_y.
        (k_p, c_y), r2 = _lstsq(np.column_stack([y - yd, np.ones_like(ts)]), k_a * fy + yd_dot)
        fd_y = c_y / k_a
    else:
        raise InputError("the reference force does not follow the admittance law (no K_a identified) "
                         "and no description gives K_a")
    (slope, c_z), _ = _lstsq(np.column_stack([ts, np.ones_like(ts)]), k_a * fz - k_p * z)
    vz = slope / k_p
    zd0 = (vz - c_z) / k_p
    check = velocity_check(log) if check_velocity else None
    tracking = check.k_a / k_a_id if check is not None and k_a_id else None
    return IdentifiedController(
        float(k_a), float(k_p), float(fd_y), float(zd0), float(vz), float(r2), True, gain,
        None if k_a_id is None else float(k_a_id), described_k_a,
        tracking, check.r2_y if check else None, check.r2_z if check else None,
        check.delay if check else None)


def gain_conflict(ctrl: IdentifiedController) -> str | None:
    """A sentence saying how the description contradicts the logs, or None where they agree."""
    described, found = ctrl.k_a_described, ctrl.k_a_identified
    if described is None or found is None:
        return None
    if 1.0 / GAIN_AGREEMENT <= described / found <= GAIN_AGREEMENT:
        return None
    return (f"its description says K_a = {described:g} m/(s N) but its logs give {found:.4g} "
            f"(reference-force law, R^2 {ctrl.r2_y:.3f})")


__all__ = ["GAIN_AGREEMENT", "GainSource", "IdentifiedController", "VelocityCheck", "gain_conflict",
           "identify", "velocity_check"]
