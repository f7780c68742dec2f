"""Closed-form and monotone properties of the cutting-resistance model."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.rig.config import RigConfig
from cutlab.rig.cutting import S_FRICTION_WORK, build_tables, cutting_step
from cutlab.rig.objects import builtin_objects, parse_object, sample_instance
from tests.conftest import block_class
from tests.rig.helpers import drive, make_physics

DOWN_SLOW = -1.0e-3  # m/s, a quasi-static press


def _cut_area(ph) -> float:
    """Cut area (m^2) from the crack profile: sum over columns of (top - front) * dy."""
    t = ph.cut.tables
    has = t.top > -1.0
    return float(np.sum((t.top - ph.cut.zc)[has]) * t.dy)


def test_quasi_static_press_does_fracture_work_toughness_times_area():
    """A slow straight press through a frictionless homogeneous block does work R * A."""
    cls = block_class(toughness=1200.0, face_pressure=0.0)
    ph = make_physics(cls)
    R = 1200.0 * ph.config.toughness_scale  # what the rig applies (a calibrated factor)
    out = drive(ph, lambda t: np.array([0.0, 0.0, DOWN_SLOW]), duration=28.0)
    area = _cut_area(ph)
    width = cls.shape.width
    assert area > 0.4 * width * cls.shape.height  # pressed through a good part of it
    # The cut area matches the edge's descent below the top, less the final indentation R/k.
    k_edge = 2.0e6 / (1.0 + 2.0e6 / ph.config.support_stiffness)
    depth_edge = cls.shape.height - (ph.edge_position()[2] - ph.config.table_height)
    assert area == pytest.approx(width * (depth_edge - R / k_edge), rel=0.01)
    # Energy: the work done equals R * A plus the elastic energy still stored at the front.
    stored = 0.5 * R ** 2 / k_edge * width
    assert float(out["work"]) == pytest.approx(R * area + stored, rel=0.02)
    assert float(out["work"]) == pytest.approx(R * area, rel=0.05)
    # The fracture energy read off the crack profile is R * A to rounding in a homogeneous block.
    assert ph.cut.fracture_energy() == pytest.approx(R * area, rel=1e-9)


def test_fracture_energy_integrates_each_layers_toughness():
    """Through a box with a core three times as tough (the inner half), a straight press's work is
    the fracture energy of the crack profile plus the friction's work and the elastic energy at
    the front, and that energy lies between the outer and the core toughness times the area."""
    layer = {"indentation_stiffness": 2.0e6, "face_pressure": 1.5e4, "static_friction": 0.5,
             "kinetic_friction": 0.3, "viscosity": 10.0}
    cls = parse_object({
        "name": "cored",
        "shape": {"kind": "box", "width": 0.04, "height": 0.03},
        "variation": {"size_rel_std": 0.0, "position_std": 0.0, "material_rel_std": 0.0},
        "layers": [{"name": "outer", "rho_inner": 0.5, "toughness": 400.0, **layer},
                   {"name": "core", "rho_inner": 0.0, "toughness": 1200.0, **layer}],
    }, "<test cored block>")
    ph = make_physics(cls)
    scale = ph.config.toughness_scale
    out = drive(ph, lambda t: np.array([0.0, 0.0, DOWN_SLOW]), duration=22.0)
    area = _cut_area(ph)
    energy = ph.cut.fracture_energy()
    assert 400.0 * scale * area * 1.1 < energy < 1200.0 * scale * area * 0.9  # both layers cut
    friction = float(ph.cut.state[S_FRICTION_WORK])
    k_edge = 2.0e6 / (1.0 + 2.0e6 / ph.config.support_stiffness)
    stored = 0.5 * (1200.0 * scale) ** 2 / k_edge * cls.shape.width  # at most (the core's front)
    assert energy + friction <= float(out["work"]) <= energy + friction + stored * 1.05


def test_friction_work_is_accounted_for():
    """With face friction the work is R * A plus the dissipated friction work."""
    cls = block_class(toughness=900.0, face_pressure=2.0e4, viscosity=20.0)
    ph = make_physics(cls)
    R = 900.0 * ph.config.toughness_scale
    out = drive(ph, lambda t: np.array([0.0, 0.0, DOWN_SLOW]), duration=20.0)
    area = _cut_area(ph)
    friction = float(ph.cut.state[S_FRICTION_WORK])
    assert friction > 0.1 * R * area  # friction matters in this test
    k_edge = 2.0e6 / (1.0 + 2.0e6 / ph.config.support_stiffness)
    stored = 0.5 * R ** 2 / k_edge * cls.shape.width
    assert float(out["work"]) == pytest.approx(R * area + friction + stored, rel=0.03)


def _mean_push(ph, saw_amplitude: float, duration: float = 12.0) -> float:
    """Mean vertical cutting force (N) over the second half of a press at 2 mm/s."""
    def vel(t):
        vy = saw_amplitude * 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)
        return np.array([0.0, vy, -2.0e-3])
    out = drive(ph, vel, duration)
    f = out["force"][:, 2]
    return float(f[len(f) // 2:].mean())


#: The model's own mechanics, without the calibrated rig-wide factors: the block's values are
#: what the rig applies.
UNSCALED = RigConfig(toughness_scale=1.0, face_pressure_scale=1.0, friction_scale=1.0)


def test_sawing_lowers_the_vertical_force_at_equal_descent():
    cls = block_class(toughness=500.0, face_pressure=1000.0, height=0.04)
    pressing = _mean_push(make_physics(cls, UNSCALED), saw_amplitude=0.0)
    sawing = _mean_push(make_physics(cls, UNSCALED), saw_amplitude=0.01)
    assert pressing > 5.0
    assert sawing < 0.6 * pressing


def test_crack_only_grows_and_never_beyond_the_edge():
    cls = builtin_objects()["potato"]
    ph = make_physics(cls, seed=3)
    prev = ph.cut.crack_profile()
    lowest_edge = np.inf
    for k in range(60):
        vz = -4e-3 if (k // 15) % 2 == 0 else 3e-3  # down, up, down, up
        out = drive(ph, lambda t, vz=vz: np.array([0.0, 0.02 * np.sin(5 * t), vz]), 0.1)
        zc = ph.cut.crack_profile()
        assert np.all(zc <= prev + 1e-15)
        lowest_edge = min(lowest_edge, out["position"][:, 2].min() - ph.config.table_height)
        cut = zc < ph.cut.tables.top
        # The front never gets ahead of the edge (by more than the half step of travel at which
        # the contact force is evaluated).
        assert np.all(zc[cut] >= lowest_edge - 0.5 * 0.01 * ph.config.physics_dt - 1e-9)
        prev = zc


@pytest.mark.parametrize("name", ["bell_pepper", "red_pepper"])
def test_pepper_force_drops_in_the_cavity_and_rises_at_the_far_wall(name):
    """The cavity removes the fracture force: only the side walls' face friction is left.

    Checked on the pepper's own values with the first calibration's toughness factor (1/3) and no
    face pressure or friction factor: the joint calibration's rig-wide toughness (1/18 of the
    literature, fitted on carrot and potato) brings the wall's fracture force down to the cavity's
    friction (bell pepper top wall 0.74 N against 0.71 N in the cavity), a measured consequence
    reported in docs/calibration.md, not a property of the cavity model.
    """
    cls = builtin_objects()[name]
    config = RigConfig(toughness_scale=1.0 / 3.0, face_pressure_scale=1.0, friction_scale=1.0)
    ph = make_physics(cls, config=config)
    inst = ph.instance.object_class
    out = drive(ph, lambda t: np.array([0.0, 0.0, -3.0e-3]), duration=32.0, every=10)
    z = out["position"][:, 2] - config.table_height
    fz = out["force"][:, 2]
    h = inst.shape.height
    assert inst.layers[-1].hollow
    wall = (1.0 - inst.layers[-2].rho_inner) * 0.5 * h  # wall thickness at the centre (m)
    in_top_wall = (z < h) & (z > h - wall)
    in_cavity = (z < h - wall - 0.2 * h) & (z > wall + 0.2 * h)
    at_far_wall = (z < wall) & (z > 0.3 * wall)
    top_peak = fz[in_top_wall].max()
    cavity = fz[in_cavity].mean()
    far_peak = fz[at_far_wall].max()
    # In the cavity only the side walls' face friction is left: well under half the wall forces.
    assert top_peak > 2.0 * cavity
    assert far_peak > 2.0 * cavity


def test_hollow_layer_has_no_material_in_tables():
    cls = builtin_objects()["red_pepper"]
    inst = sample_instance(cls, np.random.default_rng(0), 0)
    t = build_tables(inst, RigConfig())
    centre = t.ny // 2
    column = t.cells[3, centre]  # material flag along Z through the centre
    # Material at the bottom and the top, a cavity in between.
    assert column[0] == 1.0 and column[-1] == 1.0
    assert column[len(column) // 2] == 0.0


def test_a_non_finite_knife_state_leaves_the_cut_alone():
    """A NaN knife height (a state gone non-finite) cuts nothing and reports a non-finite force,
    so the rig's health check ends the trial; the crack profile stays as it was."""
    ph = make_physics(block_class(face_pressure=2.0e4))
    drive(ph, lambda t: np.array([0.0, 0.0, DOWN_SLOW]), duration=4.0)  # embedded, cutting
    before = ph.cut.crack_profile()
    assert (before < ph.cut.tables.top).any()
    qpos = ph.data.qpos.copy()
    qpos[2] = np.nan
    c, t, xfrc = ph.cut, ph.cut.tables, np.zeros(6)
    cutting_step(t.cells, t.nodes, t.top, c.zc, c.params, c.state, qpos, ph.data.qvel.copy(),
                 ph.data.xipos[ph.knife_id].copy(), ph.edge_dz, xfrc, ph.model.dof_damping.copy())
    assert np.array_equal(ph.cut.crack_profile(), before)
    assert not np.isfinite(xfrc[1:]).all()
