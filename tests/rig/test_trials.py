"""Whole trials: determinism, the order of materials, and each built-in class's character."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryController
from cutlab.rig.mjcf import build_mjcf
from cutlab.rig.objects import BUILTIN_NAMES, builtin_objects
from cutlab.rig.runner import run_trial

OBJECTS = builtin_objects()


def _run(name: str, seed: int = 1, **config):
    return run_trial(OBJECTS[name], FixedTrajectoryController(), seed, RigConfig(**config))


def _arrays(rec):
    return [rec.t_ns, rec.position, rec.force, rec.torque, rec.reference_force, rec.cmd_vel,
            rec.desired_position, rec.sim["cut_depth"], rec.sim["cutting_force"]]


def test_same_seed_same_trajectory_bit_for_bit():
    a = _run("zucchini", seed=7, time_limit=12.0)
    b = _run("zucchini", seed=7, time_limit=12.0)
    for x, y in zip(_arrays(a.record), _arrays(b.record), strict=True):
        assert x.shape == y.shape and np.array_equal(x, y)
    assert a.record.metadata == b.record.metadata


def test_different_seeds_give_different_instances():
    a = _run("bell_pepper", seed=1, time_limit=6.0)
    b = _run("bell_pepper", seed=2, time_limit=6.0)
    ia = a.record.metadata["object_instance"]
    ib = b.record.metadata["object_instance"]
    assert ia["factors"] != ib["factors"] and ia["y_offset_m"] != ib["y_offset_m"]
    assert not np.array_equal(a.record.force, b.record.force)


def test_harder_materials_cut_slower():
    rate = {n: _run(n).outcome.cutting_rate_mm_s for n in ("cake", "cucumber", "potato")}
    assert rate["cake"] > rate["potato"]
    assert rate["cucumber"] > rate["potato"]


def test_carrot_is_not_cut_through_with_the_controller_that_cuts_cucumber():
    cucumber = _run("cucumber").outcome.to_dict()
    carrot = _run("carrot").outcome.to_dict()
    assert cucumber["completed"]
    assert not carrot["completed"]
    assert carrot["outcome"] in ("time_limit", "protective_stop")


@pytest.mark.xfail(strict=True, reason=(
    "joint calibration (issue 13, docs/calibration.md): the real carrot runs descend 12-33 mm, so "
    "the fit softened the task-design core (x0.39, toughness_scale 1/18); in 60 s the knife now "
    "reaches ~81 % of the height, past the core's lower edge at the centre (72.5 %); a core from "
    "the literature (<= 400-600 J/m^2) would stall neither a sawing push at 8 N nor one at the arm's "
    "20 N on this rig (docs/materials.md, issue 28 item 5)"))
def test_carrot_stalls_at_its_core():
    carrot = _run("carrot").outcome.to_dict()
    # The core spans 27.5-72.5 % of the height at the centre: a stall above 80 % is not the core's.
    assert carrot["cut_depth_mm"] < 0.8 * carrot["object_height_mm"]


def _pushes_on_carrot(core_factor: float) -> list[dict]:
    """Issue 28 item 5's pushes on carrot, seeds 0-2: at the MPC's force bound (8 N down, +-8 N
    sawing) and at the arm's force limit (20 N, +-20 N), the core's toughness x ``core_factor``;
    a stall window ends a stalled trial after 5 s without progress."""
    import dataclasses

    from cutlab.rig.push import PushConfig, PushController

    carrot = OBJECTS["carrot"]
    layers = tuple(dataclasses.replace(layer, toughness=layer.toughness * core_factor)
                   if layer.name == "core" else layer for layer in carrot.layers)
    obj = dataclasses.replace(carrot, layers=layers)
    rig = RigConfig(stall_window=5.0)
    assert rig.robot.force_limit == 20.0
    return [run_trial(obj, PushController(PushConfig(force_bound=f, saw_amplitude=f)), seed, rig)
            .outcome.to_dict() for f in (8.0, rig.robot.force_limit) for seed in (0, 1, 2)]


def _inside_the_core(out: dict) -> bool:
    """A stall inside the core: the core (rho < 0.45 of a circle) spans 27.5-72.5 % of the depth at
    the centre; the lower edge gets 10 % for the instance's size jitter."""
    depth = out["cut_depth_mm"] / out["object_height_mm"]
    return not out["completed"] and 0.9 * 0.275 < depth < 0.725


@pytest.mark.xfail(strict=True, reason=(
    "issue 28 item 5, measured (docs/materials.md, 'The carrot core'): both pushes cut the built-in "
    "carrot through on every seed (core 535 J/m^2 on the rig). A push at 8 N stalls in the core on "
    "all three seeds from 17.1 kJ/m^2 on the rig (x32), one at the arm's 20 N stops there from "
    "4.3 kJ/m^2 (x8): 7-43x the 400-600 J/m^2 of carrot tissue in the literature and the class file, "
    "before the rig's toughness_scale (1/18) takes a file value further down"))
