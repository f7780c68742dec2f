"""The MPC controller: batched prediction, the ±8 N bound, the NaN fallback, latency and the rig."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cutlab.logs.trial_mcap import read_trial
from cutlab.mpc import controller as mpc_controller
from cutlab.mpc.controller import MpcConfig, MpcController
from cutlab.mpc.predictor import BlockPredictor, _expand
from cutlab.rig.config import RigConfig
from cutlab.rig.interface import Observation, TaskContext
from cutlab.rig.objects import get_object
from cutlab.rig.runner import run_trial
from tests.mpc.helpers import tiny_meta, tiny_net

CTX = TaskContext(table_height=0.0, saw_centre_y=0.0, object_top=0.03, control_dt=0.01)


def _drive(ctrl: MpcController, steps: int, force=(0.0, 1.0, 3.0)) -> list:
    """Feed synthetic observations: in contact from the start, descending 1 mm/s."""
    actions = []
    for k in range(steps):
        obs = Observation(t=k * 0.01, position=np.array([0.0, 0.0, 0.03 - 1e-5 * k]),
                          force=np.asarray(force, dtype=float), torque=np.zeros(3))
        if k == 0:
            ctrl.reset(obs, CTX)
        actions.append(ctrl.act(obs))
    return actions


VARIANTS = [
    {},  # the paper's wiring (the fused fast path)
    {"rnn_cell": "lstm"}, {"rnn_cell": "gru"}, {"use_latent": False}, {"state_branch_from": "latent"},
    {"use_rnn": False}, {"use_input": False}, {"rnn_layers": 1},
]


@pytest.mark.parametrize("held_inputs", [False, True])
@pytest.mark.parametrize("variant", VARIANTS,
                         ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) or "paper")
def test_batched_rollout_matches_the_network_rollout(variant, held_inputs):
    from cutlab.model.network import DynamicsConfig, DynamicsNet

    torch.manual_seed(0)
    net = DynamicsNet(DynamicsConfig(block_size=10, encoder_hidden=8, rnn_units=6, state_branch=6,
                                     input_branch=6, **variant)).eval()
    pred = BlockPredictor(net, tiny_meta(m=10))
    gen = torch.Generator().manual_seed(1)
    past = torch.randn(2, 10, 6, generator=gen)
    for block in past:  # carried recurrent state
        pred.advance(block)
    x0 = torch.randn(10, 6, generator=gen)
    held = torch.randn(10, 3, generator=gen)
    v = torch.randn(7, 1 if held_inputs else 4, 10, 3, generator=gen).expand(7, 4, 10, 3)
    anchor = torch.tensor([0.01, -0.02, 0.03])
    got = pred.rollout(x0, v, held, anchor)

    @torch.no_grad()
    def expected() -> torch.Tensor:
        h = None
        if net.rnn is not None:  # the state after both past blocks
            seq = net.encode(past) if net.config.use_latent else past.flatten(-2)
            _, h = net.rnn(seq.unsqueeze(0), None)
        ref, _ = net.rollout(x0.expand(7, 10, 6), v.contiguous(), held.expand(7, 4, 10, 3), _expand(h, 7))
        rel = ref * 1e-3  # tiny_meta: positions have std 1 mm and mean 0
        offsets = torch.cumsum(rel[:, :, -1:], dim=1) - rel[:, :, -1:]
        return anchor + offsets + rel

    torch.testing.assert_close(got, expected(), atol=1e-6, rtol=1e-5)
    # Weights changed in place after the predictor was made (a reload) are the ones it uses.
    with torch.no_grad():
        for w in net.parameters():
            w.mul_(0.9)
    pred.reset()
    for block in past:
        pred.advance(block)
    torch.testing.assert_close(pred.rollout(x0, v, held, anchor), expected(), atol=1e-6, rtol=1e-5)
    with torch.no_grad():
        for w in net.parameters():
            w.div_(0.9)
    pred.reset()  # block 0's cache holds for one MPC step, not across a weight change
    for block in past:
        pred.advance(block)
    # Advancing over x0 after the rollouts (which computed block 0 once) gives the RNN state after
    # all three measured blocks.
    pred.rollout(x0, v, held, anchor)
    pred.advance(x0)
    if net.rnn is not None:
        with torch.no_grad():
            blocks = torch.cat([past, x0[None]])
            _, h3 = net.rnn((net.encode(blocks) if net.config.use_latent else blocks.flatten(-2))[None], None)
        for a, b in zip(h3 if isinstance(h3, tuple) else (h3,),
                        pred.hidden if isinstance(pred.hidden, tuple) else (pred.hidden,), strict=True):
            torch.testing.assert_close(b, a, atol=1e-6, rtol=1e-5)


def test_takeover_after_contact_and_one_block_then_bounded_forces():
    cfg = MpcConfig(samples=64, horizon_blocks=3, seed=3)
    ctrl = MpcController(tiny_net(), tiny_meta(), cfg)
    acts = _drive(ctrl, 60)
    # In contact from sample 0: the startup controller acts for samples 0..8, the MPC from 9 on.
    assert ctrl.takeover_index == 0
    assert [round(s.t, 2) for s in ctrl.steps] == [0.09, 0.19, 0.29, 0.39, 0.49, 0.59]
    for a in acts[9:]:
        assert np.all(np.abs(a.reference_force[1:]) <= 8.0)
        assert a.reference_force[0] == 0.0
    # The admittance law: u = K_a (F_s - F_r) on Y and Z.
    a = acts[30]
    np.testing.assert_allclose(a.cmd_vel[1:], cfg.k_a * (np.array([1.0, 3.0]) - a.reference_force[1:]))
    assert all(s.predicted.shape == (30, 3) and np.isfinite(s.predicted).all() for s in ctrl.steps)


@pytest.mark.parametrize("optimizer", ["shooting", "cem", "mppi"])
def test_never_beyond_the_bound_even_when_the_cost_wants_more(optimizer):
    # A huge cut weight and no effort weight: every plan pushes as hard as it may.
    cfg = MpcConfig(optimizer=optimizer, samples=64, horizon_blocks=2,
                    weights=mpc_controller.CostWeights(c_cut=1e6, c_terminal=1e6, c_saw=0.0, c_v=0.0))
    ctrl = MpcController(tiny_net(seed=5), tiny_meta(pos_std=0.05), cfg)
    acts = _drive(ctrl, 80, force=(0.0, 30.0, -40.0))  # measured forces far outside the bound
    refs = np.array([a.reference_force for a in acts[9:]])
    assert np.abs(refs[:, 1:]).max() <= 8.0


def test_nan_from_the_model_falls_back_to_holding_still():
    net = tiny_net()
    with torch.no_grad():
        net.out.bias[0] = float("nan")
    ctrl = MpcController(net, tiny_meta(), MpcConfig(samples=32, horizon_blocks=2))
    acts = _drive(ctrl, 40, force=(0.0, 2.0, 12.0))
    assert ctrl.steps and all(s.fallback for s in ctrl.steps)
    for a in acts:
        assert np.all(np.isfinite(a.cmd_vel)) and np.all(np.isfinite(a.reference_force))
    # F_r = clip(F_s): the admittance law commands no motion on Y, and Z presses at most 8 N.
    np.testing.assert_allclose(acts[-1].reference_force, [0.0, 2.0, 8.0])
    np.testing.assert_allclose(acts[-1].cmd_vel[1:], [0.0, ctrl.config.k_a * 4.0])
    aux = ctrl.aux_series()
    assert aux["mpc_fallback"].values[:, 0].tolist() == [1.0] * len(ctrl.steps)
    assert all(math.isnan(v) for v in aux["mpc_cost"].values[:, 0])


def test_latency_applied_as_a_delay(monkeypatch):
    clock = {"t": 0.0}

    def fake_perf_counter() -> float:  # every call advances 12.5 ms: a plan takes 12.5 ms
        clock["t"] += 0.0125
        return clock["t"]

    monkeypatch.setattr(mpc_controller.time, "perf_counter", fake_perf_counter)
    cfg = MpcConfig(samples=16, horizon_blocks=2, apply_latency=True, seed=1)
    ctrl = MpcController(tiny_net(), tiny_meta(), cfg)
    acts = _drive(ctrl, 30)
    plan = ctrl.steps[0]
    assert plan.latency_s == pytest.approx(0.0125)
    k_plan = round(plan.t / 0.01)
    # Planned at step 9: the hold reference at steps 9 and 10, the plan from step 11 (t >= 0.1025).
    hold = np.array([0.0, 1.0, 3.0])
    np.testing.assert_allclose(acts[k_plan].reference_force, hold)
    np.testing.assert_allclose(acts[k_plan + 1].reference_force, hold)
    np.testing.assert_allclose(acts[k_plan + 2].reference_force, plan.reference)
    # Without the option the plan acts at once.
    ctrl2 = MpcController(tiny_net(), tiny_meta(), MpcConfig(samples=16, horizon_blocks=2, seed=1))
    acts2 = _drive(ctrl2, 30)
    np.testing.assert_allclose(acts2[k_plan].reference_force, ctrl2.steps[0].reference)


def test_rate_mismatch_is_an_input_error():
    from cutlab.errors import InputError

    meta = tiny_meta(rate_hz=50.0)
    with pytest.raises(InputError, match="50 Hz"):
        _drive(MpcController(tiny_net(), meta, MpcConfig(samples=8)), 2)


def test_mpc_trial_on_the_rig_logs_its_steps(tmp_path):
    cfg = MpcConfig(samples=32, horizon_blocks=2, seed=0)
    ctrl = MpcController(tiny_net(), tiny_meta(), cfg)
    rig = RigConfig(time_limit=8.0)
    res = run_trial(get_object("zucchini"), ctrl, seed=7, config=rig, log_path=tmp_path / "t.mcap")
    assert ctrl.takeover_index is not None and len(ctrl.steps) > 5
    record, _ = read_trial(tmp_path / "t.mcap")
    lat = record.aux["mpc_latency_s"]
    assert len(lat) == len(ctrl.steps) and np.all(lat.values > 0)
    # Every logged reference force after the takeover is within the bound.
    after = record.reference_force[ctrl.takeover_index + ctrl.m - 1:]
    assert np.abs(after[:, 1:]).max() <= 8.0
    assert res.record.metadata["controller"]["name"] == "mpc"


def test_a_position_constant_in_the_data_is_predicted_as_that_constant():
    # On the rig X is held exactly: rel_x is 0 in every training block and its std is 1 by
    # convention. A prediction on it must not be read in metres.
    meta = tiny_meta(m=10, channels={"pos_x": {"min": 0.0, "max": 0.0, "std": 1.0},
                                     "pos_y": {"min": -0.01, "max": 0.01}})
    pred = BlockPredictor(tiny_net(), meta)
    v = torch.randn(5, 3, 10, 3, generator=torch.Generator().manual_seed(0))
    anchor = torch.tensor([0.02, 0.0, 0.03])
    pos = pred.rollout(torch.zeros(10, 6), v, torch.zeros(10, 3), anchor)
    assert torch.all(pos[..., 0] == 0.02)
    assert pos[..., 1].std() > 0  # the varying channels are still predicted


def _drive_stuck(ctrl: MpcController, steps: int) -> list:
    """A scripted stall: in contact, pressed (F_s,z = 3 N), the edge never moves."""
    actions = []
    for k in range(steps):
        obs = Observation(t=k * 0.01, position=np.array([0.0, 0.0, 0.02]),
                          force=np.array([0.0, 0.5, 3.0]), torque=np.zeros(3))
        if k == 0:
            ctrl.reset(obs, CTX)
        actions.append(ctrl.act(obs))
    return actions


def test_a_scripted_stall_triggers_the_escape_and_only_with_it_on():
    base = dict(samples=16, stall_window=1.0, escape_duration=0.8, escape_period=0.4)
    on = MpcController(tiny_net(m=10), tiny_meta(m=10), MpcConfig(**base))  # the default
    off = MpcController(tiny_net(m=10), tiny_meta(m=10), MpcConfig(stall_escape=False, **base))
    a_on, a_off = _drive_stuck(on, 300), _drive_stuck(off, 300)
    first = next(i for i, s in enumerate(on.steps) if s.stall)
    assert on.steps[first].t >= 1.0 - 1e-9  # not before a window of no progress
    escaping = [s for s in on.steps if s.escape]
    assert escaping and escaping[0].t == on.steps[first].t
    # ±bound on Y, switching every half period (0.2 s: two plans of 0.1 s), for escape_duration.
    ys = [s.reference[1] for s in escaping[:8]]
    assert ys == [8.0, 8.0, -8.0, -8.0, 8.0, 8.0, -8.0, -8.0]
    assert all(abs(a.reference_force[1]) <= 8.0 for a in a_on)
    assert any(s.stall for s in off.steps) and not any(s.escape for s in off.steps)
    assert len(a_off) == len(a_on)


def test_sawing_candidates_are_square_waves_within_the_bound():
    from cutlab.mpc.optimizers import Shooting, sawing_candidates

    u = sawing_candidates(500, 5, 8.0, torch.Generator().manual_seed(0))
    assert u.shape == (500, 5, 2) and float(u.abs().max()) <= 8.0
    y = u[:, :, 0]
    assert torch.all(y.abs() == y[:, :1].abs())  # one amplitude per candidate, sign flips only
    assert torch.all(u[:, :, 1] == u[:, :1, 1])  # Z held
    assert bool((torch.sign(y[:, 1:]) != torch.sign(y[:, :-1])).any(dim=1).all())  # each turns within H_b
    seen = []
    opt = Shooting(100, 5, 8.0, torch.Generator().manual_seed(0), saw_fraction=0.3)
    opt.solve(lambda cand: (seen.append(cand), torch.zeros(len(cand)))[1])
    constant = (seen[0] == seen[0][:, :1]).all(dim=(1, 2))
    assert int(constant.sum()) == 70 and len(seen[0]) == 100  # the same budget K


def test_a_soft_contact_is_taken_over_at_the_touch():
    """Pressing less than contact_force (a soft class): a block whose mean force exceeds touch_force is
    contact (the first full block, k = 9), and the MPC takes over a block later; below touch_force it never
    does. The nominal geometry plays no part."""
    soft = (0.0, 0.1, 0.2)  # |F| 0.22 N: below contact_force, above touch_force
    touched = MpcController(tiny_net(m=10), tiny_meta(m=10), MpcConfig(samples=8))
    air = MpcController(tiny_net(m=10), tiny_meta(m=10), MpcConfig(samples=8))
    _drive(touched, 60, force=soft)
    _drive(air, 60, force=(0.0, 0.03, 0.04))  # 0.05 N, the sensor's noise level
    assert air.takeover_index is None and not air.steps
    # Contact at k = 9, then a full block measured since: the MPC plans from k = 18 on.
    assert touched.startup.contact_index == 9 and touched.takeover_index == 9 and touched.control_index == 18
    assert touched.steps
    with pytest.raises(Exception, match="takeover_depth"):
        MpcConfig.from_dict({"takeover_depth": 0.002})


def test_an_mpc_trial_log_shows_its_plans_and_the_knife_frame_to_ros_readers(tmp_path):
    """(issue 17, defect 5) The trial MCAP carries the chosen plan at every MPC step as a
    nav_msgs/Path on /cutlab/plan and the knife frame as /tf, which mcap + mcap_ros2 decode; the
    plans read back as they were planned."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from cutlab.logs import topics
    from cutlab.logs.trial_mcap import read_log

    ctrl = MpcController(tiny_net(), tiny_meta(), MpcConfig(samples=32, horizon_blocks=2, seed=0))
    path = tmp_path / "t.mcap"
    res = run_trial(get_object("zucchini"), ctrl, seed=7, config=RigConfig(time_limit=4.0), log_path=path)
    plans = ctrl.plans()
    assert plans is not None and len(plans.t_ns) == len(ctrl.steps) > 3
    got: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages(topics=[topics.PLAN, topics.TF]):
            got.setdefault(channel.topic, []).append((schema.name, message.log_time, msg))
    path_msgs = got[topics.PLAN]
    assert {s for s, _, _ in path_msgs} == {"nav_msgs/msg/Path"} and len(path_msgs) == len(ctrl.steps)
    for (_, t, msg), step in zip(path_msgs, ctrl.steps, strict=True):
        assert t == round(step.t * 1e9) and msg.header.frame_id == "world"
        xyz = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses])
        np.testing.assert_array_equal(xyz, step.predicted)
        first = msg.poses[0].header.stamp
        assert first.sec * 10**9 + first.nanosec == t + 10_000_000  # one control step ahead
    tf_msgs = got[topics.TF]
    assert len(tf_msgs) == len(res.record)
    _, t, msg = tf_msgs[-1]
    (tr,) = msg.transforms
    assert (tr.header.frame_id, tr.child_frame_id) == ("world", "knife_edge")
    np.testing.assert_array_equal([tr.transform.translation.x, tr.transform.translation.y,
                                   tr.transform.translation.z], res.record.position[-1])
    # The object's frame, once, on /tf_static: its centre on the table at its Y offset.
    with open(path, "rb") as f:
        (static,) = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                     .iter_decoded_messages(topics=["/tf_static"])]
    (obj,) = static.transforms
    inst = res.record.metadata["object_instance"]
    height = inst["instance"]["shape"]["height"]
    assert (obj.header.frame_id, obj.child_frame_id) == ("world", "object")
    assert (obj.transform.translation.y, obj.transform.translation.z) == pytest.approx(
        (inst["y_offset_m"], res.record.metadata["rig"]["table_height"] + height / 2))
    # The per-step flags are std_msgs/msg/Bool for ROS tools, and read back as 0.0/1.0.
    with open(path, "rb") as f:
        flags = [(s.name, m.data) for s, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                 .iter_decoded_messages(topics=["/cutlab/aux/mpc_fallback"])]
    assert {n for n, _ in flags} == {"std_msgs/msg/Bool"}
    assert [d for _, d in flags] == [s.fallback for s in ctrl.steps]
    assert np.array_equal(read_log(path).aux["mpc_stall"].values[:, 0], [float(s.stall) for s in ctrl.steps])
    back = read_log(path).plans
    assert back.step_ns == 10_000_000 and np.array_equal(back.t_ns, plans.t_ns)
    np.testing.assert_array_equal(back.positions, plans.positions)
    assert read_log(path).metadata["clock"].startswith("simulated")
