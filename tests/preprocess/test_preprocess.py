"""cutlab preprocess on small sim collections: round trip, leakage, determinism, errors, loader."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from cutlab.cli import app
from cutlab.data import BlockDataset, window_starts
from cutlab.errors import InputError
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.preprocess.blocking import rebuild_positions
from cutlab.preprocess.resample import resample
from cutlab.preprocess.run import clean_stale
from cutlab.preprocess.splits import assign_folds, assign_splits, parse_split
from tests.preprocess.helpers import cli, home_with, make_sim_logs, pre_folders, preprocess, runner


@pytest.fixture(scope="module")
def sim_logs(tmp_path_factory) -> list[Path]:
    return make_sim_logs(tmp_path_factory.mktemp("sim"))


@pytest.fixture(scope="module")
def done(sim_logs, tmp_path_factory) -> tuple[Path, dict]:
    home = home_with(tmp_path_factory.mktemp("home"), sim_logs)
    return home, preprocess(home, "--input", "measured_force")


def _rows(folder: Path, split: str | None = None) -> dict[str, np.ndarray]:
    man = json.loads((folder / "manifest.json").read_text())
    files = [s["file"] for s in man["shards"] if split is None or s["split"] == split]
    import pyarrow as pa

    t = pa.concat_tables([pq.read_table(folder / f) for f in files])
    m = man["config"]["block_size"]
    out = {c: t.column(c).to_numpy() for c in ("trial_id", "block_index", "split", "object", "start_time_ns")}
    for c, w in (("state", 6), ("input", 3), ("state_raw", 6), ("input_raw", 3)):
        out[c] = t.column(c).combine_chunks().values.to_numpy().reshape(-1, m, w)
    return out


def test_layout_manifest_and_stats(done):
    home, summary = done
    folder = Path(summary["folder"])
    assert summary["status"] == "created" and folder.name == f"pre-{summary['config_hash']}"
    assert folder.parent == Home(home).version_dir("d", 1)
    man = json.loads((folder / "manifest.json").read_text())
    assert sorted(man["splits"]) == ["test", "train", "val"]
    assert set(man["versions"]) == {"cutlab", "numpy", "pyarrow", "scikit-learn"}
    assert man["config"]["block_size"] == 10 and man["config"]["rate_hz"] == 100.0
    for s in man["shards"]:
        assert s["file"] == f"{s['split']}-00000.parquet"
        assert pq.ParquetFile(folder / s["file"]).metadata.num_rows == s["rows"]
        assert pq.ParquetFile(folder / s["file"]).metadata.row_group(0).column(0).compression == "ZSTD"
    schema = pq.read_schema(folder / man["shards"][0]["file"])
    assert schema.field("state").type.list_size == 60 and schema.field("input").type.list_size == 30
    # The flat lists' shape and channel names are in the schema itself (issue 18).
    layout = json.loads(schema.metadata[b"cutlab.columns"])
    assert layout["state"]["shape"] == [10, 6] and layout["input_raw"]["shape"] == [10, 3]
    assert layout["state"]["channels"] == ["pos_x", "pos_y", "pos_z", "force_x", "force_y", "force_z"]
    assert layout["input"]["channels"] == ["input_x", "input_y", "input_z"]
    stats = json.loads((folder / "stats.json").read_text())
    ch = stats["channels"]["force_z"]
    assert set(ch) == {"mean", "std", "count", "min", "max", "quantiles"}
    assert set(ch["quantiles"]) == {"q01", "q05", "q50", "q95", "q99"}
    # the potato class has one trial (fewer than the 3 splits): train
    assert [i["split"] for i in man["trials"].values() if i["object"] == "potato"] == ["train"]


def test_no_leakage_and_stats_are_the_train_rows(done):
    _, summary = done
    folder = Path(summary["folder"])
    man = json.loads((folder / "manifest.json").read_text())
    seen: dict[str, str] = {}
    for split in man["splits"]:
        rows = _rows(folder, split)
        assert set(rows["split"]) == {split}
        for t in set(rows["trial_id"]):
            assert seen.setdefault(t, split) == split
        assert sorted(set(rows["trial_id"])) == man["splits"][split]
    assert len(seen) == 8
    train = _rows(folder, "train")
    vals = np.concatenate([train["state_raw"], train["input_raw"]], axis=2).reshape(-1, 9).astype(np.float64)
    stats = json.loads((folder / "stats.json").read_text())
    mean = np.array([stats["channels"][c]["mean"] for c in stats["order"]])
    std = np.array([stats["channels"][c]["std"] for c in stats["order"]])
    np.testing.assert_allclose(mean, vals.mean(axis=0), rtol=1e-9, atol=1e-15)
    expected_std = vals.std(axis=0)
    expected_std[expected_std == 0] = 1.0  # sklearn's scale_ for a constant channel
    np.testing.assert_allclose(std, expected_std, rtol=1e-7)
    assert stats["channels"]["pos_y"]["count"] == vals.shape[0]
    assert stats["channels"]["force_y"]["min"] == vals[:, 4].min()
    # train's normalised columns have zero mean and unit variance (non-constant channels)
    norm = np.concatenate([train["state"], train["input"]], axis=2).reshape(-1, 9).astype(np.float64)
    live = vals.std(axis=0) > 0
    np.testing.assert_allclose(norm.mean(axis=0)[live], 0, atol=1e-5)
    np.testing.assert_allclose(norm.std(axis=0)[live], 1, atol=1e-5)


def test_round_trip_positions(done, sim_logs):
    home, summary = done
    folder = Path(summary["folder"])
    man = json.loads((folder / "manifest.json").read_text())
    rows = _rows(folder)
    stats = json.loads((folder / "stats.json").read_text())
    mean = np.array([stats["channels"][c]["mean"] for c in stats["order"]])[:6]
    std = np.array([stats["channels"][c]["std"] for c in stats["order"]])[:6]
    store = Home(home)
    for t, info in man["trials"].items():
        r = resample(read_log(store.trial_path(t)), 100.0)
        assert len(r) == info["samples"] and info["blocks"] == len(r) // 10
        sel = rows["trial_id"] == t
        order = np.argsort(rows["block_index"][sel])
        assert rows["block_index"][sel][order].tolist() == list(range(info["blocks"]))
        state = rows["state"][sel][order].astype(np.float64) * std + mean  # de-normalised
        rebuilt = rebuild_positions(state[..., :3], r.position[0])
        n = info["blocks"] * 10
        np.testing.assert_allclose(rebuilt, r.position[:n], rtol=0, atol=1e-6)
        raw = rows["state_raw"][sel][order]
        np.testing.assert_allclose(rebuild_positions(raw[..., :3], r.position[0]), r.position[:n],
                                   rtol=0, atol=1e-7)
        np.testing.assert_array_equal(raw[..., 3:].reshape(-1, 3), r.force[:n].astype(np.float32))
        # input: measured forces of the block (row b holds v_b)
        np.testing.assert_array_equal(rows["input_raw"][sel][order], raw[..., 3:])
        assert rows["start_time_ns"][sel][order].tolist() == r.t_ns[:n:10].tolist()
        assert np.all(raw[0, 0, :3] == 0)  # block 0 is relative to sample 0


def test_second_run_is_a_noop_and_other_config_separate(done):
    home, summary = done
    folder = Path(summary["folder"])
    before = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    again = preprocess(home, "--input", "measured_force")
    assert again["status"] == "exists" and again["folder"] == summary["folder"]
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == before
    res = runner.invoke(app, ["--home", str(home), "preprocess", "d@v1", "--input", "measured_force"])
    assert "already preprocessed" in res.output
    other = preprocess(home, "--input", "measured_force", "--block-size", "5", "--seed", "3")
    assert other["folder"] != summary["folder"] and other["status"] == "created"
    assert len(pre_folders(home)) == 2


def test_deterministic_across_fresh_homes(sim_logs, tmp_path):
    folders = []
    for i in range(2):
        home = home_with(tmp_path / f"h{i}", sim_logs)
        folders.append(Path(preprocess(home)["folder"]))
    a, b = folders
    assert a.name == b.name
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n


def test_split_assignment_rules():
    objects = {f"{i:064x}": ("a" if i < 10 else "b" if i < 13 else "c") for i in range(14)}
    fr = parse_split("train=0.8,val=0.1,test=0.1")
    s = assign_splits(objects, fr, seed=0)
    assert s == assign_splits(objects, fr, seed=0)
    assert s != assign_splits(objects, fr, seed=1)
    by = {o: sorted(s[t] for t in objects if objects[t] == o) for o in "abc"}
    assert by["a"] == ["test"] + ["train"] * 8 + ["val"]
    assert by["b"] == ["test", "train", "val"]
    assert by["c"] == ["train"]
    folds = assign_folds(objects, 3, seed=0)
    assert sorted(set(folds.values())) == [0, 1, 2]
    assert max(list(folds.values()).count(k) for k in range(3)) - min(
        list(folds.values()).count(k) for k in range(3)) <= 1
    for bad in ("train=0.8,val=0.1", "train=0.5,val=x", "train", "train=0.9,foo=0.1", "val=1.0",
                "train=0.8,train=0.2", "train=-0.1,val=1.1"):
        with pytest.raises(InputError):
            parse_split(bad)


def test_split_file_and_folds(done, tmp_path):
    home, summary = done
    man = json.loads((Path(summary["folder"]) / "manifest.json").read_text())
    ids = sorted(man["trials"])
    mapping = {t: ("train" if i % 2 else "val") for i, t in enumerate(ids)}
    f = tmp_path / "splits.json"
    f.write_text(json.dumps(mapping))
    out = preprocess(home, "--split-file", str(f))
    m2 = json.loads((Path(out["folder"]) / "manifest.json").read_text())
    assert {t: i["split"] for t, i in m2["trials"].items()} == mapping
    assert "split_file_sha256" in m2["config"]

    out = preprocess(home, "--folds", "3")
    folder = Path(out["folder"])
    m3 = json.loads((folder / "manifest.json").read_text())
    assert sorted(t for fold in m3["folds"] for t in fold) == ids
    assert {i["fold"] for i in m3["trials"].values()} == {0, 1, 2}
    assert json.loads((folder / "stats.json").read_text())["fitted_on"] == "all"
    tr, va, te = (BlockDataset(folder, s, 1, fold=0) for s in ("train", "val", "test"))
    assert set(tr.trial_ids).isdisjoint(va.trial_ids) and set(te.trial_ids).isdisjoint(
        set(tr.trial_ids) | set(va.trial_ids))
    assert sorted(tr.trial_ids + va.trial_ids + te.trial_ids) == ids
    assert set(te.trial_ids) == set(m3["folds"][0]) and set(va.trial_ids) == set(m3["folds"][1])


def test_reference_force_input_is_the_default(done):
    home, _ = done
    out = preprocess(home)
    folder = Path(out["folder"])
    assert json.loads((folder / "manifest.json").read_text())["config"]["input"] == "reference_force"
    rows = _rows(folder, "train")
    store = Home(home)
    t = rows["trial_id"][0]
    r = resample(read_log(store.trial_path(t)), 100.0)
    sel = rows["trial_id"] == t
    n = int(sel.sum()) * 10
    np.testing.assert_array_equal(rows["input_raw"][sel].reshape(-1, 3),
                                  r.reference_force[:n].astype(np.float32))


def test_loader_windows(done):
    _, summary = done
    folder = Path(summary["folder"])
    h = 3
    ds = BlockDataset(folder, "train", h)
    rows = _rows(folder, "train")
    per_trial = {t: int((rows["trial_id"] == t).sum()) for t in set(rows["trial_id"])}
    assert len(ds) == sum(b - h for b in per_trial.values())
    for i in (0, len(ds) // 2, len(ds) - 1):
        item = ds[i]
        assert item["states"].shape == (h + 1, 10, 6) and item["inputs"].shape == (h + 1, 10, 3)
        assert item["states"].dtype == torch.float32
        t = ds.trial_ids[item["trial"]]
        sel = np.flatnonzero((rows["trial_id"] == t) & (rows["block_index"] >= item["block_index"])
                             & (rows["block_index"] <= item["block_index"] + h))
        assert len(sel) == h + 1
        np.testing.assert_array_equal(item["states"].numpy(), rows["state"][sel])
        np.testing.assert_array_equal(item["inputs_raw"].numpy(), rows["input_raw"][sel])
        s, _ = ds.denormalise(item["states"], item["inputs"])
        np.testing.assert_allclose(s, item["states_raw"].numpy(), atol=1e-6)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False)))
    assert batch["states"].shape == (4, h + 1, 10, 6)
    # windows never cross trials
    codes = np.array([0, 0, 0, 1, 1, 1, 1])
    bi = np.array([0, 1, 2, 0, 1, 2, 3])
    assert window_starts(codes, bi, 2).tolist() == [0, 3, 4]
    assert window_starts(codes, bi, 9).tolist() == []
    with pytest.raises(InputError):
        BlockDataset(folder, "nope", 1)


def _assert_error(home: Path, args: list[str], *words: str) -> None:
    before = pre_folders(home)
    res = cli(home, "preprocess", *args)
    assert res.exit_code == 2, res.output
    msg = json.loads(res.stdout)["error"]
    for w in words:
        assert w in msg, msg
    assert pre_folders(home) == before


def test_errors_exit_2_and_write_nothing(sim_logs, tmp_path):
    home = home_with(tmp_path / "h", sim_logs)
    _assert_error(home, ["nope@v1"], "nope", "does not exist")
    _assert_error(home, ["d@v7"], "d@v7", "does not exist")
    # Errors name the config key and the option that sets it.
    _assert_error(home, ["d@v1", "--block-size", "0"], "--block-size = 0", "(preprocess.block_size)")
    _assert_error(home, ["d@v1", "--rate", "500"], "--rate = 500", "(preprocess.rate_hz)", "supports")
    _assert_error(home, ["d@v1", "--block-size", "5000"], "--block-size = 5000", "block_size",
                  "larger than every trial")
    _assert_error(home, ["d@v1", "--block-size", "150"], "shorter than 2 blocks", "201 samples")
    _assert_error(home, ["d@v1", "--split", "train=0.5,val=0.1"], "--split", "sum")
    _assert_error(home, ["d@v1", "--split", "train:0.8"], "--split")
    _assert_error(home, ["d@v1", "--input", "bogus"], "--input")
    _assert_error(home, ["d@v1", "--folds", "1"], "--folds")
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps({"ab": "train"}))
    _assert_error(home, ["d@v1", "--split-file", str(bad)], "--split-file", "not in the dataset")
    assert pre_folders(home) == []


def test_short_trial_is_named(sim_logs, tmp_path):
    short = make_sim_logs(tmp_path / "s", time_limit=0.25)[:1]  # 26 samples: 1 block of 15
    home = home_with(tmp_path / "h", [*sim_logs[:3], *short])
    res = cli(home, "trials", "list")
    tid = next(r["id"] for r in json.loads(res.stdout)["trials"] if r["samples"] < 50)
    _assert_error(home, ["d@v1", "--block-size", "15"], f"trial {tid}", "26 samples", "shorter than 2 blocks")


def test_a_trial_too_short_for_the_default_blocks_is_refused_at_ingest(tmp_path):
    """Ingest applies the default preprocessing's minimum (issue 32), so 11 samples never get in."""
    short = make_sim_logs(tmp_path / "s", time_limit=0.1)[:1]  # 11 samples: 1 block of 10
    res = cli(tmp_path / "h", "ingest", str(short[0]))
    assert res.exit_code == 2 and "has 11 samples; a trial needs at least 20" in res.stderr


