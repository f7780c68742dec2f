"""Nothing is skipped in silence (issue 29 item 4): every file met in a folder is ingested, rejected
with why, or listed as ignored; an ingest that stores nothing exits 2."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cutlab.cli import app
from tests.ingest.test_ros1 import write_bag

runner = CliRunner()


def _ingest(home, *paths):
    return runner.invoke(app, ["--json", "--home", str(home), "ingest", *map(str, paths),
                               "--object", "potato"])


def test_a_db3_without_its_metadata_is_rejected_with_what_to_do(tmp_path):
    bag = tmp_path / "src" / "bag"
    bag.mkdir(parents=True)
    (bag / "bag_0.db3").write_bytes(b"SQLite format 3\x00")
    res = _ingest(tmp_path / "home", tmp_path / "src")
    assert res.exit_code == 2
    out = json.loads(res.stdout)
    assert out["rejected"] == 1 and out["added"] == 0
    (row,) = out["files"]
    assert row["path"].endswith("bag_0.db3") and "metadata.yaml" in row["reason"]
    assert "bag_0.db3" in res.stderr and "ros2 bag reindex" in res.stderr


def test_a_folder_of_other_files_lists_each_and_fails(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "notes.txt").write_text("not a recording")
    (data / "plot.png").write_bytes(b"\x89PNG")
    (data / ".hidden").write_text("passed over: a dotfile")
    res = _ingest(tmp_path / "home", data)
    assert res.exit_code == 2
    out = json.loads(res.stdout)
    assert out["ignored"] == 2 and out["added"] == out["rejected"] == 0
    assert sorted(r["path"].rsplit("/", 1)[1] for r in out["files"]) == ["notes.txt", "plot.png"]
    assert "ignored" in res.stderr and "notes.txt" in res.stderr and "nothing to ingest" in res.stderr


def test_an_empty_folder_is_rejected(tmp_path):
    (tmp_path / "empty").mkdir()
    res = _ingest(tmp_path / "home", tmp_path / "empty")
    assert res.exit_code == 2 and "an empty folder" in res.stderr


def test_recordings_beside_other_files_ingest_and_the_rest_is_listed(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    write_bag(data / "run.bag")
    (data / "README.md").write_text("# my bags")
    (data / "run.bag.active").write_bytes(b"#ROSBAG V2.0\n")
    res = _ingest(tmp_path / "home", data)
    out = json.loads(res.stdout)
    assert out["added"] == 1 and out["ignored"] == 1 and out["rejected"] == 1
    assert res.exit_code == 2  # something could not be read: the exit says so
    active = next(r for r in out["files"] if r["path"].endswith(".active"))
    assert "unfinished recording" in active["reason"]
    res = _ingest(tmp_path / "home", data / "run.bag")  # the same bag again: stored already, exit 0
    assert res.exit_code == 0 and json.loads(res.stdout)["duplicate"] == 1
