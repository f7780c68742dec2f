"""A tiny campaign end to end: tuning, paired trials, resume after a kill, results, report, .rrd."""

from __future__ import annotations

import dataclasses
import json
import math

import pandas as pd
import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.config import to_table
from cutlab.eval.protocol import RESULT_COLUMNS, CampaignConfig
from cutlab.eval.spaces import BASELINE_SPACE
from cutlab.eval.tuning import TUNING_SEED_BASE, TuningConfig, drawn_candidates
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.paths import Home
from cutlab.rig.config import RigConfig, rig_config
from cutlab.rig.controllers import FixedTrajectoryConfig
from cutlab.viz.recording import verify_recording
from cutlab.workflows.campaign import run_campaign
from tests.eval.campaign_helpers import Killed, kill_after_trials, tiny_run

RIG = RigConfig(time_limit=10.0)
MPC = MpcConfig(samples=32)


def _cfg(run: str, **kw) -> CampaignConfig:
    base = dict(runs=(run,), objects=("zucchini", "carrot"), trials=2, controllers=("mpc", "baseline"),
                backend=Backend(workers=1),
                tuning=TuningConfig(candidates=2, seeds=1), mpc=MPC, rig=RIG)
    return CampaignConfig(**{**base, **kw})


def test_tiny_campaign_resumes_and_reports(tmp_path):
    home = Home(tmp_path)
    run = tiny_run(tmp_path)
    cfg = _cfg(run)
    with pytest.raises(Killed):
        run_campaign(cfg, home, kill_after_trials(2))
    folder = next(home.reports.glob("eval-*"))
    rows_before = {p.name: p.stat().st_mtime_ns for p in (folder / "trials").glob("*.json")}
    assert len(rows_before) == 2

    summary = run_campaign(cfg, home)
    assert (summary.trials, summary.ran, summary.skipped) == (8, 6, 2)
    for name, mtime in rows_before.items():  # finished trials were not redone
        assert (folder / "trials" / name).stat().st_mtime_ns == mtime

    results = pd.read_parquet(folder / "results.parquet")
    assert list(results.columns) == list(RESULT_COLUMNS)
    assert len(results) == 8
    # Paired: every controller saw the same seeds, which are not the tuning seeds.
    seeds = results.groupby(["object", "controller"])["seed"].apply(sorted)
    assert all(s == [10_000, 10_001] for s in seeds)
    assert not set(results["seed"]) & {TUNING_SEED_BASE + i for i in range(3)}
    assert dict(results.groupby("object")["seen"].first()) == {"zucchini": True, "carrot": False}
    mpc = results[results.controller == "mpc"]
    assert (mpc["mpc_latency_p50_ms"] > 0).all() and (mpc["mpc_steps"] > 0).all()
    assert results[results.controller == "baseline"]["mpc_latency_p50_ms"].isna().all()
    for f in results["trial_file"]:
        assert (folder / f).exists()
    assert len(list((folder / "trials").glob("*.mpc.npz"))) == 4

    campaign = json.loads((folder / "campaign.json").read_text())
    assert {k for k, v in campaign["tuning"].items() if v} == {"baseline", "mpc"}
    assert campaign["tuning"]["mpc"]["mpc"]["objects"] == ["zucchini"]  # tuned on seen classes only
    assert campaign["tuning"]["baseline"]["carrot"]["seeds"] == [TUNING_SEED_BASE]
    assert campaign["controller_params"]["baseline"]["zucchini"] in [
        to_table(c) for _, c in drawn_candidates(BASELINE_SPACE, FixedTrajectoryConfig(), cfg.tuning, 1)]

    assert campaign["runs"] == [run] and campaign["controllers"] == ["mpc", "baseline"]
    assert set(results[results.controller == "mpc"]["run_id"]) == {run}
    assert results[results.controller == "baseline"]["run_id"].isna().all()
    html = (folder / "report.html").read_text()
    assert "data:image/png;base64" in html and "carrot" in html
    assert (folder / "figures" / "cutting-rate.png").exists()
    verify_recording(folder / "campaign.rrd")
    import rerun as rr

    roots = {"/".join(c.entity_path.split("/")[:4]) for c in rr.chunk.RrdReader(folder / "campaign.rrd")
             .stream().to_chunks() if c.entity_path.startswith("/trials/")}
    # The baseline is "baseline" in the recording too, as in the results (the rig calls it "fixed").
    assert any("/baseline" in r for r in roots) and not any("/fixed" in r for r in roots)

    # Tuning is cached: a second campaign (another name) reuses it and runs only its own trials.
    again = run_campaign(_cfg(run, name="again", objects=("zucchini",), trials=1), home)
    assert again.ran == 2


