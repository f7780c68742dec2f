"""The admittance law: one definition, its compiled and Python forms equal, and every caller through it."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.rig import admittance
from cutlab.rig.interface import Observation, TaskContext

CTX = TaskContext(table_height=0.0, saw_centre_y=0.0, object_top=0.03, control_dt=0.01)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.int64)  # -0.0 and 0.0 differ here


def test_compiled_and_python_forms_give_the_same_bits():
    rng = np.random.default_rng(0)
    for k in range(300):
        position, force, pd, vd = (rng.normal(0.0, s, 3) for s in (0.02, 6.0, 0.02, 0.03))
        bound = 0.0 if k % 3 == 0 else float(rng.uniform(0.5, 10.0))
        gains = admittance.tracking_gains(float(np.exp(rng.uniform(-7, -4))), tuple(rng.uniform(0, 3, 3)),
                                          (0.0, *rng.normal(0, 2, 2)), bound)
        outs = []
        for fn in (admittance.tracking_command, admittance.tracking_command.py_func):
            u, f_r = np.empty(3), np.empty(3)
            fn(position, force, pd, vd, gains, u, f_r)
            outs.append((u, f_r))
        assert np.array_equal(_bits(outs[0][0]), _bits(outs[1][0]))
        assert np.array_equal(_bits(outs[0][1]), _bits(outs[1][1]))
        f_ref = rng.normal(0, 8, 3)
        us = []
        for fn in (admittance.reference_command, admittance.reference_command.py_func):
            u = np.empty(3)
            fn(position, force, f_ref, float(pd[0]), float(gains[admittance.GA_KA]), 2.0, u)
            us.append(u)
        assert np.array_equal(_bits(us[0]), _bits(us[1]))


def test_the_two_forms_are_one_law():
    """The tracking form's (u, F_r) satisfy the reference form's u = K_a (F_s - F_r) on Y and Z (closed
    form), with the bound's clipping or without, and X is pure set-point tracking."""
    rng = np.random.default_rng(1)
    for bound in (0.0, 2.0):
        for _ in range(100):
            position, force, pd, vd = (rng.normal(0.0, s, 3) for s in (0.02, 6.0, 0.02, 0.03))
            k_a, kp = 0.004, (2.0, 1.0, 0.7)
            u, f_r = np.empty(3), np.empty(3)
            admittance.tracking_command(position, force, pd, vd,
                                        admittance.tracking_gains(k_a, kp, (0.0, 0.5, 1.0), bound), u, f_r)
            np.testing.assert_allclose(u[1:], k_a * (force[1:] - f_r[1:]), rtol=1e-12, atol=1e-15)
            assert u[0] == vd[0] - kp[0] * (position[0] - pd[0])
            if bound:
                assert np.all(np.abs(f_r[1:]) <= bound)
        u = np.empty(3)
        admittance.reference_command(position, force, f_r, 0.001, k_a, 2.0, u)
        np.testing.assert_allclose(u, [-2.0 * (position[0] - 0.001), *(k_a * (force[1:] - f_r[1:]))])


def _shifted(monkeypatch: pytest.MonkeyPatch, name: str, du: float = 1.0) -> None:
    """Replace ``admittance.<name>`` by the law plus ``du`` m/s on Z: a path that computes the law
    itself instead of calling it would not see the change."""
    original = getattr(admittance, name)
    at = {"tracking_command": 5, "reference_command": 6}[name]  # the argument u is written to

    def shifted(*args):
        original(*args)
        args[at][2] += du

    monkeypatch.setattr(admittance, name, shifted)


def _obs(t: float = 0.5, z: float = 0.02) -> Observation:
    return Observation(t=t, position=np.array([0.001, 0.002, z]), force=np.array([0.3, 2.0, 4.0]),
                       torque=np.zeros(3))


def _fixed():
    from cutlab.rig.controllers import FixedTrajectoryController

    ctrl = FixedTrajectoryController()
    ctrl.reset(_obs(0.0), CTX)
    return lambda: ctrl.act(_obs())


def _replay():
    from cutlab.calibrate.rig_replay import RealRun, ReplayController
    from cutlab.gains import IdentifiedController

    t = np.linspace(0.0, 4.0, 401)
    run = RealRun(run="synthetic", t=t, y=0.01 * np.sin(t), z=0.03 - 0.001 * t, tf=t, fy=np.zeros_like(t),
                  fz=np.ones_like(t), desired_t=t, desired_y=0.02 * np.sin(t),
                  controller=IdentifiedController(k_a=0.004, k_p=1.0, fd_y=0.2, zd0=0.03, vz=0.002, r2_y=1.0,
                                                  identified=True),
                  duration=4.0)
    ctrl = ReplayController(run, 0.0, 0.0)
    ctrl.reset(_obs(0.0), CTX)
    return lambda: ctrl.act(_obs())


def _exploration():
    from cutlab.rig.exploration import ReferenceForceController

    ctrl = ReferenceForceController()
    ctrl.reset(_obs(0.0), CTX)
    ctrl.act(_obs(0.0))  # in contact (|F_s| above 0.5 N): the policy has taken over

    def act():
        ctrl.k = 1  # the same block every call
        return ctrl.act(_obs())

    return act


def _push():
    from cutlab.rig.push import PushController

    ctrl = PushController()
    ctrl.reset(_obs(0.0), CTX)
    for k in range(12):  # in contact (|F_s| above 0.5 N): the push takes over after a block
        ctrl.act(_obs(0.01 * k))
    return lambda: ctrl.act(_obs(0.125))


def _mpc():
    from cutlab.mpc.controller import MpcConfig, MpcController
    from tests.mpc.helpers import tiny_meta, tiny_net

    ctrl = MpcController(tiny_net(), tiny_meta(), MpcConfig(samples=8))
    ctrl.reset(_obs(0.0), CTX)
    for k in range(25):  # contact, a block measured, the first plans
        ctrl.act(_obs(0.01 * k))
    return lambda: ctrl.act(_obs(0.255))


def _env():
    pytest.importorskip("gymnasium")
    from cutlab.envs import CuttingEnv
    from cutlab.rig.config import RigConfig

    env = CuttingEnv(object_name="cake", rig=RigConfig(time_limit=1.0))

    def step():
        env.reset(seed=3)
        env.step(np.array([1.0, 2.0]))
        return env.session.u_log[0].copy()  # the command the step applied

    return step


PATHS = {"fixed trajectory (rig, baseline)": ("tracking_command", _fixed),
         "real-run replay (calibration)": ("tracking_command", _replay),
         "exploration policy (collect --policy reference)": ("reference_command", _exploration),
         "MPC": ("reference_command", _mpc),
         "push (the MPC's model-free control)": ("reference_command", _push),
         "gym env": ("reference_command", _env)}


@pytest.mark.parametrize("path", list(PATHS))
def test_every_controller_goes_through_the_one_law(path, monkeypatch):
    name, make = PATHS[path]
    act = make()
    before = act()
    _shifted(monkeypatch, name)
    after = act()
    u0 = before.cmd_vel if hasattr(before, "cmd_vel") else before
    u1 = after.cmd_vel if hasattr(after, "cmd_vel") else after
    np.testing.assert_allclose(u1 - u0, [0.0, 0.0, 1.0], atol=1e-12)
