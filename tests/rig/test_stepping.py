"""The compiled loops (:mod:`cutlab.rig.stepping`) are the Python loops, bit for bit: the physics
steps, and a whole trial under the fixed-trajectory controller."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cutlab.rig import stepping
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import make_controller
from cutlab.rig.kernels import physics_steps
from cutlab.rig.objects import get_object, sample_instance
from cutlab.rig.physics import RigPhysics
from cutlab.rig.runner import run_trial
from cutlab.rig.stepping import fixed_trial


@pytest.mark.skipif(physics_steps is None, reason="MuJoCo's shared library was not found")
@pytest.mark.parametrize("name", ["cucumber", "bell_pepper"])
def test_the_compiled_loop_gives_the_python_loops_bits(name):
    config = RigConfig()
    instance = sample_instance(get_object(name), np.random.default_rng(3), 3)
    fused, python = RigPhysics(config, instance), RigPhysics(config, instance)
    for p in (fused, python):
        p.place_edge(np.array([0.0, 0.0, 0.02]))  # inside the object: the cutting model is busy
    for k in range(400):  # 4 s of sawing and pressing at 100 Hz control
        u = np.array([0.0, 0.08 * np.sin(k / 15.0), -0.01])
        fused.set_velocity_command(u)
        python.set_velocity_command(u)
        fused.step(config.substeps)
        python.step_python(config.substeps)
    assert python.cut.cut_depth() > 0.005  # it cut: the comparison covered the cutting model
    for a, b in [(fused.data.qpos, python.data.qpos), (fused.data.qvel, python.data.qvel),
                 (fused.cut.state, python.cut.state), (fused.cut.zc, python.cut.zc),
                 (fused.data.xfrc_applied, python.data.xfrc_applied), (fused.data.act, python.data.act)]:
        np.testing.assert_array_equal(a, b)
    assert fused.data.time == python.data.time


# Each case ends its own way (its outcome and whether it was ended early as stalled): cut through,
# the time limit with the force bound clipping, a stall ended early, a protective stop; and the time
# limit at another control rate.
TRIALS = [
    ("cake", 1, {"z_decrement": 0.02}, {"time_limit": 20.0}, ("cut_through", False)),
    ("zucchini", 2, {"force_bound": 2.0, "descent": "stepped", "z_decrement": 0.02}, {"time_limit": 8.0},
     ("time_limit", False)),
    ("carrot", 3, {"z_decrement": 0.02}, {"time_limit": 15.0, "stall_window": 1.0}, ("time_limit", True)),
    ("cheese", 4, {"z_decrement": 0.03}, {"time_limit": 8.0, "stop_force": 3.0}, ("protective_stop", False)),
    ("bell_pepper", 5, {"k_a": 0.008, "z_decrement": 0.03}, {"time_limit": 4.0, "control_rate": 50.0},
     ("time_limit", False)),
]


@pytest.mark.skipif(fixed_trial is None, reason="MuJoCo's shared library was not found")
@pytest.mark.parametrize(("name", "seed", "params", "rig", "ends"), TRIALS, ids=[t[0] for t in TRIALS])
def test_the_compiled_trial_gives_the_python_trials_log(tmp_path, monkeypatch, name, seed, params, rig, ends):
    """A fixed-controller trial run by the compiled loop writes the log, byte for byte, and the
    outcome that the Python loop of observe, act and apply gives."""
    config = RigConfig(**rig)

    def trial(path):
        return run_trial(get_object(name), make_controller("fixed", params), seed, config, log_path=path)

    compiled = trial(tmp_path / "compiled.mcap")
    monkeypatch.setattr(stepping, "fixed_trial", None)
    python = trial(tmp_path / "python.mcap")
    assert compiled.log_sha256 == python.log_sha256
    assert (tmp_path / "compiled.mcap").read_bytes() == (tmp_path / "python.mcap").read_bytes()
    assert dataclasses.replace(compiled.outcome, wall_time_s=None) == dataclasses.replace(python.outcome,
                                                                                         wall_time_s=None)
    assert compiled.outcome.peak_force_n > 0.5  # it touched: the comparison covered the cutting model
    # The cases together cover every way out of the loop.
    assert (compiled.outcome.outcome, compiled.outcome.stopped_early_s is not None) == ends
