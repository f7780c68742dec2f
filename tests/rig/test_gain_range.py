"""The fixed-trajectory admittance controller over its gain range, K_a = 1e-4 to 2e-2 m/(s N).

The law on Y/Z is ``u = pd_dot - K_p (p - p_d) + K_a (F_s - F_d)`` (F_d = 0 by default). Each
property below follows from that law and the rig's arm model (an integrated-velocity servo behind
a series holder spring), and each bound is derived from the configuration in a comment, not tuned
to the measured figures. One soft class (zucchini), one seed, a short trial: free air until the
edge touches, then one sawing stroke in contact.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import make_controller
from cutlab.rig.objects import get_object
from cutlab.rig.runner import TrialResult, run_trial

GAINS = (1e-4, 1e-3, 5e-3, 2e-2)  # m/(s N)
OBJECT = "zucchini"
SEED = 1
SETTLE_S = 0.5  # s, start-up transient left out of the tracking check (see below)


def _time_limit() -> float:
    """Sim time (s): the steady descent z_decrement / stroke_duration covers the start clearance
    in clearance / rate (3 s at the defaults), then one more stroke of cutting (3 s)."""
    c = make_controller("fixed").config
    rate = c.z_decrement / c.stroke_duration
    return RigConfig().start_clearance / rate + c.stroke_duration


CONFIG = dataclasses.replace(RigConfig(), time_limit=_time_limit())


@functools.cache
def _trial(k_a: float) -> TrialResult:
    ctrl = make_controller("fixed", {"k_a": k_a})
    return run_trial(get_object(OBJECT), ctrl, SEED, CONFIG)


def _times(res: TrialResult) -> np.ndarray:
    return res.record.t_ns * 1e-9


def _contact_index(res: TrialResult) -> int:
    ct = res.outcome.contact_time_s
    assert ct is not None, "the knife never touched the object"
    return int(np.argmax(_times(res) >= ct - 1e-9))


def _y_tracking_bound(k_a: float, max_fy: float) -> float:
    """Largest |p_y - p_d,y| (m) the linear loop allows, given the largest |F_s,y| (N) it saw.

    The arm is an integrated-velocity servo: in a steady ramp its wrist trails the integrated
    command by tau_s = servo_kv / servo_kp (0.03 s), and a command held for one control period
    adds half a period of delay. With tau = tau_s + dt / 2 the wrist error obeys, to first order
    in K_p tau (0.035), ``e' + K_p e = -tau pd'' + K_a F`` -- a first-order low-pass whose
    L-infinity gain is 1 / K_p -- so ``|e_wrist| <= (tau max|pd''| + K_a max|F|) / K_p``. The edge
    sits behind the holder spring: its deflection F / k_h enters the loop (K_p F / k_h on the
    right-hand side) and the edge reading itself, adding 2 max|F| / k_h. The quintic stroke of
    range a over T has max|pd''| = a (10 / sqrt 3) / T^2. A 10 % margin covers the neglected
    second-order terms (K_p tau, the servo's and holder's damped resonances, sensor noise in the
    holder force).
    """
    rc, cc = CONFIG, make_controller("fixed", {"k_a": k_a}).config
    tau = rc.robot.servo_kv / rc.robot.servo_kp + 0.5 / rc.control_rate
    max_acc = cc.sawing_range * (10.0 / np.sqrt(3.0)) / cc.stroke_duration ** 2
    lag = tau * max_acc / cc.kp_y
    force = k_a * max_fy / cc.kp_y + 2.0 * max_fy / rc.robot.holder_stiffness
    return 1.1 * (lag + force)


@pytest.mark.parametrize("k_a", GAINS)
def test_y_tracking_error_stays_within_the_admittance_offset(k_a):
    res = _trial(k_a)
    rec = res.record
    # Y starts at rest (the quintic stroke has zero initial velocity) but Z starts with a velocity
    # step; 0.5 s is > 15 servo lags tau_s, long after the start-up transient has died out.
    late = _times(res) >= SETTLE_S
    err = np.abs(rec.position[late, 1] - rec.desired_position[late, 1])
    max_fy = float(np.max(np.abs(rec.force[:, 1])))
    bound = _y_tracking_bound(k_a, max_fy)
    assert np.isfinite(err).all()
    assert err.max() <= bound, f"K_a={k_a:g}: |e_y| {1e3 * err.max():.3f} mm > {1e3 * bound:.3f} mm"


@pytest.mark.parametrize("k_a", GAINS)
def test_force_stays_below_the_protective_stop(k_a):
    res = _trial(k_a)
    f = np.linalg.norm(res.record.force, axis=1)
    assert np.isfinite(f).all()
    # The task's supervisor: |F_s| above stop_force for stop_duration ends the trial. Compliance
    # only yields to force (K_a F_s moves the arm along F_s), so no gain in range may trip it.
    assert res.outcome.outcome == "time_limit"
    assert res.outcome.protective_stops == 0
    longest, run = 0, 0
    for above in f > CONFIG.stop_force:
        run = run + 1 if above else 0
        longest = max(longest, run)
    assert longest / CONFIG.control_rate < CONFIG.stop_duration


def _z_sensor_allowance(k_a: float, duration: float) -> float:
    """How far below its desired Z (m) sensor error alone can move the edge over ``duration`` s.

    With F_d = 0 the arm obeys ``e' + K_p e = K_a F_s``, so a force error in F_s shifts e by
    K_a / K_p per N. White noise sigma held for dt gives e a std of K_a sigma sqrt(dt / (2 K_p));
    the bias random walk moves by drift sqrt(duration) after contact (the tare error is already
    in e(t_c), the edge having settled for many 1 / K_p in free air). Four standard deviations
    of each.
    """
    rc, kp = CONFIG, make_controller("fixed", {"k_a": k_a}).config.kp_z
    noise = k_a * rc.sensor.force_noise * np.sqrt(1.0 / (2.0 * kp * rc.control_rate))
    drift = k_a / kp * rc.sensor.force_drift * np.sqrt(duration)
    return 4.0 * (noise + drift)


@pytest.mark.parametrize("k_a", GAINS)
def test_knife_descends_into_the_object_and_never_outruns_its_command(k_a):
    res = _trial(k_a)
    rec, t = res.record, _times(res)
    kc = _contact_index(res)
    z = rec.position[:, 2]
    descent = z[kc] - z[-1]
    rate_mm_s = 1e3 * descent / (t[-1] - t[kc])
    assert descent > 0.0 and rate_mm_s > 0.0, f"K_a={k_a:g}: no descent ({rate_mm_s:.3f} mm/s)"
    # The material only pushes the edge up (F_s,z >= 0), and with F_d = 0 that only makes u_z
    # slower than the tracking command: the wrist error obeys e_w' + K_p e_w = K_a F_z - K_p F_z/k_h
    # and the edge error is e_w + F_z / k_h, so after contact the edge can fall below
    # min(e_z(t_c), 0) only by the holder deflection it releases when the material gives way,
    # at most max F_s,z / k_h (10 % margin for the holder's damped rebound), plus sensor error.
    # A model that pulled the knife into the object (or a wrong sign of K_a) breaks this.
    e_z = z - rec.desired_position[:, 2]
    release = float(np.max(rec.force[kc:, 2])) / CONFIG.robot.holder_stiffness
    floor = min(e_z[kc], 0.0) - 1.1 * release - _z_sensor_allowance(k_a, t[-1] - t[kc])
    assert e_z[kc:].min() >= floor, (
        f"K_a={k_a:g}: edge {1e3 * -e_z[kc:].min():.3f} mm below p_d,z, floor {1e3 * -floor:.3f} mm")


@pytest.mark.parametrize("k_a", GAINS[1:])
def test_more_compliance_presses_less(k_a):
    """The admittance term moves the arm away from the contact force at K_a F_s; a larger K_a
    backs off sooner, so the knife indents less and the mean |F_z| in contact cannot be larger
    than with the stiffest gain (a wrong sign would turn the yield into a push)."""

    def mean_fz(res: TrialResult) -> float:
        return float(np.mean(np.abs(res.record.force[_contact_index(res):, 2])))

    assert mean_fz(_trial(k_a)) <= mean_fz(_trial(GAINS[0]))
