"""Rough edges a first-time user hit (issue 18, item 4): each fixed, each checked here."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

from typer.testing import CliRunner

from cutlab.cli import app

runner = CliRunner()


def test_every_topic_flag_of_ingest_says_what_it_is():
    res = runner.invoke(app, ["ingest", "--help"], env={"COLUMNS": "200", "TERM": "dumb"})
    assert res.exit_code == 0
    text = re.sub(r"\s+", " ", res.output)
    for flag, words in (("--wrench-topic", "F/T sensor"), ("--pose-topic", "knife edge"),
                        ("--reference-force-topic", "reference force"), ("--cmd-vel-topic", "velocity")):
        assert flag in text and words in text, flag


def test_train_has_one_meaning_per_flag_name():
    """``--folds K`` is preprocess's fold count; train's cross-validation is ``--cv`` alone."""
    res = runner.invoke(app, ["train", "--dataset", "d@v1", "--folds", "5"])
    assert res.exit_code == 2 and "No such option" in res.output


def test_one_trial_prints_no_spread():
    from cutlab.cli.evaluate import result_lines

    row = SimpleNamespace(object="plum", controller="mpc", completed=1, trials=1, rate_mean=2.5,
                          rate_std=None)
    summary = SimpleNamespace(summary=[row], faster={"plum": "mpc"}, report_html="r.html", report_md="r.md",
                              recording="c.rrd", warnings=())
    line = result_lines(summary)[1]
    assert "2.500 (1 trial)" in line and "±" not in line


def test_calibration_tables_escape_the_bars_of_their_headers():
    from cutlab.calibrate.report import _LABELS

    assert all("|" not in label.replace("\\|", "") for label in _LABELS.values())


def test_a_split_that_cannot_follow_its_fractions_is_said():
    from cutlab.preprocess.splits import assign_splits, split_warning

    fractions = {"train": 0.8, "val": 0.1, "test": 0.1}
    small = {f"{i:064x}": ("cake", "cucumber")[i % 2] for i in range(6)}  # 3 a class: 1/1/1 each
    split = assign_splits(small, fractions, seed=0)
    warning = split_warning(split, fractions)
    counts = {s: sum(v == s for v in split.values()) for s in fractions}
    assert counts == {"train": 2, "val": 2, "test": 2} and warning is not None
    assert f"train {counts['train']}, val {counts['val']}, test {counts['test']} of 6 trials" in warning
    large = {f"{i:064x}": "cake" for i in range(20)}
    assert split_warning(assign_splits(large, fractions, seed=0), fractions) is None


def test_a_constant_channel_shows_its_real_std_and_the_convention(tmp_path):
    """On the rig X is held exactly: pos_x is 0 in every block. stats.json keeps the scaler's 1 as
    ``std`` (what normalisation divides by) and the real 0 as ``measured_std``; blocks show says so."""
    import json

    from tests.preprocess.helpers import home_with, make_sim_logs, preprocess

    home = home_with(tmp_path / "home", make_sim_logs(tmp_path / "logs"))
    folder = preprocess(home)["folder"]
    stats = json.loads((Path(folder) / "stats.json").read_text())["channels"]
    assert stats["pos_x"]["std"] == 1.0 and stats["pos_x"]["measured_std"] == 0.0
    assert "measured_std" not in stats["force_z"]
    res = runner.invoke(app, ["--home", str(home), "blocks", "show", "d@v1"])
    assert res.exit_code == 0 and "* constant (pos_x" in res.output and "divides by 1" in res.output


def test_help_shows_no_value_for_a_flag_and_the_element_of_a_repeatable_option():
    res = runner.invoke(app, ["eval", "--help"], env={"COLUMNS": "200", "TERM": "dumb"})
    assert res.exit_code == 0
    assert "<bool>" not in res.output and "<list[" not in res.output
    assert re.search(r"--mpc\s+<str> \(repeatable\)", res.output)
    res = runner.invoke(app, ["train", "--help"], env={"COLUMNS": "200", "TERM": "dumb"})
    assert re.search(r"--cv\s+Cross-validate", res.output)
