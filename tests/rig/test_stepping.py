"""The compiled physics loop (:mod:`cutlab.rig.stepping`) is the Python loop, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.rig.config import RigConfig
from cutlab.rig.objects import get_object, sample_instance
from cutlab.rig.physics import RigPhysics
from cutlab.rig.stepping import physics_steps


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
