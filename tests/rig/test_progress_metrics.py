"""What a trial reports beyond its rate: depth fraction, time to 90 % of the height, p95 |F_r|."""

from __future__ import annotations

import numpy as np

from cutlab.rig.runner import _progress_metrics


def _outcome(completed: bool, depth_mm: float, contact: float | None, cut_time: float | None = None):
    return {"completed": completed, "cut_depth_mm": depth_mm, "object_height_mm": 40.0,
            "contact_time_s": contact, "cut_time_s": cut_time}


def test_a_stuck_trial_has_its_depth_fraction_and_no_time_to_90():
    dt = 0.01
    t = np.arange(600) * dt
    depth = np.clip((t - 1.0) * 0.005, 0.0, 0.034)  # 5 mm/s from 1 s, stuck at 34 mm of 40
    f_ref = np.zeros((600, 3))
    f_ref[100:, 2] = -8.0  # pushing at the bound from contact on
    m = _progress_metrics(_outcome(False, 34.0, 1.0), depth, f_ref, dt)
    assert m["depth_fraction"] == 34.0 / 40.0 and m["time_to_90_s"] is None
    assert m["reference_force_p95_n"] == 8.0


def test_time_to_90_counts_from_first_contact():
    dt = 0.01
    t = np.arange(1300) * dt
    depth = np.clip((t - 2.0) * 0.004, 0.0, 0.040)  # 36 mm (90 %) at 2 + 9 s
    f_ref = np.zeros((1300, 3))
    f_ref[:, 1] = np.where(np.arange(1300) % 2, 3.0, -3.0)
    f_ref[:200, 1] = 50.0  # before contact: not what the controller asked of the material
    m = _progress_metrics(_outcome(True, 40.0, 2.0, 11.0), depth, f_ref, dt)
    assert m["depth_fraction"] == 1.0
    assert abs(m["time_to_90_s"] - 9.0) < dt + 1e-9
    assert m["reference_force_p95_n"] == 3.0
    # Through before the crack grid read 90 % (the trace ends early): the cut's own time.
    short = _progress_metrics(_outcome(True, 40.0, 2.0, 8.5), depth[:1000], f_ref[:1000], dt)
    assert short["time_to_90_s"] == 8.5
    none = _progress_metrics(_outcome(False, 0.0, None), np.zeros(10), np.ones((10, 3)), dt)
    assert none["time_to_90_s"] is None and abs(none["reference_force_p95_n"] - np.sqrt(3)) < 1e-12
