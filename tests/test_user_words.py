"""Messages in a user's words (issue 31 item 9): each message a new user met, checked."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.errors import InputError

runner = CliRunner()


def test_an_unknown_object_warning_names_the_input(tmp_path):
    from tests.ingest.test_ros1 import write_bag

    bag = write_bag(tmp_path / "lab_run.bag")
    res = runner.invoke(app, ["--home", str(tmp_path / "home"), "ingest", str(bag)])
    assert res.exit_code == 0, res.output
    assert f"warning: {bag}: " in res.stderr and "stored as 'unknown'" in res.stderr


def test_the_default_flywheel_id_has_no_doubled_word():
    from cutlab.workflows.improve import FlywheelConfig, flywheel_id

    default = flywheel_id(FlywheelConfig(run="r"))
    assert default.startswith("flywheel-") and "flywheel-flywheel" not in default
    assert flywheel_id(FlywheelConfig(run="r", name="own")).startswith("flywheel-own-")


def test_a_missing_field_is_named_without_python_words(tmp_path):
    from cutlab.model.package import ModelPackage

    with pytest.raises(InputError, match=r"model.json: malformed \(no 'stage', .*'stats', 'code_version'\)") \
            as caught:
        ModelPackage.from_dict({"format": ModelPackage.FORMAT, "run_id": "r"}, "model.json")
    assert "__init__" not in str(caught.value) and "positional" not in str(caught.value)


def test_a_flag_is_named_as_a_flag(tmp_path):
    res = runner.invoke(app, ["--json", "--home", str(tmp_path), "eval", "--run", "r", "--trials", "0"])
    assert res.exit_code == 2
    assert json.loads(res.stdout)["error"].startswith("--trials = 0")