def test_stale_temporaries_are_cleaned(done, tmp_path):
    vdir = tmp_path / "v1"
    vdir.mkdir()
    dead = vdir / ".pre-abc.999999999.part"
    dead.mkdir()
    (dead / "x.parquet").write_bytes(b"half")
    live = vdir / f".pre-abc.{os.getpid()}.part"
    live.mkdir()
    clean_stale(vdir)
    assert not dead.exists() and live.exists()


def test_blocks_show(done):
    home, summary = done
    res = cli(home, "blocks", "show", "d@v1", "--pre", summary["config_hash"][:6])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    man = doc["manifest"]
    assert sum(sum(v.values()) for v in doc["blocks"].values()) == sum(s["rows"] for s in man["shards"])
    assert doc["blocks"]["train"]["potato"] == 20
    assert "force_z" in doc["stats"]["channels"]
    text = runner.invoke(app, ["--home", str(home), "blocks", "show", "d@v1", "--pre",
                                    summary["config_hash"]]).output
    assert "blocks per split and object" in text and "force_z" in text
    res = cli(home, "blocks", "show", "d@v1", "--pre", "ffffff")
    assert res.exit_code == 2


def test_killed_preprocess_leaves_no_half_folder(tmp_path):
    """SIGKILL while the folder is being written: no pre-* folder appears; a re-run completes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.store.fixtures import foreign_mcap

    src = tmp_path / "src"
    src.mkdir()
    files = [foreign_mcap(src / f"r{i:02d}.mcap", n=6000, t0_ns=1_600_000_000_000_000_000 + i)
             for i in range(10)]
    home = home_with(tmp_path / "home", files, "--object", "potato")
    vdir = home / "datasets" / "d" / "v1"
    cmd = [sys.executable, "-m", "cutlab.cli", "--home", str(home), "preprocess", "d@v1",
           "--rate", "100", "--input", "measured_force"]  # a foreign log without F_r
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    killed = False
    while p.poll() is None and time.monotonic() - t0 < 60:
        if list(vdir.glob(".pre-*.part")):
            p.send_signal(signal.SIGKILL)
            killed = True
            break
        time.sleep(0.001)
    p.wait()
    assert killed, "the run finished before its temporary folder was seen"
    assert not [q for q in vdir.iterdir() if q.name.startswith("pre-")]
    preprocess(home, "--rate", "100", "--input", "measured_force")
    (done,) = [q for q in vdir.iterdir() if q.name.startswith("pre-")]
    assert (done / "manifest.json").exists() and list(done.glob("*.parquet"))
    assert not list(vdir.glob(".pre-*.part"))


def test_a_version_re_created_with_other_trials_is_not_served_stale_blocks(sim_logs, tmp_path):
    """Doctor's recovery (catalog moved aside, trials re-ingested, the version made again with
    fewer trials) must not find the old blocks under the same config (issue 16, defect 1)."""
    home = home_with(tmp_path / "h", sim_logs)
    first = preprocess(home)
    old = json.loads((Path(first["folder"]) / "manifest.json").read_text())
    (home / "datasets" / "catalog.sqlite").rename(tmp_path / "catalog.aside")
    res = runner.invoke(app, ["--home", str(home), "ingest", *map(str, sim_logs[:-1])])
    assert res.exit_code == 0, res.output
    assert runner.invoke(app, ["--home", str(home), "dataset", "create", "d"]).exit_code == 0
    res = runner.invoke(app, ["--home", str(home), "--json", "preprocess", "d@v1"])
    assert res.exit_code == 0, res.output
    again = json.loads(res.stdout)
    assert again["status"] == "created" and again["folder"] == first["folder"]
    new = json.loads((Path(again["folder"]) / "manifest.json").read_text())
    assert len(new["trials"]) == len(old["trials"]) - 1
    assert again["stale"] and Path(again["stale"]).name.startswith(".stale-pre-")
    assert json.loads((Path(again["stale"]) / "manifest.json").read_text()) == old  # kept, not deleted
    assert "moved aside" in res.stderr


@pytest.mark.parametrize("damage", ["bit flip", "swapped shard", "missing shard", "edited stats",
                                    "broken manifest"])
def test_a_damaged_preprocessing_is_refused_by_its_users_and_rebuilt(sim_logs, tmp_path, damage):
    """Shards and stats.json are checked against the manifest's hashes where blocks are read; a
    damaged folder is moved aside and rebuilt (issue 16, defect 2)."""
    from cutlab.data.windows import BlockDataset

    home = home_with(tmp_path / "h", sim_logs)
    first = preprocess(home)
    folder = Path(first["folder"])
    man = json.loads((folder / "manifest.json").read_text())
    shards = [s["file"] for s in man["shards"]]
    target = folder / shards[0]
    if damage == "bit flip":
        data = bytearray(target.read_bytes())
        data[len(data) // 2] ^= 0x01
        target.write_bytes(bytes(data))
    elif damage == "swapped shard":
        target.write_bytes((folder / shards[-1]).read_bytes())
    elif damage == "missing shard":
        target.unlink()
    elif damage == "edited stats":
        stats = json.loads((folder / "stats.json").read_text())
        stats["channels"][stats["order"][3]]["mean"] += 1.0
        (folder / "stats.json").write_text(json.dumps(stats))
    else:
        (folder / "manifest.json").write_text("{not json")
    if damage != "broken manifest":
        with pytest.raises(InputError, match=r"differs from the hash|cannot read"):
            BlockDataset(folder, "train", 1)
        res = runner.invoke(app, ["--home", str(home), "train", "--dataset", "d@v1"])
        assert res.exit_code == 2 and "Traceback" not in res.output and folder.name in res.output
    res = runner.invoke(app, ["--home", str(home), "--json", "preprocess", "d@v1"])
    assert res.exit_code == 0, res.output
    again = json.loads(res.stdout)
    assert again["status"] == "created" and Path(again["stale"]).name.startswith(".damaged-pre-")
    assert "was damaged; moved aside" in res.stderr
    assert len(BlockDataset(folder, "train", 1)) > 0  # rebuilt, and whole
    assert (folder / shards[0]).read_bytes() != b""
