"""Preprocessing that fits the data (issue 29 item 7): with its defaults, `cutlab preprocess` on a
store of real bags (pose at 78 Hz, no reference force) chooses the rate and input, says so, and
keeps the choice in the manifest; given options are used as given."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from cutlab.cli import app
from tests.ingest.test_ros2 import POSE_TOPIC, WRENCH_TOPIC, signal, write_bag

runner = CliRunner()


def _store_of_bags(tmp_path, pose_hz=(78.085, 90.0, 125.0)):
    home = tmp_path / "home"
    for i, hz in enumerate(pose_hz):
        bag = write_bag(tmp_path / f"bag{i}", [
            signal(WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", 250.0, 6, seconds=3.0, seed=10 + i),
            signal(POSE_TOPIC, "geometry_msgs/msg/PoseStamped", hz, 7, seconds=3.0, seed=20 + i)])
        res = runner.invoke(app, ["--home", str(home), "ingest", str(bag), "--object", "potato"])
        assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["--home", str(home), "dataset", "create", "bags", "--object", "potato"])
    assert res.exit_code == 0, res.output
    return home


def test_defaults_choose_the_rate_and_input_from_the_trials(tmp_path):
    home = _store_of_bags(tmp_path)
    res = runner.invoke(app, ["--json", "--home", str(home), "preprocess", "bags", "--block-size", "5"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["chosen"]["rate_hz"].startswith("78 Hz, the highest every trial supports")
    assert out["chosen"]["input"].startswith("measured_force: 3 of 3 trials logged no reference force")
    assert "chose --rate 78 Hz" in res.stderr and "chose --input measured_force" in res.stderr
    manifest = json.loads((Path(out["folder"]) / "manifest.json").read_text())
    assert manifest["config"]["rate_hz"] == 78.0 and manifest["config"]["input"] == "measured_force"
    assert manifest["conventions"]["chosen_rate_hz"] == out["chosen"]["rate_hz"]
    # The same choice made explicitly is the same preprocessing (the same folder, reused).
    res = runner.invoke(app, ["--json", "--home", str(home), "preprocess", "bags", "--block-size", "5",
                              "--rate", "78", "--input", "measured_force"])
    assert res.exit_code == 0, res.output
    again = json.loads(res.stdout)
    assert again["status"] == "exists" and again["folder"] == out["folder"] and again["chosen"] == {}


def test_a_given_rate_above_a_trial_is_still_refused_by_name(tmp_path):
    home = _store_of_bags(tmp_path, pose_hz=(78.085,))
    res = runner.invoke(app, ["--home", str(home), "preprocess", "bags", "--rate", "100"])
    assert res.exit_code == 2 and "above what trial" in res.stderr and "78.085 Hz" in res.stderr, res.output
