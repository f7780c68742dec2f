"""The gymnasium environment: gymnasium's own checker, the same trial as the rig's runner when the
rig's controller drives it, vectorised stepping, and the episode as a canonical log (issue 18)."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from cutlab.envs import ENV_ID, CuttingEnv  # noqa: E402  (after the skip: gymnasium is an extra)
from cutlab.logs.trial_mcap import read_log  # noqa: E402
from cutlab.rig.config import RigConfig  # noqa: E402
from cutlab.rig.controllers import FixedTrajectoryController  # noqa: E402
from cutlab.rig.objects import get_object  # noqa: E402
from cutlab.rig.runner import run_trial  # noqa: E402

SHORT = RigConfig(time_limit=3.0)


def test_gymnasiums_checker_passes():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make(ENV_ID, rig=SHORT).unwrapped, skip_render_check=True)


def test_the_rigs_controller_through_the_env_gives_the_rigs_trial():
    """Same seed, same controller: the env's episode is the runner's trial, sample for sample."""
    rig = RigConfig(time_limit=8.0)
    ref = run_trial(get_object("carrot"), FixedTrajectoryController(), 5, rig)
    env = CuttingEnv("carrot", rig=rig, action="velocity", max_velocity=1.0)
    obs, info = env.reset(seed=5)
    ctrl = FixedTrajectoryController()
    ctrl.reset(env.session.observe(), info["context"])
    positions, done, steps = [obs[:3]], False, 0
    while not done:
        action = ctrl.act(env.session.observe())
        obs, _, terminated, truncated, info = env.step(action.cmd_vel)
        done = terminated or truncated
        steps += 1
        positions.append(obs[:3])
    result = info["result"]
    assert steps == len(ref.record)
    np.testing.assert_array_equal(result.record.position, ref.record.position)
    np.testing.assert_array_equal(result.record.force, ref.record.force)
    np.testing.assert_array_equal(result.record.sim["cut_depth"], ref.record.sim["cut_depth"])
    # Every outcome metric but the commanded-force one (a velocity action carries no F_r) and the wall time.
    skip = {"wall_time_s", "reference_force_p95_n"}
    assert {k: v for k, v in info["outcome"].items() if k not in skip} == \
           {k: v for k, v in ref.outcome.to_dict().items() if k not in skip}
    assert truncated == (ref.outcome.outcome == "time_limit")


def test_reference_force_actions_follow_the_admittance_law_and_reward_descent(tmp_path):
    env = CuttingEnv("cucumber", rig=SHORT, log_dir=tmp_path)
    obs, _ = env.reset(seed=1)
    total, info, done = 0.0, {}, False
    while not done:
        force = obs[3:]
        obs2, reward, terminated, truncated, info = env.step(np.array([0.0, 6.0]))
        done = terminated or truncated
        if not done:
            u = env.session.u_log[env.session.steps - 1]
            np.testing.assert_allclose(u[1:], env.k_a * (force[1:] - [0.0, 6.0]))
        total += reward
        obs = obs2
    depth_mm = 1e3 * info["cut_depth_m"]
    bonus = env.cut_bonus if info["outcome"]["completed"] else 0.0
    assert total <= depth_mm + bonus + 1e-9 and depth_mm > 0  # pressing 6 N down cuts
    log = read_log(info["log"])
    assert log.metadata["controller"]["name"] == "gym" and log.metadata["seed"] == 1
    assert np.allclose(log.series["reference_force"].values[:-1, 2], 6.0)


def test_an_async_vector_env_of_two_steps():
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make(ENV_ID, rig=SHORT) for _ in range(2)])
    try:
        obs, _ = envs.reset(seed=[3, 4])
        assert obs.shape == (2, 6)
        for _ in range(5):
            obs, rewards, _, _, _ = envs.step(np.tile([0.0, 4.0], (2, 1)))
        assert obs.shape == (2, 6) and rewards.shape == (2,) and not np.array_equal(obs[0], obs[1])
    finally:
        envs.close()
