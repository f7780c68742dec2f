"""The arm, the holder and the wrist sensor: signs, tracking, gravity compensation, stability."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.rig.config import RigConfig, SensorConfig
from cutlab.rig.interface import Action, Observation, TaskContext
from cutlab.rig.objects import builtin_objects
from cutlab.rig.runner import run_trial
from cutlab.rig.sensor import ForceTorqueSensor
from tests.conftest import block_class
from tests.rig.helpers import make_physics

QUIET = SensorConfig(force_noise=0.0, torque_noise=0.0, force_drift=0.0)


def test_sensor_reads_an_upward_push_as_positive_z_after_tare():
    config = RigConfig(cutting=False, sensor=QUIET)
    ph = make_physics(block_class(), config=config, start_height=0.05)
    sensor = ForceTorqueSensor(QUIET, np.random.default_rng(0), 0.01)
    ph.step(50)
    f0, t0 = ph.wrench_on_knife()
    assert f0[2] == pytest.approx(-config.robot.knife_mass * 9.81, rel=1e-3)  # the knife's weight
    sensor.tare(f0[None], t0[None])
    ph.data.xfrc_applied[ph.knife_id, :3] = [0.0, 2.0, 5.0]  # push the knife up (and along +Y)
    ph.step(1000)
    f, _ = sensor.read(*ph.wrench_on_knife())
    np.testing.assert_allclose(f, [0.0, 2.0, 5.0], atol=1e-3)


def test_sensor_torque_is_the_moment_of_a_force_at_the_edge():
    config = RigConfig(cutting=False, sensor=QUIET)
    ph = make_physics(block_class(), config=config, start_height=0.05)
    ph.step(50)
    _f0, t0 = ph.wrench_on_knife()
    # Apply +F_z at the edge, 3 cm off-centre along +Y: torque about the sensor is r x F.
    F, dy = 4.0, 0.03
    com = ph.data.xipos[ph.knife_id]
    edge = ph.edge_position()
    r = edge + np.array([0.0, dy, 0.0]) - com
    ph.data.xfrc_applied[ph.knife_id, :3] = [0.0, 0.0, F]
    ph.data.xfrc_applied[ph.knife_id, 3:] = np.cross(r, [0.0, 0.0, F])
    ph.step(1000)
    _, t = ph.wrench_on_knife()
    sensor_pos = ph.data.site_xpos[ph.sensor_site]
    expected = np.cross(edge + np.array([0.0, dy, 0.0]) - sensor_pos, [0.0, 0.0, F])
    np.testing.assert_allclose(t - t0, expected, atol=2e-3)


def test_servo_tracks_within_1mm_s_under_5N_and_gravity_is_compensated():
    config = RigConfig(cutting=False)
    ph = make_physics(block_class(), config=config, start_height=0.08)
    z0 = ph.edge_position()[2]
    ph.step(2000)  # no command: a gravity-compensated arm holds still
    assert abs(ph.edge_position()[2] - z0) < 1e-6
    ph.data.xfrc_applied[ph.knife_id, 2] = 5.0
    for vz in (-0.01, 0.02):
        ph.set_velocity_command(np.array([0.0, 0.0, vz]))
        ph.step(1500)
        v = ph.edge_velocity()
        assert abs(v[2] - vz) < 1.0e-3


def test_force_limit_holds_a_blocked_arm():
    config = RigConfig(cutting=False)
    ph = make_physics(block_class(), config=config, start_height=0.08)
    ph.data.xfrc_applied[ph.knife_id, 2] = 40.0  # more than the arm can resist
    ph.set_velocity_command(np.array([0.0, 0.0, -0.01]))
    ph.step(500)
    assert abs(ph.data.actuator_force[2]) == pytest.approx(config.robot.force_limit, rel=1e-6)
    assert ph.edge_velocity()[2] > 0.0  # pushed back up


class _PressController:
    """Steady pressing: u_z = K_a (F_s,z - F_d) with X/Y held (set-point stiffness)."""

    name = "press"

    def __init__(self, k_a: float, f_d: float):
        self.k_a, self.f_d = k_a, f_d

    def start_offset(self):
        return np.zeros(3)

    def params(self):
        return {"k_a": self.k_a, "f_d": self.f_d}

    def reset(self, obs: Observation, context: TaskContext) -> None:
        self.p0 = obs.position.copy()

    def act(self, obs: Observation) -> Action:
        u = -2.0 * (obs.position - self.p0)
        u[2] = self.k_a * (obs.force[2] - self.f_d)
        return Action(cmd_vel=u, reference_force=np.array([0.0, 0.0, self.f_d]))


def test_admittance_loop_is_stable_on_the_stiffest_material_at_the_largest_gain():
    """Carrot core at K_a = 0.01 m/(s N) (the largest gain of the real runs): F_s settles at F_d
    with sensor-level noise, no limit cycle, and the command does not chatter."""
    core = builtin_objects()["carrot"].layers[-1]
    cls = block_class(toughness=core.toughness, stiffness=core.indentation_stiffness,
                      face_pressure=core.face_pressure, name="core_block")
    config = RigConfig(time_limit=8.0)
    res = run_trial(cls, _PressController(k_a=0.01, f_d=8.0), seed=0, config=config)
    rec = res.record
    late = rec.t_ns > 4e9
    fz, uz = rec.force[late, 2], rec.cmd_vel[late, 2]
    assert res.outcome.outcome == "time_limit"
    assert abs(fz.mean() - 8.0) < 0.2
    assert fz.std() < 2.5 * config.sensor.force_noise  # only the sensor's own noise
    assert np.abs(np.diff(uz)).max() < 3e-3  # m/s per step: no chatter


def test_sustained_excessive_force_triggers_a_protective_stop():
    """Pressing for 18 N on a block the arm cannot cut: |F_s| > 15 N for 0.2 s stops the trial."""
    cls = block_class(toughness=2.0e4, name="uncuttable")
    config = RigConfig(time_limit=20.0)
    res = run_trial(cls, _PressController(k_a=0.005, f_d=18.0), seed=0, config=config)
    out = res.outcome.to_dict()
    assert out["outcome"] == "protective_stop" and out["protective_stops"] == 1
    assert not out["completed"]
    f = np.linalg.norm(res.record.force, axis=1)
    # The stop came after 0.2 s above the threshold, not at the first crossing.
    above = np.flatnonzero(f > config.stop_force)
    assert above.size >= 20 and f[-1] > config.stop_force
    assert out["sim_time_s"] < config.time_limit
