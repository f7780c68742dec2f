"""``cutlab export lerobot`` on the 34 real runs: LeRobot v3.0's layout, features, per-episode frame
counts, and frame values equal to the trials' resampled samples (read back with pyarrow)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.export.lerobot import LeRobotExportConfig, export_lerobot, feature_stats
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.preprocess.resample import grid_samples, overlap, resample
from cutlab.store.trials import TrialStore

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real-cutting"
runner = CliRunner()
FPS = 100


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    if not REAL.exists():
        pytest.skip(f"real runs not found at {REAL}")
    home = tmp_path_factory.mktemp("home")
    runs = sorted(str(p) for day in ("06_05", "12_05") for p in (REAL / day).iterdir() if p.is_dir())
    res = runner.invoke(app, ["--home", str(home), "ingest", *runs, "--descriptions",
                              str(REAL / "descriptions.csv")])
    assert res.exit_code == 0, res.output
    # All 34, the run whose class the descriptions do not give as "unknown".
    res = runner.invoke(app, ["--home", str(home), "dataset", "create", "real", "--include-unknown"])
    assert res.exit_code == 0, res.output
    out = home / "lerobot-real"
    res = runner.invoke(app, ["--home", str(home), "--json", "export", "lerobot", "real@v1", str(out)])
    assert res.exit_code == 0, res.output
    return home, out, json.loads(res.stdout)


def _trials(home):
    with TrialStore(Home(home), read_only=True) as store:
        ids = sorted(store.catalog.version_trials("real", 1))
        objects = store.catalog.version_objects("real", 1)
        return [(t, objects[t], read_log(store.path_of(t))) for t in ids]


def test_layout_and_info(exported):
    _, out, result = exported
    assert result["status"] == "written" and result["episodes"] == 34
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        "data/chunk-000/file-000.parquet", "meta/cutlab.json", "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json", "meta/stats.json", "meta/tasks.parquet"]
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == FPS and isinstance(info["fps"], int)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] is None and info["robot_type"] == "yumi"
    assert (info["chunks_size"], info["data_files_size_in_mb"]) == (1000, 100)
    assert info["total_episodes"] == 34 and info["splits"] == {"train": "0:34"}
    feats = info["features"]
    assert feats["observation.state"] == {"dtype": "float32", "shape": [6],
                                          "names": ["x", "y", "z", "f_x", "f_y", "f_z"]}
    assert feats["action"] == {"dtype": "float32", "shape": [3], "names": ["f_r_x", "f_r_y", "f_r_z"]}
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert feats[name]["shape"] == [1] and feats[name]["names"] is None
    data = pq.read_table(out / "data/chunk-000/file-000.parquet")
    assert set(data.column_names) == set(feats)
    assert data.schema.field("observation.state").type.list_size == 6
    assert str(data.schema.field("observation.state").type.value_type) == "float"
    assert info["total_frames"] == data.num_rows
    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks["task_index"]) == list(range(len(tasks)))
    assert set(tasks.index) == {"carrot", "potato", "unknown"} and info["total_tasks"] == 3


def test_episodes_are_the_trials_resampled(exported):
    home, out, _ = exported
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pandas()
    tasks = pd.read_parquet(out / "meta/tasks.parquet")["task_index"].to_dict()
    trials = _trials(home)
    assert [e["cutlab/trial_id"] for e in episodes] == [t for t, _, _ in trials]
    start = 0
    for e, (_, obj, log) in zip(episodes, trials, strict=True):
        n = grid_samples(*overlap(log), FPS)
        assert e["length"] == n and e["tasks"] == [obj] and e["cutlab/object"] == obj
        assert (e["dataset_from_index"], e["dataset_to_index"]) == (start, start + n)
        assert (e["data/chunk_index"], e["data/file_index"]) == (0, 0)
        rows = data.iloc[start:start + n]
        assert (rows["episode_index"] == e["episode_index"]).all()
        assert (rows["task_index"] == tasks[obj]).all()
        assert list(rows["frame_index"]) == list(range(n))
        assert list(rows["index"]) == list(range(start, start + n))
        np.testing.assert_allclose(rows["timestamp"].to_numpy(), np.arange(n) / FPS, atol=1e-6)
        r = resample(log, FPS)
        state = np.stack(rows["observation.state"].to_numpy())
        action = np.stack(rows["action"].to_numpy())
        np.testing.assert_array_equal(state, np.concatenate([r.position, r.force], axis=1).astype(np.float32))
        np.testing.assert_array_equal(action, r.reference_force.astype(np.float32))
        assert e["stats/observation.state/count"] == [n]
        np.testing.assert_allclose(e["stats/action/mean"], action.astype(np.float64).mean(axis=0), rtol=1e-9)
        start += n


def test_stats_closed_form(exported):
    _, out, _ = exported
    stats = json.loads((out / "meta/stats.json").read_text())
    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pandas()
    state = np.stack(data["observation.state"].to_numpy()).astype(np.float64)
    s = stats["observation.state"]
    assert s["count"] == [len(data)]
    np.testing.assert_allclose(s["mean"], state.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(s["std"], state.std(axis=0), rtol=1e-12)
    np.testing.assert_allclose(s["q50"], np.median(state, axis=0), rtol=1e-12)
    assert set(s) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    assert stats["frame_index"]["min"] == [0.0]
    # Closed form: 0..n-1 has mean (n-1)/2 and population std sqrt((n^2-1)/12).
    one = feature_stats(np.arange(5.0)[:, None])
    assert one["mean"] == [2.0] and one["std"] == pytest.approx([np.sqrt(2.0)]) and one["q50"] == [2.0]


def test_again_is_a_no_op_and_other_folders_are_refused(exported, tmp_path):
    home, out, _ = exported
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    res = runner.invoke(app, ["--home", str(home), "--json", "export", "lerobot", "real@v1", str(out)])
    assert res.exit_code == 0 and json.loads(res.stdout)["status"] == "exists"
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    res = runner.invoke(app, ["--home", str(home), "export", "lerobot", "real@v1", str(mine)])
    assert res.exit_code == 2 and "mine" in res.output and "nothing there is touched" in res.output
    assert (mine / "notes.txt").read_text() == "keep me"
    res = runner.invoke(app, ["--home", str(home), "export", "lerobot", "real@v1", str(tmp_path / "f"),
                              "--fps", "1000"])
    assert res.exit_code == 2 and "--fps" in res.output and "above what trial" in res.output
    for place in ("/proc/x", "/dev/null/x"):  # no folder can be made there: said before any trial is read
        res = runner.invoke(app, ["--home", str(home), "export", "lerobot", "real@v1", place])
        assert res.exit_code == 2 and f"{place}: cannot write the export there" in res.output
        assert "reading trials" not in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["--home", str(home), "export", "lerobot", "nope@v1", str(tmp_path / "g")])
    assert res.exit_code == 2 and "nope" in res.output
    assert not list(tmp_path.glob(".*tmp*"))


def test_data_files_roll_over_without_splitting_an_episode(exported, tmp_path):
    home, _, _ = exported
    out = tmp_path / "small-files"
    cfg = LeRobotExportConfig("real@v1", out, fps=50, data_file_mb=0.2, chunks_size=2)
    done = export_lerobot(Home(home), cfg)
    assert done.data_files > 2
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    for e in episodes:
        path = out / f"data/chunk-{e['data/chunk_index']:03d}/file-{e['data/file_index']:03d}.parquet"
        rows = pq.read_table(path).to_pandas()
        mine = rows[rows["episode_index"] == e["episode_index"]]
        assert len(mine) == e["length"]
        assert list(mine["index"]) == list(range(e["dataset_from_index"], e["dataset_to_index"]))
    assert {e["data/file_index"] for e in episodes} <= {0, 1}  # chunks of two files
    assert max(e["data/chunk_index"] for e in episodes) >= 1
    assert sum(pq.read_metadata(p).num_rows for p in out.glob("data/*/*.parquet")) == done.frames


def test_a_trial_without_action_is_refused_or_left_out(exported, tmp_path):
    """A ROS 2 bag that records no reference force has no action: named, never silently dropped."""
    from cutlab.logs.trial_mcap import write_log

    home, _, _ = exported
    (tid, _, log) = _trials(home)[0]
    del log.series["reference_force"]
    bag = tmp_path / "no-action.mcap"
    write_log(bag, log)
    res = runner.invoke(app, ["--home", str(home), "--json", "ingest", str(bag)])
    assert res.exit_code == 0, res.output
    obj = json.loads(res.stdout)["files"][0]["object"]
    res = runner.invoke(app, ["--home", str(home), "dataset", "create", "mixed", "--object", obj])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["--home", str(home), "export", "lerobot", "mixed", str(tmp_path / "a")])
    assert res.exit_code == 2 and "no logged reference force" in res.output
    assert "--skip-no-action" in res.output
    assert not (tmp_path / "a").exists()
    res = runner.invoke(app, ["--home", str(home), "--json", "export", "lerobot", "mixed",
                              str(tmp_path / "b"), "--skip-no-action"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert len(out["skipped"]) == 1 and out["skipped"][0] != tid
    assert json.loads((tmp_path / "b/meta/cutlab.json").read_text())["skipped"] == out["skipped"]
    with TrialStore(Home(home), read_only=True) as store:
        assert out["episodes"] == len(store.catalog.version_trials("mixed", 1)) - 1  # the real runs
