"""The reference-force collection policy: within its bounds, deterministic per seed, in the MPC's
action space (F_r held per block, applied through the admittance law), and collectable."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.errors import InputError
from cutlab.rig.config import RigConfig
from cutlab.rig.exploration import SHAPES, ReferenceForceConfig, ReferenceForceController, draw_segments
from cutlab.rig.interface import Observation, TaskContext
from cutlab.rig.objects import get_object
from cutlab.rig.runner import run_trial

CTX = TaskContext(table_height=0.0, saw_centre_y=0.0, object_top=0.04, control_dt=0.01)


def _drive(cfg: ReferenceForceConfig, steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Act on random in-contact observations; (F_r, u) per step after the takeover."""
    ctrl = ReferenceForceController(cfg)
    obs = Observation(0.0, np.zeros(3), np.array([0.0, 0.0, 1.0]), np.zeros(3))
    ctrl.reset(obs, CTX)
    f_r, u = [], []
    for k in range(steps):
        force = rng.normal(0.0, 6.0, 3)
        force[2] = abs(force[2]) + 1.0  # in contact from the first step
        a = ctrl.act(Observation(k * 0.01, rng.normal(0.0, 0.01, 3), force, np.zeros(3)))
        f_r.append(a.reference_force)
        u.append((a.cmd_vel, force))
    return np.array(f_r), u


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_sequence_stays_within_its_bounds_and_follows_the_seed(seed):
    cfg = ReferenceForceConfig(seed=seed, force_bound=6.0, z_range=(-1.0, 5.0))
    f_r, u = _drive(cfg, 3000, np.random.default_rng(seed))
    assert np.all(np.abs(f_r[:, 1]) <= 6.0 + 1e-12)
    assert np.all((f_r[:, 2] >= -6.0 - 1e-12) & (f_r[:, 2] <= 6.0 + 1e-12))
    assert np.all(f_r[:, 0] == 0.0)
    for (cmd, force), fr in zip(u, f_r, strict=True):  # the admittance law, as the MPC applies it
        np.testing.assert_allclose(cmd[1:], cfg.k_a * (force[1:] - fr[1:]), rtol=1e-12, atol=1e-15)
    again, _ = _drive(cfg, 3000, np.random.default_rng(99))  # other observations, same seed
    segs = draw_segments(cfg, np.random.default_rng([seed, 7]), 120.0, 0.1)
    paused = np.repeat([s.shape == "pause" for s in segs], [s.blocks for s in segs])[np.arange(3000) // 10]
    assert paused.any() and not paused.all()
    # In contact from the first step: outside pauses F_r follows the seed alone, not the sensor.
    np.testing.assert_array_equal(f_r[~paused], again[~paused])
    assert not np.array_equal(f_r[paused], again[paused])
    other, _ = _drive(ReferenceForceConfig(seed=seed + 10, force_bound=6.0, z_range=(-1.0, 5.0)), 3000,
                      np.random.default_rng(seed))
    assert not np.array_equal(f_r, other)


def test_segments_cover_every_shape_hold_per_block_and_saw_within_the_bound():
    cfg = ReferenceForceConfig(seed=4)
    segs = draw_segments(cfg, np.random.default_rng([4, 7]), 600.0, 0.1)
    assert {s.shape for s in segs} == set(SHAPES)
    assert sum(s.blocks for s in segs) * 0.1 >= 600.0
    for s in segs:
        assert 3 <= s.blocks <= 20  # 0.3-2 s of 0.1 s blocks
        forces = [s.force(i) for i in range(s.blocks)]
        if s.shape == "pause":
            assert all(f is None for f in forces)
            continue
        ys = np.array([f[0] for f in forces])
        assert np.all(np.abs(ys) <= cfg.force_bound + 1e-12)
        if s.shape == "saw":
            assert s.period >= 2 and set(np.round(np.abs(ys - s.end[0]), 12)) == {round(s.amplitude, 12)}
            assert len({f[1] for f in forces}) == 1  # Z held while sawing
        if s.shape == "ramp":
            assert forces[-1] == pytest.approx(s.end)


def test_bad_configurations_name_their_key():
    for kw, key in (({"z_range": (-9.0, 2.0)}, "z_range"), ({"segment_min": 3.0}, "segment_min"),
                    ({"weights": (1.0, 0.0)}, "weights"), ({"block_steps": 0}, "block_steps")):
        with pytest.raises(InputError, match=f"controller.{key}"):
            ReferenceForceController(ReferenceForceConfig(**kw))


def test_a_reference_trial_cuts_and_logs_its_policy():
    ctrl = ReferenceForceController(ReferenceForceConfig(seed=3))
    res = run_trial(get_object("zucchini"), ctrl, 0, RigConfig(time_limit=6.0))
    meta = res.record.metadata["controller"]
    assert meta["name"] == "reference" and meta["params"]["seed"] == 3
    assert res.outcome.cut_depth_mm > 2.0  # it reached the object and cut into it
    taken = ctrl.takeover
    assert taken is not None
    f = res.record.reference_force[taken:]
    assert np.all(np.abs(f[:, 1:]) <= 8.0 + 1e-12)
    changes = np.flatnonzero(np.any(np.diff(f, axis=0) != 0.0, axis=1)) + 1
    pauses = np.array([b is None for b in ctrl._blocks])
    # Outside pauses (F_r follows F_s there), F_r changes only at block boundaries.
    for i in changes:
        if not pauses[min(i // 10, len(pauses) - 1)]:
            assert i % 10 == 0