def test_pushes_at_the_mpc_bound_and_the_arm_limit_stall_at_the_carrot_core():
    assert all(_inside_the_core(out) for out in _pushes_on_carrot(1.0))


def test_a_core_tough_enough_stops_both_pushes_inside_it_after_the_flesh():
    """The layered model puts the stall where the tough layer is: at x64 (34 kJ/m^2 on the rig) both
    pushes cut the skin and flesh and stop inside the core, none at its top or through it."""
    outs = _pushes_on_carrot(64.0)
    assert all(_inside_the_core(out) for out in outs), [
        (o["outcome"], round(o["cut_depth_mm"] / o["object_height_mm"], 3)) for o in outs]
    assert all(o["cut_depth_mm"] / o["object_height_mm"] > 0.3 for o in outs)  # past the flesh


@pytest.mark.parametrize("name", ["cake", "cucumber"])
def test_default_controller_cuts_cake_and_cucumber_through(name):
    out = _run(name, seed=3).outcome.to_dict()
    assert out["completed"] and out["outcome"] == "cut_through"
    assert out["protective_stops"] == 0


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_every_class_runs_a_short_trial_and_is_named_in_the_mjcf(name):
    res = _run(name, seed=0, time_limit=4.0)
    assert res.outcome.outcome != "numerical_fault"
    assert np.isfinite(res.record.force).all() and np.isfinite(res.record.position).all()
    assert '<mujoco model="cutlab_rig">' in res.mjcf
    for layer in OBJECTS[name].layers:
        if not layer.hollow:
            assert f'name="object_{layer.name}"' in res.mjcf


def test_every_model_element_is_named():
    import mujoco

    from cutlab.rig.objects import sample_instance

    for cls in OBJECTS.values():
        inst = sample_instance(cls, np.random.default_rng(0), 0)
        m = mujoco.MjModel.from_xml_string(build_mjcf(RigConfig(), inst))
        for objtype, count in ((mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
                               (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
                               (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu), (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor)):
            for i in range(1 if objtype == mujoco.mjtObj.mjOBJ_BODY else 0, count):
                assert mujoco.mj_id2name(m, objtype, i), f"{cls.name}: unnamed {objtype} {i}"


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_halving_the_timestep_changes_cut_time_and_peak_force_by_under_5_percent(name):
    """Means over three seeds: single stick-slip events shift with the step, the physics must not."""
    seeds = (1, 2, 3)
    a = [_run(name, seed=s).outcome.to_dict() for s in seeds]
    b = [_run(name, seed=s, physics_rate=2000.0).outcome.to_dict() for s in seeds]
    assert [o["outcome"] for o in a] == [o["outcome"] for o in b]
    key = "cut_time_s" if all(o["completed"] for o in a) else "cut_depth_mm"
    for k in (key, "peak_force_n"):
        mean_a = np.mean([o[k] for o in a])
        mean_b = np.mean([o[k] for o in b])
        assert mean_b == pytest.approx(mean_a, rel=0.05), k


def test_a_stalled_trial_ends_early_with_the_outcome_and_rate_of_the_full_trial():
    """A carrot the default controller cannot cut: with a 5 s stall window the trial stops once
    the cut has advanced < 0.2 mm in 5 s, and reports what the full 60 s trial reports. The creep
    it skips is what a stalled cut keeps doing: less than the threshold per window, so at most
    stall_progress per window of the time that was left."""
    full = _run("carrot").outcome.to_dict()
    early = _run("carrot", stall_window=5.0).outcome.to_dict()
    assert full["stopped_early_s"] is None and early["stopped_early_s"] is not None
    assert early["sim_time_s"] < 0.8 * full["sim_time_s"]
    assert early["outcome"] == full["outcome"] == "time_limit" and not early["completed"]
    cfg = RigConfig()
    windows_left = np.ceil((cfg.time_limit - early["stopped_early_s"]) / 5.0)
    assert 0.0 <= full["cut_depth_mm"] - early["cut_depth_mm"] < 1e3 * cfg.stall_progress * windows_left
    assert early["cutting_rate_mm_s"] == pytest.approx(full["cutting_rate_mm_s"], rel=0.02)


def test_a_trial_that_keeps_cutting_is_not_stopped():
    a = _run("zucchini", stall_window=5.0).outcome.to_dict()
    b = _run("zucchini").outcome.to_dict()
    assert a["stopped_early_s"] is None and a["outcome"] == "cut_through"
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b
