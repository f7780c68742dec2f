"""``cutlab ingest``: canonical and foreign logs, bad input, idempotence, concurrency, kills."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from tests.store.fixtures import foreign_mcap, sim_trial, store_state

runner = CliRunner()


def _ingest(home: Path, *args: str):
    return runner.invoke(app, ["--json", "--home", str(home), "ingest", *args])


@pytest.fixture(scope="module")
def sim_logs(tmp_path_factory) -> list[Path]:
    d = tmp_path_factory.mktemp("sim")
    return [sim_trial(d / f"t{i}.mcap", name, seed=i) for i, name in enumerate(["cake", "carrot"])]


def test_canonical_logs_ingest_once_and_list(tmp_path, sim_logs):
    res = _ingest(tmp_path, *map(str, sim_logs))
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["added"] == 2 and out["rejected"] == 0
    again = json.loads(_ingest(tmp_path, *map(str, sim_logs)).stdout)
    assert again["added"] == 0 and again["duplicate"] == 2  # idempotent
    listed = json.loads(runner.invoke(app, ["--json", "--home", str(tmp_path), "trials", "list"]).stdout)
    assert sorted(t["object"] for t in listed["trials"]) == ["cake", "carrot"]
    assert all(t["source"] == "sim" and t["controller"] == "fixed" for t in listed["trials"])
    cake = runner.invoke(app, ["--json", "--home", str(tmp_path), "trials", "list", "--object", "cake"])
    (row,) = json.loads(cake.stdout)["trials"]
    shown = json.loads(runner.invoke(app, ["--json", "--home", str(tmp_path), "trials", "show",
                                           row["id"][:10]]).stdout)
    assert shown["id"] == row["id"] and shown["topics"]["wrench"]["rate_hz"] == pytest.approx(100.0)
    assert "outcome" in shown["metadata"]
    ver = runner.invoke(app, ["--json", "--home", str(tmp_path), "trials", "verify"])
    assert ver.exit_code == 0 and json.loads(ver.stdout)["ok"] == 2


def test_foreign_ros2_mcap_ingests_with_auto_detected_topics(tmp_path):
    f = foreign_mcap(tmp_path / "robot.mcap")
    res = _ingest(tmp_path / "home", str(f), "--object", "potato")
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)["files"]
    assert row["status"] == "added" and row["object"] == "potato" and row["samples"] == 200


BAD = {
    "truncated": "truncat",
    "not_mcap": "not an mcap",
    "missing_role": "missing role 'wrench'",
    "nan": "nan",
    "non_monotonic": "monotonic",
    "unknown_format": "unknown format",
}


def _bad_input(kind: str, d: Path, good: Path) -> Path:
    if kind == "truncated":
        p = d / "truncated.mcap"
        data = good.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    elif kind == "not_mcap":
        p = d / "junk.mcap"
        p.write_bytes(b"this is not an mcap file" * 40)
    elif kind == "missing_role":
        p = foreign_mcap(d / "nowrench.mcap", wrench=False)
    elif kind == "nan":
        p = foreign_mcap(d / "nan.mcap", nan_at=17)
    elif kind == "non_monotonic":
        p = foreign_mcap(d / "swap.mcap", swap_at=42)
    else:
        p = d / "notes.txt"
        p.write_text("forces, maybe")
    return p


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_input_exits_2_names_file_and_reason_and_leaves_store_unchanged(tmp_path, sim_logs, kind):
    home = tmp_path / "home"
    assert _ingest(home, str(sim_logs[0])).exit_code == 0
    before = store_state(home)
    bad = _bad_input(kind, tmp_path, sim_logs[0])
    res = _ingest(home, str(bad), str(sim_logs[1]))  # the good file in the same call still goes in
    assert res.exit_code == 2
    lines = [line for line in res.stderr.splitlines() if line.startswith("rejected")]
    assert len(lines) == 1 and str(bad) in lines[0] and BAD[kind] in lines[0].lower()
    assert "Traceback" not in res.output
    out = json.loads(res.stdout)
    assert out["rejected"] == 1 and out["added"] == 1
    after = store_state(home)
    assert set(before[0]) < set(after[0]) and len(after[0]) == len(before[0]) + 1
    assert len(after[1]) == len(before[1]) + 1  # only the good file's trial was added
    assert not list((home / "datasets" / "trials" / ".tmp").iterdir())


def test_two_ingests_at_once_leave_a_consistent_catalog(tmp_path, sim_logs):
    home = tmp_path / "home"
    cmd = [sys.executable, "-m", "cutlab.cli", "--home", str(home), "ingest", *map(str, sim_logs)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(3)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()
    rows, files = store_state(home)
    assert len(rows) == 2 and len(files) == 2
    ver = runner.invoke(app, ["--json", "--home", str(home), "trials", "verify"])
    assert ver.exit_code == 0 and json.loads(ver.stdout)["healthy"]


def _kill_when(cmd, env, ready, timeout=60.0) -> bool:
    """Start ``cmd``, SIGKILL it as soon as ``ready()`` holds; False if it finished first."""
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        while p.poll() is None and time.monotonic() - t0 < timeout:
            if ready():
                p.send_signal(signal.SIGKILL)
                p.wait()
                return True
            time.sleep(0.002)
        return False
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def _check_whole(home: Path) -> int:
    rows, files = store_state(home)
    # Never a catalog row without its file; every stored file is whole.
    assert {r[0] for r in rows} <= {f.removesuffix(".mcap") for f in files}
    ver = runner.invoke(app, ["--json", "--home", str(home), "trials", "verify"])
    assert ver.exit_code == 0, ver.output
    report = json.loads(ver.stdout)
    assert not report["mismatched"] and not report["missing"]
    return len(rows)


def test_sigkill_mid_ingest_leaves_whole_trials_only(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    n_files = 24
    for i in range(n_files):
        foreign_mcap(src / f"run{i:02d}.mcap", n=4000, t0_ns=1_600_000_000_000_000_000 + i)
    home = tmp_path / "home"
    cmd = [sys.executable, "-m", "cutlab.cli", "--home", str(home), "ingest", str(src),
           "--object", "potato"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    scratch = home / "datasets" / "trials" / ".tmp"
    # Killed while a trial file is being written ...
    assert _kill_when(cmd, env, lambda: scratch.exists() and any(scratch.glob("*.part"))), \
        "the ingest finished before a temporary file was seen"
    first = _check_whole(home)
    # ... and after some trials are committed (a second process that resumes the work).
    assert _kill_when(cmd, env, lambda: len(store_state(home)[0]) >= first + 2), \
        "the ingest finished before two more trials were committed"
    assert 0 < _check_whole(home) < n_files
    res = _ingest(home, str(src), "--object", "potato")
    assert res.exit_code == 0
    assert _check_whole(home) == n_files
    assert not list(scratch.glob("*.part"))  # the killed processes' temporaries are gone


def test_rosbags_bag_ingests_with_a_topic_map_file_and_without(tmp_path):
    from tests.ingest.test_ros2 import POSE_TOPIC, WRENCH_TOPIC, signal, write_bag

    sigs = [signal(WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", 250.0, 6, seed=1),
            signal(POSE_TOPIC, "geometry_msgs/msg/PoseStamped", 125.0, 7, seed=2)]
    bag = write_bag(tmp_path / "cut_run", sigs)
    tmap = tmp_path / "topics.toml"
    tmap.write_text(f'wrench = "{WRENCH_TOPIC}"\nee_pose = "{POSE_TOPIC}"\n')
    with_map = _ingest(tmp_path / "a", str(bag), "--topic-map", str(tmap), "--object", "potato")
    without = _ingest(tmp_path / "b", str(bag), "--object", "potato")
    flags = _ingest(tmp_path / "c", str(bag), "--wrench-topic", WRENCH_TOPIC, "--pose-topic",
                    POSE_TOPIC, "--object", "potato")
    ids = set()
    for res in (with_map, without, flags):
        assert res.exit_code == 0, res.output
        (row,) = json.loads(res.stdout)["files"]
        assert row["status"] == "added" and row["kind"] == "rosbag2"
        assert row["samples"] == len(sigs[0].stamps)
        ids.add(row["trial_id"])
    assert len(ids) == 1  # the same recording, the same canonical trial
    shown = json.loads(runner.invoke(app, ["--json", "--home", str(tmp_path / "a"), "trials", "show",
                                           ids.pop()[:8]]).stdout)
    assert shown["topics"]["wrench"]["rate_hz"] == pytest.approx(250.0, rel=0.01)
    assert shown["topics"]["ee_pose"]["rate_hz"] == pytest.approx(125.0, rel=0.01)
    bad_map = tmp_path / "bad.toml"
    bad_map.write_text('force = "/x"\n')
    res = _ingest(tmp_path / "d", str(bag), "--topic-map", str(bad_map))
    assert res.exit_code == 2 and "unknown role 'force'" in res.stderr


def test_re_ingesting_with_another_label_warns_and_changes_nothing(tmp_path):
    """A stored bag ingested again with another --object keeps its label, and says so (issue 16,
    defect 12)."""
    f = foreign_mcap(tmp_path / "robot.mcap")
    home = tmp_path / "home"
    assert _ingest(home, str(f), "--object", "potato").exit_code == 0
    res = _ingest(home, str(f), "--object", "carrot")
    assert res.exit_code == 0, res.output
    (row,) = json.loads(res.stdout)["files"]
    assert row["status"] == "duplicate" and row["object"] == "potato"
    assert "already stored as 'potato'" in row["warning"] and "'carrot'" in row["warning"]
    assert "already stored as 'potato'" in res.stderr
    same = _ingest(home, str(f), "--object", "potato")
    assert json.loads(same.stdout)["files"][0].get("warning") is None  # the same label: no warning
