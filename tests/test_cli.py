"""The command line: global options, exit codes, JSON results, and the rig's trial log."""

from __future__ import annotations

import json

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from cutlab import __version__
from cutlab.cli import app
from cutlab.logs.trial_mcap import read_trial
from cutlab.rig.objects import BUILTIN_NAMES

runner = CliRunner()


def test_version():
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and __version__ in res.output


def test_objects_list_and_show_json():
    res = runner.invoke(app, ["--json", "objects", "list"])
    assert res.exit_code == 0
    names = [o["name"] for o in json.loads(res.stdout)["objects"]]
    assert names == list(BUILTIN_NAMES)
    res = runner.invoke(app, ["--json", "objects", "show", "carrot"])
    data = json.loads(res.stdout)
    assert [layer["name"] for layer in data["layers"]] == ["skin", "flesh", "core"]
    res = runner.invoke(app, ["objects", "show", "carrot"])
    assert "toughness" in res.output and "J/m^2" in res.output


def test_unknown_object_and_bad_param_exit_2():
    res = runner.invoke(app, ["rig", "run", "--object", "durian"])
    assert res.exit_code == 2 and "unknown object 'durian'" in res.stderr
    res = runner.invoke(app, ["rig", "run", "--object", "cake", "--param", "robot.nope=1"])
    assert res.exit_code == 2 and "robot.nope" in res.stderr
    res = runner.invoke(app, ["rig", "run", "--object", "cake", "--param", "time_limit"])
    assert res.exit_code == 2 and "KEY=VALUE" in res.stderr
    res = runner.invoke(app, ["rig", "run", "--object", "cake", "--param", "controller.descent=zigzag"])
    assert res.exit_code == 2 and "controller.descent" in res.stderr
    res = runner.invoke(app, ["rig", "run", "--object", "cake", "--param", "physics_rate=950"])
    assert res.exit_code == 2 and "multiple of" in res.stderr


def test_malformed_objects_file_exits_2_naming_file_and_field(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('name = "plum"\n[shape]\nkind = "circle"\nwidth = 0.04\nheight = 0.04\n'
                 '[[layers]]\nname = "flesh"\nrho_inner = 0.0\ntoughness = "hard"\n')
    for args in (["objects", "list"], ["rig", "run", "--object", "plum"]):
        res = runner.invoke(app, [*args, "--objects-file", str(f)])
        assert res.exit_code == 2
        assert str(f) in res.stderr and "layers[0].toughness" in res.stderr
        assert "Traceback" not in res.output


def test_rig_run_json_outcome_and_log_reads_back_with_the_official_readers(tmp_path):
    log = tmp_path / "trial.mcap"
    res = runner.invoke(app, ["--json", "rig", "run", "--object", "cucumber", "--seed", "2",
                              "--param", "time_limit=6", "--param", "controller.k_a=0.008",
                              "--log", str(log)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    for key in ("object", "seed", "completed", "outcome", "cut_time_s", "cutting_rate_mm_s",
                "peak_force_n", "protective_stops", "sim_time_s", "wall_time_s"):
        assert key in out
    assert out["object"] == "cucumber" and out["seed"] == 2 and out["outcome"] == "time_limit"
    assert out["sim_time_s"] > 0 and out["wall_time_s"] > 0

    record, attachments = read_trial(log)
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        wrench, pose = [], []
        topics = set()
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            topics.add(channel.topic)
            if channel.topic == "/cutlab/wrench":
                wrench.append([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z])
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == message.log_time
            elif channel.topic == "/cutlab/ee_pose":
                pose.append([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        atts = {a.name: a.data for a in reader.iter_attachments()}
    assert {"/cutlab/ee_pose", "/cutlab/wrench", "/cutlab/reference_force", "/cutlab/cmd_vel",
            "/cutlab/desired_pose", "/cutlab/sim/cut_depth"} <= topics
    assert np.array_equal(np.array(wrench), record.force)
    assert np.array_equal(np.array(pose), record.position)
    trial_meta = meta["cutlab.trial"]
    assert json.loads(trial_meta["seed"]) == 2 and json.loads(trial_meta["source"]) == "sim"
    assert json.loads(trial_meta["controller"])["params"]["k_a"] == 0.008
    assert json.loads(trial_meta["outcome"])["outcome"] == "time_limit"
    assert atts["rig.xml"].decode().startswith('<mujoco model="cutlab_rig">')
    assert attachments["rig.xml"] == atts["rig.xml"]


def test_a_bad_config_value_names_the_option_that_set_it(tmp_path):
    """The flag is found from the command's own options (its parameter named like the key), or from
    the KEY=VALUE option that set the key's section: no table of keys to flags to keep. An option
    that is the key takes its place in the message, the key in brackets after (issue 31: flags in a
    user's words); an option of KEY=VALUE items is named beside the key."""
    out = str(tmp_path / "out")
    cases = [
        (["eval", "--run", "r", "--tuning-candidates", "0"], "tuning.candidates", "--tuning-candidates"),
        (["collect", "--objects", "cake", "--trials-per-object", "0", "--out", out],
         "collect.trials_per_object", "--trials-per-object"),
        (["collect", "--objects", "cake", "--trials-per-object", "1", "--out", out, "--param", "bogus=1"],
         "rig.bogus", "--param KEY=VALUE"),
        (["collect", "--objects", "cake", "--trials-per-object", "1", "--out", out, "--range", "k_a=2:1"],
         "collect.range.k_a", "--range KEY=VALUE"),
        (["rig", "run", "--object", "cake", "--param", "controller.bogus=1"], "controller.bogus",
         "--param controller.KEY=VALUE"),
        (["eval", "--run", "r", "--mpc", "samples=abc"], "mpc.samples", "--mpc KEY=VALUE"),
        (["preprocess", "x@v1"], "home", "--home"),  # a root option
        (["improve", "--run", "r", "--trials", "0"], "flywheel.eval_trials", "--trials"),
    ]
    for args, key, flag in cases:
        res = runner.invoke(app, ["--home", str(tmp_path), *args])
        assert res.exit_code == 2, (args, res.output)
        if "KEY=VALUE" in flag:
            assert f"error: {key}" in res.stderr and f"(set by {flag})" in res.stderr, (args, res.stderr)
        else:
            assert f"error: {flag}" in res.stderr and f"({key})" in res.stderr, (args, res.stderr)
