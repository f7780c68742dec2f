"""The fixed-trajectory controller held to a force bound: the MPC's law with the reference clipped."""

from __future__ import annotations

import numpy as np

from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryConfig, FixedTrajectoryController
from cutlab.rig.objects import get_object
from cutlab.rig.runner import run_trial

# A stiff, fast-descending candidate like the tuned baselines that command 20-28 N.
STIFF = dict(k_a=0.001, kp_y=3.0, kp_z=3.0, z_decrement=0.02, stroke_duration=1.5)


def test_a_bounded_baseline_never_asks_for_more_than_its_bound_and_keeps_the_admittance_law():
    free = run_trial(get_object("potato"), FixedTrajectoryController(FixedTrajectoryConfig(**STIFF)), 1,
                     RigConfig(time_limit=8.0))
    bounded = run_trial(get_object("potato"), FixedTrajectoryController(FixedTrajectoryConfig(
        **STIFF, force_bound=8.0)), 1, RigConfig(time_limit=8.0))
    f_free, f_bound = free.record.reference_force, bounded.record.reference_force
    assert np.abs(f_free[:, 1:]).max() > 12.0  # unbounded, it asks for far more than 8 N
    assert np.abs(f_bound[:, 1:]).max() <= 8.0 + 1e-12
    # Where clipped, the command is the admittance law on the clipped reference: u = K_a (F_s - F_r).
    rec = bounded.record
    clipped = np.any(np.isclose(np.abs(f_bound[:, 1:]), 8.0), axis=1)
    assert clipped.sum() > 10
    np.testing.assert_allclose(rec.cmd_vel[clipped, 1:],
                               0.001 * (rec.force[clipped, 1:] - f_bound[clipped, 1:]), atol=1e-12)
    assert bounded.outcome.reference_force_p95_n <= 8.0 * np.sqrt(2) + 1e-9
