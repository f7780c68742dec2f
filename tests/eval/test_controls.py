"""The MPC's controls: model-free predictors, the push, the bounded baseline; takeover at contact;
tuning only on training classes; evaluation seeds in the protocol; claims over the counted trials."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pandas as pd
import pytest

from cutlab.config import ConfigError, canonical_json, digest, to_table
from cutlab.eval.claims import claim_table
from cutlab.eval.jobs import TrialJob, run_job
from cutlab.eval.protocol import CampaignConfig, campaign_id, protocol
from cutlab.eval.specs import ControllerSpec
from cutlab.eval.tuning import TuningConfig
from cutlab.model.runs import RunDoc
from cutlab.mpc.control_predictors import ModelFreePredictor
from cutlab.mpc.controller import MpcConfig, MpcController
from cutlab.mpc.cost import CostWeights
from cutlab.parallel import Backend
from cutlab.paths import Home
from cutlab.rig import runner
from cutlab.rig.config import RigConfig
from cutlab.rig.objects import get_object, sample_instance
from cutlab.rig.push import PushConfig
from cutlab.rig.runner import run_trial
from cutlab.workflows.campaign import run_campaign
from tests.eval.campaign_helpers import tiny_run
from tests.mpc.helpers import tiny_meta, tiny_net

RIG = RigConfig(time_limit=6.0)


def test_model_free_predictors_are_their_closed_forms():
    import torch

    pred = ModelFreePredictor("constant_velocity", tiny_meta(m=4))
    rel = np.array([[0.0, 0.001, -0.001], [0.0, 0.002, -0.002], [0.0, 0.003, -0.003], [0.0, 0.004, -0.004]])
    pred.start(pred.measured_block(rel, np.zeros((4, 3))), np.zeros(3), np.array([0.1, 0.2, 0.3]))
    pos = pred.predict(torch.zeros(5, 3, 2), 3)
    assert pos.shape == (5, 3, 4, 3)
    # Block b repeats the last block's displacement: p[b, j] = anchor + b rel[-1] + rel[j].
    expect = np.array([0.1, 0.2, 0.3]) + np.arange(3)[:, None, None] * rel[-1] + rel[None]
    np.testing.assert_allclose(pos[0].numpy(), expect, atol=1e-7)
    zero = ModelFreePredictor("zero_motion", tiny_meta(m=4))
    zero.start(zero.measured_block(rel, np.zeros((4, 3))), np.zeros(3), np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(zero.predict(torch.zeros(2, 3, 2), 3).numpy(), 0.1 * 0 + np.broadcast_to(
        [0.1, 0.2, 0.3], (2, 3, 4, 3)), atol=1e-7)


def _trial(spec: ControllerSpec, seed: int = 10_000, obj: str = "zucchini"):
    return run_job(TrialJob(obj, seed, spec, None, RIG))


def test_controls_are_deterministic_per_seed(tmp_path):
    run = tiny_run(tmp_path)
    model = str(tmp_path / "runs" / run / "model")
    specs = [ControllerSpec.of("push", PushConfig()),
             ControllerSpec.of("baseline-bounded", dataclasses.replace(ControllerSpec.baseline().config,
                                                                       force_bound=8.0)),
             ControllerSpec.of("mpc-cv", MpcConfig(samples=16), model),
             ControllerSpec.of("mpc-zero", MpcConfig(samples=16), model)]
    timing = ("wall_time_s", "mpc_latency_p50_ms", "mpc_latency_p99_ms")
    for spec in specs:
        a, b = _trial(spec).row, _trial(spec).row
        assert {k: v for k, v in a.record().items() if k not in timing} == \
            {k: v for k, v in b.record().items() if k not in timing}, spec.name
        assert a.outcome.cut_depth_mm > 0, spec.name
    push = _trial(specs[0]).row
    assert 0.0 < push.controlled_depth_fraction <= 1.0  # the push took over and cut


def test_mpc_cv_with_the_learned_model_swapped_back_in_is_mpc(tmp_path):
    """mpc-cv differs from mpc in its predictor alone: the same cost, sampling, start-up, tuning."""
    run = tiny_run(tmp_path)
    model = str(tmp_path / "runs" / run / "model")
    mpc = ControllerSpec.of("mpc", MpcConfig(samples=16), model)
    cv = ControllerSpec.of("mpc-cv", MpcConfig(samples=16), model)
    assert cv.config.predictor == "constant_velocity"
    assert dataclasses.replace(cv.config, predictor="model") == mpc.config
    swapped = ControllerSpec("mpc", dataclasses.replace(cv.config, predictor="model"), model)
    a, b = _trial(mpc).row.record(), _trial(swapped).row.record()
    for key in ("mpc_latency_p50_ms", "mpc_latency_p99_ms", "wall_time_s"):
        a.pop(key), b.pop(key)
    assert a == b
    cv_row = _trial(cv).row.record()
    assert cv_row["cut_depth_mm"] != a["cut_depth_mm"]  # and the predictor does change the trial


def test_takeover_fires_at_contact_for_an_instance_larger_than_nominal(monkeypatch):
    """An instance 20 % taller than its class's nominal height: the MPC takes over where the knife
    touches it, not 2 mm below the nominal top (10 mm into the cake)."""
    cls = get_object("cake")
    big = dataclasses.replace(cls, shape=dataclasses.replace(cls.shape, height=cls.shape.height * 1.2))

    def taller(obj, rng, seed, draw="jitter"):
        inst = sample_instance(big, rng, seed, draw)
        return dataclasses.replace(inst, base_class=cls)  # the task knows only the nominal class

    monkeypatch.setattr(runner, "sample_instance", taller)
    ctrl = MpcController(tiny_net(m=10), tiny_meta(m=10), MpcConfig(samples=8))
    res = run_trial(cls, ctrl, 3, RigConfig(time_limit=12.0))
    top = RigConfig().table_height + res.record.metadata["object_instance"]["instance"]["shape"]["height"]
    assert top > RigConfig().table_height + cls.shape.height * 1.15  # the instance is taller
    at = ctrl.control_index
    assert at is not None
    z = res.record.position[at, 2]
    depth = res.record.sim["cut_depth"][at]
    assert top - z < 0.006 and depth < 0.005, (top - z, depth)  # at contact, not a centimetre in


def test_a_campaign_of_unseen_classes_tunes_on_the_training_classes_only(tmp_path):
    home = Home(tmp_path)
    run = tiny_run(tmp_path, seen=("zucchini",))
    cfg = CampaignConfig(runs=(run,), objects=("carrot",), trials=1, controllers=("mpc", "mpc-cv", "push"),
                         backend=Backend(workers=1), tuning=TuningConfig(candidates=2, seeds=1),
                         mpc=MpcConfig(samples=16), rig=RigConfig(time_limit=3.0))
    res = run_campaign(cfg, home)
    doc = json.loads((res.folder / "campaign.json").read_text())
    searched = {**doc["tuning"]["mpc"], **doc["tuning"]["push"]}
    assert set(searched) == {"mpc", "mpc-cv", "push"}
    assert all(s["objects"] == ["zucchini"] for s in searched.values())
    for cached in (home.reports / "tuning").glob("*.json"):
        tuned = json.loads(cached.read_text())
        assert {r["object"] for c in tuned["candidates"] for r in c["rows"]} == {"zucchini"}, cached.name


def test_a_held_parameter_keeps_its_value_in_every_candidate(tmp_path):
    run = tiny_run(tmp_path, seen=("zucchini",))
    tuning = TuningConfig(candidates=3, seeds=1, hold=("weights.c_saw",))
    cfg = CampaignConfig(runs=(run,), objects=("zucchini",), trials=1, controllers=("mpc",),
                         backend=Backend(workers=1), tuning=tuning, rig=RigConfig(time_limit=2.0),
                         mpc=MpcConfig(samples=16, weights=CostWeights(c_saw=0.0)))
    res = run_campaign(cfg, Home(tmp_path))
    (cached,) = (Home(tmp_path).reports / "tuning").glob("mpc-*.json")
    tuned = json.loads(cached.read_text())
    params = [c["params"] for c in tuned["candidates"]]
    assert len(params) == 3 and all(p["weights"]["c_saw"] == 0.0 for p in params)
    assert len({p["k_a"] for p in params}) == 3  # the rest is still searched
    protocol_doc = json.loads((res.folder / "campaign.json").read_text())["protocol"]
    assert protocol_doc["tuning"]["hold"] == ["weights.c_saw"]
    assert "Held out of every search (the value the campaign's configuration gives): `weights.c_saw`" in (
        res.folder / "report.md").read_text()
    with pytest.raises(ConfigError, match=r"tuning\.hold.*'weights\.c_sw'"):
        run_campaign(dataclasses.replace(cfg, tuning=TuningConfig(hold=("weights.c_sw",))), Home(tmp_path))


def test_a_setting_added_later_keeps_identifiers_at_its_default():
    table = {k: v for k, v in to_table(TuningConfig()).items() if k != "hold"}
    assert digest(TuningConfig()) == hashlib.sha256(canonical_json(table).encode()).hexdigest()
    assert digest(TuningConfig(hold=("k_a",))) != digest(TuningConfig())


def test_the_evaluation_seeds_are_part_of_the_protocol(tmp_path):
    run = tiny_run(tmp_path)
    base = CampaignConfig(runs=(run,), objects=("zucchini",), trials=2)
    doc = RunDoc.load(tmp_path / "runs" / run)
    later = dataclasses.replace(base, seed_base=70_000)
    assert later.seeds() == [70_000, 70_001]
    assert campaign_id(base, protocol(base, [doc])) != campaign_id(later, protocol(later, [doc]))
    from cutlab.eval.protocol import check_campaign

    with pytest.raises(ConfigError, match=r"campaign\.seed_base"):
        check_campaign(dataclasses.replace(base, seed_base=19_999), Home(tmp_path))  # 20 000: tuning's


def test_the_claim_counts_only_trials_the_mpc_did_most_of():
    rows = []
    for seed, (share, rate) in enumerate([(0.95, 10.0), (0.9, 12.0), (0.5, 50.0), (0.85, 11.0)]):
        rows.append(dict(object="cake", controller="mpc", seed=seed, completed=True, cutting_rate_mm_s=rate,
                         critical_time_s=0.0, peak_force_n=5.0, controlled_depth_fraction=share, run_id="r"))
        rows.append(dict(object="cake", controller="push", seed=seed, completed=True, cutting_rate_mm_s=8.0,
                         critical_time_s=1.0, peak_force_n=9.0, controlled_depth_fraction=0.9, run_id=None))
    (row,) = claim_table(pd.DataFrame(rows), ["cake"], "mpc", ["push"])
    assert (row.counted, row.trials) == (3, 4)
    assert row.differences["push"].n == 3  # the seed the start-up cut is left out
    assert row.differences["push"].mean_diff == pytest.approx((10 + 12 + 11) / 3 - 8.0)
    assert row.primary.rate_mean == pytest.approx(11.0)


def test_the_arx_predictor_rolls_the_linear_model_out_over_the_candidates():
    """Closed form: p_b = [x_b, v_b] @ coef.T + intercept, de-normalised, anchored block by block,
    x_{b+1} = [p_b, held forces]; the candidate forces are its inputs (two candidates differ)."""
    import torch

    from cutlab.model.arx import LinearArx
    from cutlab.mpc.control_predictors import ArxPredictor

    m = 4
    rng = np.random.default_rng(0)
    coef, intercept = rng.normal(0, 0.1, (3 * m, 9 * m)), rng.normal(0, 0.1, 3 * m)
    pkg = tiny_meta(m=m)  # positions std 1 mm, forces and inputs std 1 N, means 0
    pred = ArxPredictor(pkg, LinearArx(tuple(map(tuple, coef)), tuple(intercept)))
    rel, force = rng.normal(0, 1e-3, (m, 3)), rng.normal(0, 1.0, (m, 3))
    anchor = np.array([0.01, 0.02, 0.03])
    pred.start(pred.measured_block(rel, force), force[-1], anchor)
    u = torch.tensor([[[1.0, 2.0]] * 3, [[-3.0, 0.5]] * 3])
    pos = pred.predict(u, 3).numpy()
    assert not np.allclose(pos[0], pos[1])
    x = np.concatenate([rel / 1e-3, force], 1)
    expect, base = [], anchor.copy()
    for b in range(3):
        # X's input: the latest measured force (a measured-force model, as tiny_meta's).
        v = np.column_stack([np.full(m, force[-1][0]), np.tile(u[0, b].numpy(), (m, 1))])
        p = (np.concatenate([x.ravel(), v.ravel()]) @ coef.T + intercept).reshape(m, 3)
        expect.append(base + p * 1e-3)
        base = base + p[-1] * 1e-3
        x = np.concatenate([p, np.tile(force[-1], (m, 1))], 1)
    np.testing.assert_allclose(pos[0], np.array(expect), atol=1e-9)


def test_an_ensemble_of_copies_of_one_model_is_that_model(tmp_path):
    """The ensemble's cost is the members' mean: two copies of one model give the single model's trial
    bit for bit; two different replicas give another."""
    from cutlab.model.package import load_model

    run, other = tiny_run(tmp_path, "a"), tiny_run(tmp_path, "b", seed=1)
    net, pkg = load_model(tmp_path / "runs" / run / "model")
    net_b, pkg_b = load_model(tmp_path / "runs" / other / "model")
    single = MpcController(net, pkg, MpcConfig(samples=16))
    copies = MpcController(net, pkg, MpcConfig(samples=16, predictor="ensemble"), ensemble=[(net, pkg)])
    mixed = MpcController(net, pkg, MpcConfig(samples=16, predictor="ensemble"), ensemble=[(net_b, pkg_b)])
    a, b, c = (run_trial(get_object("zucchini"), ctrl, 5, RIG).record for ctrl in (single, copies, mixed))
    assert np.array_equal(a.reference_force, b.reference_force) and np.array_equal(a.position, b.position)
    assert not np.array_equal(a.reference_force, c.reference_force)
