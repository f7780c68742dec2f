"""One id rule (issue 31 item 4): runs, campaigns, trials and dataset names take the whole id or a
prefix of exactly one; an ambiguous prefix says how many characters tell the candidates apart."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.errors import InputError
from cutlab.paths import distinguishing_length, resolve_prefix
from tests.store.fixtures import sim_trial

runner = CliRunner()


def test_distinguishing_length_in_closed_form():
    # "small-20261221-201" in common: 18 characters, so the 19th tells them apart
    assert distinguishing_length(["small-20261221-201311", "small-20261221-201412"]) == 19
    assert distinguishing_length(["abc", "abd", "x"]) == 3
    assert distinguishing_length(["a1", "b2"]) == 1
    assert distinguishing_length(["same"]) == 1


def test_resolve_prefix_exact_unique_ambiguous_unknown():
    known = ["small-20261221-201311", "small-20261221-201412", "big-20261221-101010"]
    assert resolve_prefix("run", "big", known, "here") == "big-20261221-101010"
    assert resolve_prefix("run", known[0], known, "here") == known[0]
    with pytest.raises(InputError, match=r"run 'small': 2 runs begin so .* give at least 19 characters"):
        resolve_prefix("run", "small", known, "here")
    with pytest.raises(InputError, match=r"run 'tiny': no such run here \(runs: big-"):
        resolve_prefix("run", "tiny", known, "here")


def test_trials_and_datasets_take_a_prefix_on_the_cli(tmp_path):
    home = tmp_path / "home"
    logs = [sim_trial(tmp_path / f"{k}.mcap", "cake", k) for k in range(3)]
    assert runner.invoke(app, ["--home", str(home), "ingest", *map(str, logs)]).exit_code == 0
    res = runner.invoke(app, ["--json", "--home", str(home), "dataset", "create", "cakes"])
    ids = json.loads(res.stdout)["trial_ids"]
    n = distinguishing_length(ids)
    for t in ids:  # the shortest prefix that tells them apart names each (under 6 digits too)
        res = runner.invoke(app, ["--json", "--home", str(home), "trials", "show", t[:n]])
        assert res.exit_code == 0 and json.loads(res.stdout)["id"] == t, res.output
    shared = next((t[: n - 1] for t in ids if sum(u.startswith(t[: n - 1]) for u in ids) > 1), None)
    if shared:
        res = runner.invoke(app, ["--home", str(home), "trials", "show", shared])
        assert res.exit_code == 2 and f"give at least {n} characters" in res.stderr
    res = runner.invoke(app, ["--json", "--home", str(home), "dataset", "show", "ca"])
    assert res.exit_code == 0 and json.loads(res.stdout)["ref"] == "cakes@v1", res.output


def test_runs_and_campaigns_take_a_prefix(tmp_path):
    from cutlab.eval.stored import campaign_dir_of
    from cutlab.model.runs import run_dir_of
    from cutlab.paths import Home

    home = Home(tmp_path)
    for name in ("small-20261221-201311", "small-20261221-201412"):
        (home.runs / name).mkdir(parents=True)
        (home.runs / name / "run.json").write_text("{}")
    with pytest.raises(InputError, match="give at least 19 characters"):
        run_dir_of(home, "small")
    assert run_dir_of(home, "small-20261221-2014").name == "small-20261221-201412"
    (home.reports / "eval-34d904c584").mkdir(parents=True)
    (home.reports / "eval-34d904c584" / "campaign.json").write_text("{}")
    assert campaign_dir_of(home, "eval").name == "eval-34d904c584"
