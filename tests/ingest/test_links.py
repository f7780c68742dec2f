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
