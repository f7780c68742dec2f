"""``cutlab campaigns list|show|compare`` over two tiny campaigns that differ in the MPC's samples."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.errors import InputError
from cutlab.eval.protocol import CampaignConfig
from cutlab.eval.stored import campaign_dir_of, compare_campaigns, list_campaigns, load_results
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.paths import Home
from cutlab.rig.config import RigConfig
from cutlab.workflows.campaign import run_campaign
from tests.eval.campaign_helpers import tiny_run


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaigns")
    home = Home(root)
    run = tiny_run(root)
    out = []
    for name, samples in (("small", 16), ("large", 48)):
        cfg = CampaignConfig(runs=(run,), objects=("zucchini",), trials=2, controllers=("mpc", "baseline"),
                             name=name, backend=Backend(workers=1), tune_mpc=False, tune_baseline=False,
                             mpc=MpcConfig(samples=samples), rig=RigConfig(time_limit=10.0))
        out.append(run_campaign(cfg, home))
    return root, run, [r.campaign for r in out], out


def _cli(root, *args):
    return CliRunner().invoke(app, ["--home", str(root), "--json", "campaigns", *args])


def test_results_carry_campaign_and_run_ids(two):
    root, run, (small, _), _ = two
    results = load_results(root / "reports" / small)
    assert (results["campaign_id"] == small).all()
    assert set(results.loc[results.controller == "mpc", "run_id"]) == {run}
    assert results.loc[results.controller == "baseline", "run_id"].isna().all()


def test_list_and_show(two):
    root, run, (small, large), made = two
    res = _cli(root, "list")
    assert res.exit_code == 0, res.output
    rows = {c["id"]: c for c in json.loads(res.stdout)["campaigns"]}
    assert set(rows) == {small, large}
    assert rows[small]["trials_done"] == rows[small]["trials_planned"] == 4
    assert rows[small]["runs"] == [run] and rows[small]["problem"] is None

    res = _cli(root, "show", "small")  # a unique prefix
    assert res.exit_code == 0, res.output
    view = json.loads(res.stdout)
    assert view["doc"]["id"] == small and view["primary"] == "mpc"
    assert {(r["object"], r["controller"], r["trials"]) for r in view["summary"]} == {
        ("zucchini", "mpc", 2), ("zucchini", "baseline", 2)}
    assert view["faster"] == made[0].faster and set(view["faster"]) == {"zucchini"}  # as the report's
    assert view["report_html"].endswith("report.html")
    human = CliRunner().invoke(app, ["--home", str(root), "campaigns", "show", small])
    assert "zucchini     mpc" in human.stdout and "faster: zucchini" in human.stdout


def test_compare_pairs_seeds_and_names_the_protocol_difference(two):
    root, _, (small, large), _ = two
    cmp = compare_campaigns(Home(root), [small, large])
    assert cmp.campaigns == (small, large)
    assert cmp.protocol_differences["protocol.mpc.samples"] == [16, 48]
    assert not any(k.startswith("protocol.rig") for k in cmp.protocol_differences)
    rows = {(r.object, r.controller): r for r in cmp.rows}
    # The baseline is the same controller on the same instance seeds in both: the rig is
    # deterministic, so every paired difference is exactly zero.
    base = rows["zucchini", "baseline"].vs_first[0]
    assert base.n == 2 and base.mean_diff == 0.0 and base.ci_low == base.ci_high == 0.0
    small_res, large_res = (load_results(root / "reports" / c) for c in (small, large))
    mpc = rows["zucchini", "mpc"]
    a = small_res[small_res.controller == "mpc"].set_index("seed")["cutting_rate_mm_s"]
    b = large_res[large_res.controller == "mpc"].set_index("seed")["cutting_rate_mm_s"]
    assert mpc.vs_first[0].mean_diff == pytest.approx(float((b - a).mean()))
    assert mpc.cells[0].rate_mean == pytest.approx(float(a.mean()))
    assert mpc.vs_first[0].mean_diff != 0.0  # the MPC took over: its samples matter

    res = _cli(root, "compare", small, large)
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["protocol_differences"]["protocol.mpc.samples"] == [16, 48]


def test_bad_ids_exit_2(two):
    root, _, (small, _), _ = two
    for args, needle in ((["show", "nope"], "no such campaign"), (["compare", small], "at least two"),
                         (["compare", small, small], "named twice"), (["show", "Bad/Id"], "campaign id")):
        res = _cli(root, *args)
        assert res.exit_code == 2, (args, res.output)
        assert needle in res.output


def test_ambiguous_prefix_and_old_results(two, tmp_path):
    root, _, (small, _), _ = two
    home = Home(tmp_path)
    for cid in ("eval-aaa", "eval-bbb"):
        (home.reports / cid).mkdir(parents=True)
        (home.reports / cid / "campaign.json").write_bytes(
            (root / "reports" / small / "campaign.json").read_bytes())
    with pytest.raises(InputError, match="give at least"):
        campaign_dir_of(home, "eval")
    assert campaign_dir_of(home, "eval-a").name == "eval-aaa"
    # results.parquet of cutlab 0.1: a "run" column, no campaign id.
    old = load_results(root / "reports" / small).drop(columns=["campaign_id"])
    old = old.rename(columns={"run_id": "run"})
    old.to_parquet(home.reports / "eval-aaa" / "results.parquet")
    back = load_results(home.reports / "eval-aaa")
    assert "run" not in back and (back["campaign_id"] == "eval-aaa").all()
    pd.testing.assert_series_equal(back["run_id"], old["run"], check_names=False)
    infos = {i.id: i for i in list_campaigns(home)}
    assert infos["eval-aaa"].updated is not None and infos["eval-bbb"].updated is None
    (home.reports / "eval-bbb" / "campaign.json").write_text("{not json")
    assert "corrupt" in {i.id: i for i in list_campaigns(home)}["eval-bbb"].problem


def test_show_names_faster_only_among_controllers_that_cut_through(two, tmp_path):
    """``campaigns show`` answers as the report does (issue 31 item 6): with neither controller
    through a trial of a class, "neither completed"; with one, that one, whatever the rates say."""
    import shutil

    from cutlab.eval.protocol import RESULTS
    from cutlab.eval.stored import show_campaign

    root, _, (small, _), made = two
    assert set(made[0].faster) == {"zucchini"}
    for through, expected in (((), "neither completed"), (("baseline",), "baseline"), (("mpc",), "mpc")):
        home = tmp_path / "-".join(through or ("none",))
        shutil.copytree(root / "reports" / small, home / "reports" / small)
        results = load_results(home / "reports" / small)
        results["completed"] = results["controller"].isin(through)
        # the rates say the other one was faster
        results.loc[results["controller"].isin(through), "cutting_rate_mm_s"] = 0.1
        results.to_parquet(home / "reports" / small / RESULTS, index=False)
        assert show_campaign(Home(home), small).faster == {"zucchini": expected}


def test_a_campaign_being_evaluated_is_not_evaluated_twice_at_once(two):
    """Issue 32: two evals of one campaign both ran every trial. The second is refused at once,
    naming the holder's pid (here this process holds the campaign's lock, as a running eval does),
    and the campaign is untouched."""
    import os

    from cutlab.atomic import one_writer

    root, run, (small, _), _ = two
    folder = root / "reports" / small
    before = load_results(folder)
    cfg = CampaignConfig(runs=(run,), objects=("zucchini",), trials=2, controllers=("mpc", "baseline"),
                         name="small", backend=Backend(workers=1), tune_mpc=False, tune_baseline=False,
                         mpc=MpcConfig(samples=16), rig=RigConfig(time_limit=10.0))
    with one_writer(folder, "this campaign"), pytest.raises(
            InputError, match=rf"{small}: this campaign is being written by pid {os.getpid()} now"):
        run_campaign(cfg, Home(root))
    pd.testing.assert_frame_equal(load_results(folder), before)
    assert run_campaign(cfg, Home(root)).campaign == small  # once free, it resumes: nothing to run