def test_campaign_logs_ingest_back(tmp_path):
    home = Home(tmp_path)
    run = tiny_run(tmp_path)
    cfg = _cfg(run, objects=("zucchini",), trials=1, tune_mpc=False, tune_baseline=False)
    summary = run_campaign(cfg, home)
    assert summary.ran == 2
    trials = str(summary.folder / "trials")
    res = CliRunner().invoke(app, ["--home", str(tmp_path), "--json", "ingest", trials])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["added"] == 2 and doc["rejected"] == 0


def test_cli_eval_errors_and_json(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["--home", str(tmp_path), "eval", "--run", "nope"])
    assert res.exit_code == 2 and "no such run" in res.output
    run = tiny_run(tmp_path)
    res = runner.invoke(app, ["--home", str(tmp_path), "eval", "--run", run, "--controllers", "mpc,pid"])
    assert res.exit_code == 2 and "pid" in res.output
    res = runner.invoke(app, ["--home", str(tmp_path), "eval", "--run", run, "--objects", "zucchini",
                              "--mpc", "optimizer=magic"])
    assert res.exit_code == 2 and "optimizer" in res.output
    res = runner.invoke(app, ["--home", str(tmp_path), "eval", "--run", run, "--objects", "zucchini",
                              "--mpc", "samples=abc"])
    assert res.exit_code == 2 and "mpc.samples" in res.output
    res = runner.invoke(app, ["--home", str(tmp_path), "--json", "eval", "--run", run,
                              "--objects", "zucchini", "--trials", "1", "--workers", "1",
                              "--tuning-candidates", "1",
                              "--tuning-seeds", "1", "--mpc", "samples=16", "--param", "time_limit=10",
                              # the default controllers but mpc-arx, which fits on blocks tiny_run lacks
                              "--controllers", "mpc,mpc-cv,mpc-zero,push,baseline,baseline-bounded"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["trials"] == 6 and set(doc["faster"]) == {"zucchini"}  # the MPC and five controls
    assert all(not math.isnan(r["rate_mean"]) for r in doc["summary"])


def test_a_row_of_another_controller_is_not_done(tmp_path):
    from cutlab.eval.specs import ControllerSpec
    from cutlab.rig.controllers import FixedTrajectoryConfig
    from cutlab.workflows.campaign import _row_done

    tuned = ControllerSpec.baseline(FixedTrajectoryConfig(k_a=0.008))
    retuned = ControllerSpec.baseline(FixedTrajectoryConfig(k_a=0.004))
    (tmp_path / "t.mcap").write_bytes(b"log")
    row = tmp_path / "t.json"
    row.write_text(json.dumps({"controller_sha": tuned.sha()}))
    assert _row_done(row, tmp_path / "t.mcap", tuned.sha())
    assert not _row_done(row, tmp_path / "t.mcap", retuned.sha())
    assert (ControllerSpec.mpc("mpc", MpcConfig(), "/a/model").sha()
            == ControllerSpec.mpc("mpc", MpcConfig(), "/b/model").sha())
    row.write_text("{torn")
    assert not _row_done(row, tmp_path / "t.mcap", tuned.sha())


def test_equal_settings_give_equal_campaign_ids(tmp_path):
    """The id hashes typed values: time_limit=30 and time_limit=30.0 are one campaign, 31 another; so
    are an MPC table given as integers or floats."""
    from cutlab.config import parse_assignments
    from cutlab.eval.protocol import campaign_id, protocol
    from cutlab.model.runs import RunDoc

    run = RunDoc.load(tmp_path / "runs" / tiny_run(tmp_path))

    def cid(rig_items: list[str], mpc_items: list[str]) -> str:
        cfg = _cfg(run.run_id, rig=rig_config(parse_assignments(rig_items)),
                   mpc=MpcConfig.from_dict(parse_assignments(mpc_items, "--mpc")))
        return campaign_id(cfg, protocol(cfg, [run]))

    assert cid(["time_limit=30"], ["k_a=1"]) == cid(["time_limit=30.0"], ["k_a=1.0"])
    assert cid(["robot.force_limit=25"], []) == cid(["robot.force_limit=25.0"], [])
    assert cid(["time_limit=30"], []) != cid(["time_limit=31"], [])
    assert cid([], []) != cid([], ["samples=999"])


def test_a_campaign_over_several_model_runs_pools_and_compares_them(tmp_path):
    from cutlab.config import ConfigError
    from cutlab.eval.stats import nested_paired_difference

    home = Home(tmp_path)
    runs = (tiny_run(tmp_path, "rep-s0", seed=0), tiny_run(tmp_path, "rep-s1", seed=1))
    cfg = _cfg(runs[0], objects=("zucchini",), trials=2, tune_mpc=False, tune_baseline=False)
    cfg = dataclasses.replace(cfg, runs=runs)
    summary = run_campaign(cfg, home)
    assert (summary.trials, summary.ran) == (6, 6)  # 2 seeds x (2 MPC models + the baseline)
    assert len(summary.warnings) == 2 and all("measured-force input" in w for w in summary.warnings)
    names = sorted(p.stem for p in (summary.folder / "trials").glob("*.mcap"))
    assert names == sorted(f"zucchini-{k}-s{s}" for k in ("mpc-r0", "mpc-r1", "baseline")
                           for s in (10_000, 10_001))
    results = pd.read_parquet(summary.results)
    mpc = results[results.controller == "mpc"]
    assert sorted(mpc["run_id"]) == sorted(runs * 2)
    # The report's comparison is the hand computation over runs x seeds.
    a = mpc.pivot(index="run_id", columns="seed", values="cutting_rate_mm_s")
    b = results[results.controller == "baseline"].set_index("seed")["cutting_rate_mm_s"]
    d = a.to_numpy() - b[a.columns].to_numpy()[None, :]
    hand = nested_paired_difference(a, b, labels=("mpc", "baseline"))
    assert hand.n == 4 and hand.mean_diff == pytest.approx(d.mean())
    md = summary.report_md.read_text()
    assert "`mpc` per model run" in md and "`rep-s0`" in md and "`rep-s1`" in md
    assert f"{hand.mean_diff:+.2f}" in md and "4 pairs (2 model runs x 2 seeds)" in md
    row = next(r for r in summary.summary if r.controller == "mpc")
    assert row.trials == 4 and row.rate_mean == pytest.approx(mpc["cutting_rate_mm_s"].mean())

    other = tiny_run(tmp_path, "elsewhere", seen=("cake",))
    with pytest.raises(ConfigError, match="other classes"):
        run_campaign(dataclasses.replace(cfg, runs=(runs[0], other)), home)
    with pytest.raises(ConfigError, match="named twice"):
        run_campaign(dataclasses.replace(cfg, runs=(runs[0], runs[0])), home)


def test_a_tie_is_printed_as_a_tie():
    from types import SimpleNamespace

    from cutlab.cli.evaluate import result_lines

    s = SimpleNamespace(summary=(), faster={"plum": None, "cake": "mpc"}, report_html="r.html",
                        report_md="r.md", recording="c.rrd")
    assert "faster: plum neither (a tie), cake mpc" in result_lines(s)


def test_a_campaign_failing_before_its_first_trial_leaves_no_folder(tmp_path):
    """(issue 16, defect 14) A failure before any trial is stored leaves no empty campaign folder to
    confuse a later listing; once a trial is stored, the folder stays to be resumed."""
    home = Home(tmp_path)
    cfg = _cfg(tiny_run(tmp_path))
    with pytest.raises(Killed):
        run_campaign(cfg, home, kill_after_trials(0))
    assert not list(home.reports.glob("eval-*"))
    with pytest.raises(Killed):
        run_campaign(cfg, home, kill_after_trials(1))
    (folder,) = home.reports.glob("eval-*")
    assert len(list((folder / "trials").glob("*.mcap"))) == 1
