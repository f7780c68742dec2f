"""``cutlab collect``: operator-like parameter draws, determinism, resumption."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.logs.trial_mcap import read_metadata
from cutlab.workflows.collect import CollectConfig, ParameterRanges, plan

runner = CliRunner()


def test_plan_is_deterministic_prefix_stable_and_within_ranges(tmp_path):
    cfg = CollectConfig(objects=("cake", "potato"), trials_per_object=20, seed=3, out=tmp_path)
    a, b = plan(cfg), plan(cfg)
    assert a == b
    shorter = plan(CollectConfig(objects=("cake", "potato"), trials_per_object=5, seed=3, out=tmp_path))
    assert [s for s in a if s.index < 5] == shorter
    assert plan(CollectConfig(objects=("cake",), trials_per_object=1, seed=4, out=tmp_path))[0] != a[0]
    r = ParameterRanges()
    for s in a:
        p = s.params
        assert r.k_a[0] <= p["k_a"] <= r.k_a[1]
        assert r.stroke_duration[0] <= p["stroke_duration"] <= r.stroke_duration[1]
        assert r.sawing_range[0] <= p["sawing_range"] <= r.sawing_range[1]
        assert r.z_decrement[0] <= p["z_decrement"] <= r.z_decrement[1]
    assert len({s.seed for s in a}) == len(a)
    assert {s.params["descent"] for s in a} == {"steady", "stepped"}


def test_collect_writes_one_log_per_trial_and_resumes(tmp_path):
    out = tmp_path / "col"
    args = ["--json", "collect", "--objects", "cake,cucumber", "--trials-per-object", "2",
            "--seed", "5", "--out", str(out), "--workers", "2", "--param", "time_limit=3"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    s1 = json.loads(first.stdout)
    assert s1["ran"] == 4 and s1["skipped"] == 0
    files = sorted(p.name for p in out.glob("*.mcap"))
    assert files == ["cake-0000.mcap", "cake-0001.mcap", "cucumber-0000.mcap", "cucumber-0001.mcap"]
    meta = read_metadata(out / "cake-0001.mcap")
    planned = plan(CollectConfig(objects=("cake", "cucumber"), trials_per_object=2, seed=5, out=out))
    assert meta["seed"] == planned[1].seed
    assert meta["controller"]["params"]["k_a"] == pytest.approx(planned[1].params["k_a"])
    # As after a kill: one trial missing. Running again finishes only that one.
    (out / "cucumber-0000.mcap").unlink()
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")}
    again = json.loads(runner.invoke(app, args).stdout)
    assert again["ran"] == 1 and again["skipped"] == 3
    for name, mtime in before.items():
        assert (out / name).stat().st_mtime_ns == mtime
    other_args = list(args)
    other_args[args.index("--seed") + 1] = "6"
    other = runner.invoke(app, other_args)
    assert other.exit_code == 2 and "another seed" in other.stderr


def test_a_fixed_or_ranged_controller_parameter_leaves_the_other_draws_alone(tmp_path):
    from cutlab.config import ConfigError

    base = CollectConfig(objects=("cake", "lemon"), trials_per_object=6, seed=2, out=tmp_path)
    fixed = CollectConfig(objects=base.objects, trials_per_object=6, seed=2, out=tmp_path,
                          ranges=ParameterRanges().with_overrides({"k_a": 0.008, "kp": "0.9:1.1"}))
    for a, b in zip(plan(base), plan(fixed), strict=True):
        assert b.params["k_a"] == 0.008 and 0.9 <= b.params["kp_y"] <= 1.1
        assert a.seed == b.seed
        for name in ("fd_z", "sawing_range", "stroke_duration", "z_decrement", "descent"):
            assert a.params[name] == b.params[name]
    assert len({s.params["k_a"] for s in plan(base)}) == 12  # drawn per trial by default
    for bad in ({"k_a": 0}, {"k_a": "0.01:0.001"}, {"kp": [1, "x"]}, {"stroke": 1},
                {"stepped_fraction": 1.5}):
        with pytest.raises(ConfigError, match=r"collect\.range"):
            ParameterRanges().with_overrides(bad)


def test_a_reference_force_collection_records_its_policy_and_is_not_mixed(tmp_path):
    out = tmp_path / "ref"
    args = ["--json", "collect", "--objects", "zucchini", "--trials-per-object", "2", "--seed", "1",
            "--out", str(out), "--workers", "1", "--policy", "reference", "--range", "k_a=0.008",
            "--param", "time_limit=3"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    metas = [read_metadata(p) for p in sorted(out.glob("*.mcap"))]
    assert [m["controller"]["name"] for m in metas] == ["reference", "reference"]
    assert {m["controller"]["params"]["k_a"] for m in metas} == {0.008}
    assert len({m["controller"]["params"]["seed"] for m in metas}) == 2  # a sequence per trial
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and json.loads(again.stdout)["skipped"] == 2
    mixed = runner.invoke(app, [a for a in args if a not in ("--policy", "reference")])
    assert mixed.exit_code == 2 and "another policy" in mixed.output
    bad = runner.invoke(app, [*args[:-4], "--policy", "random", "--param", "time_limit=3"])
    assert bad.exit_code == 2 and "--policy" in bad.output
