"""The deployment API: driven from a rig trial's recorded observations it gives the commands the
rig's own MPC gave, reports each step's latency, and keeps real-time pace (issue 17)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from cutlab.errors import InputError
from cutlab.logs.trial_mcap import read_log
from cutlab.mpc.controller import MpcConfig, MpcController
from cutlab.mpc.deploy import Deployment, drive
from cutlab.rig.config import RigConfig
from cutlab.rig.objects import get_object
from cutlab.rig.runner import run_trial
from tests.mpc.helpers import tiny_meta, tiny_net

CFG = MpcConfig(samples=32, horizon_blocks=2, seed=0)


class _Recording(MpcController):
    """The rig's MPC, remembering the task context the rig gave it."""

    def reset(self, obs, context):
        self.seen_context = context
        super().reset(obs, context)


@pytest.fixture(scope="module")
def rig_trial(tmp_path_factory):
    ctrl = _Recording(tiny_net(), tiny_meta(), CFG)
    path = tmp_path_factory.mktemp("trial") / "t.mcap"
    run_trial(get_object("zucchini"), ctrl, seed=7, config=RigConfig(time_limit=6.0), log_path=path)
    assert ctrl.takeover_index is not None and len(ctrl.steps) > 5
    return read_log(path), ctrl


def test_commands_from_a_recorded_stream_equal_the_rigs_own(rig_trial):
    log, rig_ctrl = rig_trial
    mpc = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context)
    commands = drive(mpc, log)
    assert len(commands) == len(log.series["wrench"])
    f_r = np.array([c.reference_force for c in commands])
    u = np.array([c.cmd_vel for c in commands])
    # Equal but for the last bits of the clock: the rig's time is k * dt, a deployment's is its
    # caller's stamps (k * 10^7 ns) / 1e9, which the start-up trajectory reads.
    np.testing.assert_allclose(f_r, log.series["reference_force"].values, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u, log.series["cmd_vel"].values[:, :3], rtol=0, atol=1e-12)
    mpc_rows = [i for i, c in enumerate(commands) if c.mpc]
    # The plans read only positions and forces: exact.
    np.testing.assert_array_equal(f_r[mpc_rows], log.series["reference_force"].values[mpc_rows])
    # The same plans at the same times; every command and plan says what it cost.
    assert [s.t for s in mpc.steps] == pytest.approx([s.t for s in rig_ctrl.steps], abs=1e-9)
    assert sum(c.planned for c in commands) == len(mpc.steps)
    assert all(c.latency_s > 0 for c in commands) and all(s.latency_s > 0 for s in mpc.steps)
    first_mpc = next(i for i, c in enumerate(commands) if c.mpc)
    assert first_mpc == rig_ctrl.takeover_index + rig_ctrl.m - 1


@pytest.mark.parametrize("spin", [False, True], ids=["sleep", "spin"])
def test_a_stream_at_real_time_pace_keeps_the_logs_clock(rig_trial, spin):
    log, rig_ctrl = rig_trial
    short = type(log)(series={r: type(s)(s.t_ns[:150], s.values[:150]) for r, s in log.series.items()
                              if r in ("ee_pose", "wrench")}, metadata=log.metadata)
    mpc = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context)
    t0 = time.perf_counter()
    commands = drive(mpc, short, pace=1.0, spin=spin)
    wall = time.perf_counter() - t0
    span = (short.series["wrench"].t_ns[-1] - short.series["wrench"].t_ns[0]) * 1e-9
    assert len(commands) == 150 and wall >= 0.95 * span  # never ahead of the log's clock
    assert wall < span + 1.0  # and keeping up with it


def test_bad_use_is_an_input_error(rig_trial):
    _, rig_ctrl = rig_trial
    mpc = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context)
    with pytest.raises(InputError, match="needs a wrench and a pose"):
        mpc.command(0)
    mpc.wrench(0, [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="not finite"):
        mpc.pose(0, [0.0, np.nan, 0.1])
    mpc.pose(0, [0.0, 0.0, 0.1])
    mpc.command(10)
    with pytest.raises(InputError, match="not after the previous"):
        mpc.command(10)


def test_a_deployment_pins_one_torch_thread_and_warms_up(rig_trial):
    """Real-time safe by default (issue 29 item 8): one thread for the process, two throwaway plans
    before the first command; ``threads=0`` leaves torch's default alone."""
    import torch

    _, rig_ctrl = rig_trial
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        mpc = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context)
        assert mpc.threads == 1 and torch.get_num_threads() == 1
        assert len(mpc.warm_up_s) == 2 and all(s > 0 for s in mpc.warm_up_s) and mpc.steps == []
        torch.set_num_threads(2)
        loose = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context, threads=0,
                           warm_up=False)
        assert loose.threads == 2 and loose.warm_up_s == []
    finally:
        torch.set_num_threads(before)


def test_the_warm_up_changes_no_command(rig_trial):
    log, rig_ctrl = rig_trial
    runs = []
    for warm in (False, True):
        mpc = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context, warm_up=warm)
        runs.append(np.array([c.reference_force for c in drive(mpc, log)]))
    assert np.array_equal(runs[0], runs[1])


def test_the_latency_watch_warns_once_past_the_budget(rig_trial, monkeypatch):
    from cutlab.mpc.realtime import MIN_PLANS, RealtimeWarning, over_budget

    log, rig_ctrl = rig_trial
    quiet = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context)
    drive(quiet, log)  # a tiny network plans in ~1 ms of its 100 ms
    assert len(quiet.steps) >= MIN_PLANS and quiet.warning is None
    assert quiet.plan_period_s == pytest.approx(0.1)
    monkeypatch.setattr(Deployment, "plan_period_s", property(lambda self: 1e-9))
    tight = Deployment(MpcController(tiny_net(), tiny_meta(), CFG), rig_ctrl.seen_context)
    with pytest.warns(RealtimeWarning, match=r"p99 .* exceeds the 0 ms between plans") as caught:
        drive(tight, log)
    assert len(caught) == 1 and tight.warning is not None
    # The rule itself, in closed form: p99 of 20 plans against the period.
    assert over_budget([0.01] * 19, 0.1) is None  # too few plans to judge
    assert over_budget([0.01] * 20, 0.1) is None
    assert "p99 200.0 ms" in over_budget([0.2] * 20, 0.1)
