"""Force-only trials (issue 29 item 3): a log with a wrist wrench and no pose is stored with
``--force-only``, marked as such, viewable; every command that needs positions refuses it by name."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.errors import InputError
from cutlab.ingest.ros1 import read_ros1
from cutlab.ingest.validate import validate_log
from cutlab.logs.trial_mcap import read_log
from tests.ingest.test_ros1 import N, _expected, write_bag

runner = CliRunner()


def test_a_bag_without_a_pose_is_refused_unless_asked_and_then_marked(tmp_path):
    bag = write_bag(tmp_path / "ati.bag", pose="none")
    with pytest.raises(InputError, match=r"missing role 'ee_pose'.*--force-only"):
        read_ros1(bag)
    log = read_ros1(bag, force_only=True, object_name="potato")
    assert log.force_only and "ee_pose" not in log.series
    np.testing.assert_array_equal(log.series["wrench"].values, _expected()[0])
    validate_log(log, "ati.bag")
    with pytest.raises(InputError, match=r"force-only trial.*preprocessing needs"):
        log.require_pose("trial x", "preprocessing")
    # The mark is what makes a missing pose legal: the same log without it is not a trial.
    unmarked = type(log)(series=dict(log.series), metadata={k: v for k, v in log.metadata.items()
                                                            if k != "pose"})
    with pytest.raises(InputError, match="missing role 'ee_pose'"):
        validate_log(unmarked, "ati.bag")


def test_force_only_with_a_pose_source_is_a_contradiction(tmp_path):
    bag = write_bag(tmp_path / "both.bag", pose="tf")
    res = runner.invoke(app, ["--home", str(tmp_path / "home"), "ingest", str(bag), "--force-only",
                              "--tf", "base:tool"])
    assert res.exit_code == 2 and "without a pose" in res.stderr, res.output


def test_a_force_only_trial_is_stored_shown_viewed_and_refused_by_preprocess(tmp_path):
    from tests.viz.test_recording import verify_recording

    home = tmp_path / "home"
    bag = write_bag(tmp_path / "ati.bag", pose="none")
    res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(bag), "--force-only",
                              "--object", "potato"])
    assert res.exit_code == 0, res.output
    trial = json.loads(res.stdout)["files"][0]["trial_id"]
    res = runner.invoke(app, ["--home", str(home), "trials", "show", trial[:12]])
    assert res.exit_code == 0 and "force only: no pose recorded" in res.stdout, res.output
    stored = read_log(home / "datasets" / "trials" / trial[:2] / f"{trial}.mcap")
    assert stored.force_only and len(stored.series["wrench"]) == N
    out = tmp_path / "ati.rrd"
    res = runner.invoke(app, ["--home", str(home), "view", trial[:12], "--save", str(out)])
    assert res.exit_code == 0, res.output
    verify_recording(out)
    res = runner.invoke(app, ["--home", str(home), "dataset", "create", "ft", "--object", "potato"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["--home", str(home), "preprocess", "ft@v1", "--block-size", "5",
                              "--rate", "50", "--input", "measured_force"])
    assert res.exit_code == 2, res.output
    assert f"trial {trial}: a force-only trial (no pose recorded)" in res.stderr
    assert "--exclude" in res.stderr
