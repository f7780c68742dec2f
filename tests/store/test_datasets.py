"""Dataset versions: immutable, incrementing, traceable to exact trials."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cutlab.cli import app
from tests.store.fixtures import foreign_mcap, sim_trial

runner = CliRunner()


def _cli(home, *args):
    return runner.invoke(app, ["--json", "--home", str(home), *args])


def test_versions_increment_filter_and_never_change(tmp_path):
    home = tmp_path / "home"
    logs = [sim_trial(tmp_path / "a.mcap", "cake", 0), sim_trial(tmp_path / "b.mcap", "carrot", 1)]
    real = foreign_mcap(tmp_path / "real.mcap")
    assert _cli(home, "ingest", *map(str, logs)).exit_code == 0
    assert _cli(home, "ingest", str(real), "--object", "potato").exit_code == 0

    v1 = json.loads(_cli(home, "dataset", "create", "cut").stdout)
    assert v1["ref"] == "cut@v1" and v1["n_trials"] == 3
    v2 = json.loads(_cli(home, "dataset", "create", "cut", "--source", "sim").stdout)
    assert v2["ref"] == "cut@v2" and v2["objects"] == {"cake": 1, "carrot": 1}
    v3 = json.loads(_cli(home, "dataset", "create", "cut", "--object", "carrot").stdout)
    assert v3["objects"] == {"carrot": 1}
    carrot_id = v3["trial_ids"][0]
    v4 = json.loads(_cli(home, "dataset", "create", "cut", "--from", "cut@v1", "--exclude",
                         carrot_id[:8]).stdout)
    assert v4["ref"] == "cut@v4" and carrot_id not in v4["trial_ids"] and v4["n_trials"] == 2
    # Derived and grown: v3 (the carrot) plus the cake trial.
    cake_id = next(t for t in v2["trial_ids"] if t != carrot_id)
    v5 = json.loads(_cli(home, "dataset", "create", "cut", "--from", "cut@v3", "--add", cake_id[:8]).stdout)
    assert sorted(v5["trial_ids"]) == sorted([carrot_id, cake_id]) and v5["filters"]["add"] == [cake_id[:8]]

    shown = json.loads(_cli(home, "dataset", "show", "cut@v1").stdout)
    assert shown["trial_ids"] == v1["trial_ids"]  # v1 unchanged by later versions
    version_json = json.loads((home / "datasets" / "cut" / "v1" / "version.json").read_text())
    assert version_json["trial_ids"] == v1["trial_ids"]
    latest = json.loads(_cli(home, "dataset", "show", "cut").stdout)
    assert latest["ref"] == "cut@v5"
    listed = json.loads(_cli(home, "dataset", "list").stdout)["versions"]
    assert [v["ref"] for v in listed] == ["cut@v1", "cut@v2", "cut@v3", "cut@v4", "cut@v5"]
    table = CliRunner().invoke(app, ["--home", str(home), "dataset", "list"]).stdout.splitlines()
    assert table[0].split() == ["version", "trials", "created"]  # a header over its columns
    assert [line.split()[0] for line in table[1:]] == [v["ref"] for v in listed]
    assert table[1].index("trials") == table[0].index("trials")


def test_bad_dataset_requests_exit_2(tmp_path):
    home = tmp_path / "home"
    assert _cli(home, "ingest", str(sim_trial(tmp_path / "a.mcap"))).exit_code == 0
    for args, msg in ((["dataset", "show", "nope@v1"], "does not exist"),
                      (["dataset", "create", "Bad Name"], "lowercase"),
                      (["dataset", "create", "x", "--object", "durian"], "no trials match"),
                      (["dataset", "create", "x", "--source", "cloud"], "sim or real"),
                      (["dataset", "create", "x", "--trials", "xyz"], "prefix of it (hex digits)")):
        res = _cli(home, *args)
        assert res.exit_code == 2 and msg in res.stderr, (args, res.output)


def test_the_same_selection_twice_is_one_version_unless_forced(tmp_path):
    """issue 31 item 7: `dataset create` with the latest version's trials and labels makes none."""
    home = tmp_path / "home"
    logs = [sim_trial(tmp_path / "a.mcap", "cake", 0), sim_trial(tmp_path / "b.mcap", "carrot", 1)]
    assert _cli(home, "ingest", *map(str, logs)).exit_code == 0
    v1 = json.loads(_cli(home, "dataset", "create", "sim", "--source", "sim").stdout)
    again = _cli(home, "dataset", "create", "sim", "--source", "sim")
    assert again.exit_code == 0 and json.loads(again.stdout)["ref"] == "sim@v1"
    assert json.loads(again.stdout)["created"] is False
    human = runner.invoke(app, ["--home", str(home), "dataset", "create", "sim"])
    assert "sim@v1 already holds these 2 trials" in human.stdout and "--force" in human.stdout
    forced = json.loads(_cli(home, "dataset", "create", "sim", "--force").stdout)
    assert forced["ref"] == "sim@v2" and forced["created"] is True
    # A relabelled trial is another choice of data: a new version, without --force.
    carrot = next(t for t in v1["trial_ids"] if _cli(home, "trials", "show", t[:12]).stdout.count("carrot"))
    assert _cli(home, "trials", "relabel", carrot[:12], "--object", "potato").exit_code == 0
    relabelled = json.loads(_cli(home, "dataset", "create", "sim").stdout)
    assert relabelled["ref"] == "sim@v3" and relabelled["objects"] == {"cake": 1, "potato": 1}
