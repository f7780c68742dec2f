"""Links out of an input are refused: a symlink in a run folder or as a bag's storage file would
store a file from elsewhere on the machine (issue 16, defect 5)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from cutlab.errors import InputError
from tests.ingest.test_ros2 import POSE_TOPIC, WRENCH_TOPIC, signal, the_mcap, write_bag

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real-cutting"


@pytest.mark.skipif(not (REAL / "06_05" / "06").exists(), reason="real runs not found")
def test_a_link_in_a_run_folder_to_a_file_elsewhere_is_refused(tmp_path):
    from cutlab.ingest.rostopic_csv import read_run

    run = tmp_path / "06_05" / "06"
    shutil.copytree(REAL / "06_05" / "06", run)
    read_run(run, None, object_name="carrot")  # the copy reads
    secret = tmp_path / "secret.txt"
    secret.write_text("not a robot log\n")
    (run / "notes.txt").symlink_to(secret)
    with pytest.raises(InputError, match="outside the run folder") as info:
        read_run(run, None, object_name="carrot")
    assert "notes.txt" in str(info.value)
    (run / "notes.txt").unlink()
    (run / "notes.txt").symlink_to(run / "forces.txt")  # a link inside the run is fine
    read_run(run, None, object_name="carrot")


def test_a_bag_storage_file_that_links_out_of_the_bag_is_refused(tmp_path):
    from cutlab.ingest.ros2 import read_ros2

    bag = write_bag(tmp_path / "cut_run", _signals())
    read_ros2(bag, None, object_name="potato")
    storage = the_mcap(bag)
    elsewhere = tmp_path / "elsewhere.mcap"
    shutil.move(storage, elsewhere)
    storage.symlink_to(elsewhere)
    with pytest.raises(InputError, match="outside the bag"):
        read_ros2(bag, None, object_name="potato")


def _signals():
    return [signal(WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", 250.0, 6, seed=1),
            signal(POSE_TOPIC, "geometry_msgs/msg/PoseStamped", 125.0, 7, seed=2)]


def test_a_link_met_in_a_searched_folder_is_refused_and_a_fifo_never_opened(tmp_path):
    """issue 32 items 6 and 9: a FIFO named x.mcap made ingest block forever; an MCAP reached through
    a link inside an ingested tree was stored (links inside bags and run folders are refused)."""
    import json
    import os

    from typer.testing import CliRunner

    from cutlab.cli import app
    from tests.ingest.test_ros1 import write_bag as write_ros1_bag

    runner = CliRunner()
    real = write_ros1_bag(tmp_path / "real.bag")
    tree = tmp_path / "tree"
    tree.mkdir()
    (tree / "linked.bag").symlink_to(real)
    os.mkfifo(tree / "x.mcap")
    res = runner.invoke(app, ["--json", "--home", str(tmp_path / "home"), "ingest", str(tree)])
    assert res.exit_code == 2, res.output
    rows = {Path(r["path"]).name: r for r in json.loads(res.stdout)["files"]}
    assert rows["linked.bag"]["status"] == "rejected" and "symbolic link" in rows["linked.bag"]["reason"]
    assert rows["x.mcap"]["status"] == "rejected" and "not a regular file" in rows["x.mcap"]["reason"]
    res = runner.invoke(app, ["--home", str(tmp_path / "home"), "ingest", str(tree / "x.mcap")])
    assert res.exit_code == 2 and "not a regular file" in res.stderr
    res = runner.invoke(app, ["--home", str(tmp_path / "home"), "ingest", str(tree / "linked.bag"),
                              "--object", "potato"])
    assert res.exit_code == 0, res.output  # named on the command line, a link is the user's choice
