"""``cutlab export rosbag2`` (issue 29 item 11): one bag per trial, read back by rosbags with the
standard messages, and re-ingested to the same values bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.logs.trial_mcap import read_log

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real-cutting"
runner = CliRunner()


def _trial_path(home: Path, trial: str) -> Path:
    return home / "datasets" / "trials" / trial[:2] / f"{trial}.mcap"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A store of two real runs and a simulated trial (which logs all five roles), exported."""
    if not REAL.exists():
        pytest.skip(f"real runs not found at {REAL}")
    tmp = tmp_path_factory.mktemp("bags")
    home = tmp / "home"
    sim = tmp / "sim.mcap"
    res = runner.invoke(app, ["rig", "run", "--object", "cucumber", "--param", "time_limit=1.0", "--log",
                              str(sim)])
    assert res.exit_code == 0, res.output
    runs = [str(REAL / "06_05" / "12"), str(REAL / "12_05" / "03")]
    for args in ([str(sim)], [*runs, "--descriptions", str(REAL / "descriptions.csv")]):
        res = runner.invoke(app, ["--home", str(home), "ingest", *args])
        assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["--home", str(home), "dataset", "create", "mixed"])
    assert res.exit_code == 0, res.output
    out = tmp / "bags"
    res = runner.invoke(app, ["--json", "--home", str(home), "export", "rosbag2", "mixed@v1", str(out)])
    assert res.exit_code == 0, res.output
    return home, out, json.loads(res.stdout)


def test_each_trial_is_a_bag_of_standard_messages(exported):
    from rosbags.highlevel import AnyReader

    home, out, result = exported
    assert result["status"] == "written" and len(result["bags"]) == 3
    for trial, bag in result["bags"].items():
        assert bag == trial[:12] and (out / bag / "metadata.yaml").is_file()
        log = read_log(_trial_path(home, trial))
        with AnyReader([out / bag]) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            assert types["/cutlab/wrench"] == "geometry_msgs/msg/WrenchStamped"
            assert types["/cutlab/ee_pose"] == "geometry_msgs/msg/PoseStamped"
            assert types["/tf"] == "tf2_msgs/msg/TFMessage"
            conn = next(c for c in reader.connections if c.topic == "/cutlab/wrench")
            msgs = [(t, reader.deserialize(raw, conn.msgtype)) for _, t, raw in reader.messages([conn])]
        wrench = log.series["wrench"]
        assert [t for t, _ in msgs] == wrench.t_ns.tolist()  # log time = the sample's time
        m = msgs[7][1]
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == wrench.t_ns[7]
        assert [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] == wrench.values[7, :3].tolist()


def test_bags_ingest_back_to_the_same_values(exported, tmp_path):
    home, out, result = exported
    back = tmp_path / "back"
    res = runner.invoke(app, ["--json", "--home", str(back), "ingest", str(out)])
    assert res.exit_code == 0, res.output
    rows = [r for r in json.loads(res.stdout)["files"] if r["status"] != "ignored"]
    assert len(rows) == 3 and all(r["status"] == "added" for r in rows)
    for row in rows:
        original = next(t for t, bag in result["bags"].items() if row["path"].endswith(bag))
        a, b = read_log(_trial_path(home, original)), read_log(_trial_path(back, row["trial_id"]))
        assert set(b.series) == set(a.series)  # every role, the optional ones by cutlab's topic names
        for role, s in a.series.items():
            assert np.array_equal(b.series[role].t_ns, s.t_ns), role
            assert np.array_equal(b.series[role].values.view(np.uint64), s.values.view(np.uint64)), role
        assert b.metadata["object"] == a.metadata["object"]  # from the bag's custom_data
    assert {"reference_force", "cmd_vel", "desired_pose"} <= {r for row in rows for r in read_log(
        _trial_path(back, row["trial_id"])).series}


def test_export_is_idempotent_and_refuses_a_foreign_folder(exported, tmp_path):
    home, out, _ = exported
    res = runner.invoke(app, ["--json", "--home", str(home), "export", "rosbag2", "mixed@v1", str(out)])
    assert res.exit_code == 0 and json.loads(res.stdout)["status"] == "exists", res.output
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    res = runner.invoke(app, ["--home", str(home), "export", "rosbag2", "mixed@v1", str(other)])
    assert res.exit_code == 2 and "files cutlab did not write" in res.stderr
    assert (other / "notes.txt").read_text() == "mine"
    res = runner.invoke(app, ["--home", str(home), "export", "rosbag2", "mixed@v1", str(tmp_path / "x"),
                              "--storage", "zip"])
    assert res.exit_code == 2 and "mcap, sqlite3" in res.stderr
