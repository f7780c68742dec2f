"""Hostile input and faults, part 2 (issue 32): each defect reproduced, then refused in words."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cutlab.cli import app

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "real-cutting"
runner = CliRunner()


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
def test_a_run_with_a_two_row_forces_file_is_refused_at_ingest(tmp_path):
    """Item 5: such a run was stored, and every later preprocessing of a version holding it failed."""
    run = tmp_path / "06_05" / "12"
    shutil.copytree(REAL / "06_05" / "12", run)
    lines = (run / "forces.txt").read_text().splitlines()
    (run / "forces.txt").write_text("\n".join(lines[:3]) + "\n")  # the header and two rows
    res = runner.invoke(app, ["--json", "--home", str(tmp_path / "home"), "ingest", str(run), "--object",
                              "carrot"])
    assert res.exit_code == 2, res.output
    (row,) = json.loads(res.stdout)["files"]
    assert row["status"] == "rejected" and "wrench has 2 samples" in row["reason"]
    assert "at least 20" in row["reason"]


def test_a_short_overlap_of_pose_and_wrench_is_refused():
    import numpy as np

    from cutlab.errors import InputError
    from cutlab.ingest.validate import validate_log
    from cutlab.trial import Series, TrialLog

    t = np.arange(50, dtype=np.int64) * 10_000_000  # 0.49 s each at 100 Hz
    log = TrialLog(series={"wrench": Series(t, np.zeros((50, 6))),
                           "ee_pose": Series(t + 400_000_000, np.tile([0, 0, 0, 0, 0, 0, 1.0], (50, 1)))},
                   metadata={"source": "real", "object": "cake"})
    with pytest.raises(InputError, match=r"overlap for 0\.090 s; a trial needs at least 0\.19 s"):
        validate_log(log, "short")


def test_a_negative_seed_is_a_message_not_a_traceback(tmp_path):
    """Item 7: `collect --seed -1` ended in numpy's `ValueError: expected non-negative integer`."""
    res = runner.invoke(app, ["collect", "--objects", "cake", "--trials-per-object", "1", "--seed", "-1",
                              "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "--seed = -1: must be from 0 to 2**32 - 1" in res.stderr
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()


def test_an_unknown_source_is_refused():
    """Item 9 (and 4): a flipped byte made `source` 'sam', a kind of trial no filter names."""
    import numpy as np

    from cutlab.errors import InputError
    from cutlab.ingest.validate import validate_log
    from cutlab.trial import Series, TrialLog

    t = np.arange(50, dtype=np.int64) * 10_000_000
    log = TrialLog(series={"wrench": Series(t, np.zeros((50, 6))),
                           "ee_pose": Series(t, np.tile([0, 0, 0, 0, 0, 0, 1.0], (50, 1)))},
                   metadata={"source": "sam", "object": "cake"})
    with pytest.raises(InputError, match=r"metadata 'source' is 'sam', expected one of sim, real"):
        validate_log(log, "flipped")
    log.metadata["source"] = "sim"
    validate_log(log, "fine")


def test_a_typed_name_is_not_stripped(tmp_path):
    """Item 9: `dataset show $'real\\n'` and `preprocess` took the name with its newline."""
    from cutlab.errors import InputError
    from cutlab.paths import parse_ref

    assert parse_ref("real@v2").version == 2
    for bad in ("real\n", " real", "real@v1\n"):
        with pytest.raises(InputError):
            parse_ref(bad)


def test_a_second_collect_into_a_held_folder_is_refused(tmp_path):
    """Item 1: two collects into one --out both succeeded, one's trials silently replaced. Here the
    folder's lock is held (as a running collect holds it) and the second collect exits 2 at once,
    writing nothing."""
    from cutlab.atomic import one_writer

    out = tmp_path / "D"
    out.mkdir()
    with one_writer(out, "this collection"):
        res = runner.invoke(app, ["collect", "--objects", "cake", "--trials-per-object", "1", "--seed", "2",
                                  "--out", str(out), "--param", "time_limit=0.5"])
    assert res.exit_code == 2 and "is being written by pid" in res.stderr, res.output
    assert not list(out.glob("*.mcap")) and not (out / "collect.json").exists()
    res = runner.invoke(app, ["collect", "--objects", "cake", "--trials-per-object", "1", "--seed", "2",
                              "--out", str(out), "--param", "time_limit=0.5"])
    assert res.exit_code == 0, res.output  # released: the collect runs


def test_two_collects_started_together_one_runs(tmp_path):
    """The race itself: two processes through a barrier; exactly one collects, the other is refused."""
    import multiprocessing as mp

    out = tmp_path / "D"
    ctx = mp.get_context("spawn")
    barrier, codes = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_collect_after_barrier, args=(barrier, out, seed, codes)) for seed in (1, 2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=300)
    assert sorted(codes.get(timeout=5) for _ in procs) == [0, 2]
    doc = json.loads((out / "collect.json").read_text())
    assert doc["seed"] in (1, 2) and len(list(out.glob("*.mcap"))) == 1


def _collect_after_barrier(barrier, out, seed, codes):
    barrier.wait()
    res = CliRunner().invoke(app, ["collect", "--objects", "cake", "--trials-per-object", "1", "--seed",
                                   str(seed), "--out", str(out), "--param", "time_limit=1.0", "--workers",
                                   "1"])
    codes.put(res.exit_code)


def test_a_dead_collects_part_file_is_removed_on_resume(tmp_path):
    """Item 8: a killed collect left `.cake-0001.mcap.<pid>.part`, which the resume kept."""
    out = tmp_path / "D"
    out.mkdir()
    stale = out / ".cake-0000.mcap.999999.part"  # a pid that is not running
    stale.write_bytes(b"half a log")
    res = runner.invoke(app, ["collect", "--objects", "cake", "--trials-per-object", "1", "--out", str(out),
                              "--param", "time_limit=0.5"])
    assert res.exit_code == 0, res.output
    assert not stale.exists() and (out / "cake-0000.mcap").exists()


def test_a_torn_labels_line_is_said_and_set_aside_never_appended_to(tmp_path):
    """Item 2: a relabel cut short left a partial line; the next relabel appended to it, and
    rebuild-catalog then refused the file while doctor said nothing."""
    from tests.store.fixtures import sim_trial

    home = tmp_path / "home"
    logs = [sim_trial(tmp_path / "a.mcap", "cake", 0), sim_trial(tmp_path / "b.mcap", "carrot", 1)]
    res = runner.invoke(app, ["--json", "--home", str(home), "ingest", *map(str, logs)])
    a, b = (r["trial_id"] for r in json.loads(res.stdout)["files"])
    relabel = ["--home", str(home), "trials", "relabel"]
    assert runner.invoke(app, [*relabel, a[:8], "--object", "lemon"]).exit_code == 0
    labels = home / "datasets" / "labels.jsonl"
    with open(labels, "ab") as f:
        f.write(b'{"trial_id": "' + b.encode() + b'", "obj')  # cut short
    res = runner.invoke(app, ["--home", str(home), "doctor"])
    assert "labels.jsonl ends in a torn line" in res.output, res.output
    assert runner.invoke(app, [*relabel, b[:8], "--object", "pear"]).exit_code == 0
    assert labels.read_bytes().endswith(b"\n") and len(labels.read_text().splitlines()) == 2
    assert (home / "datasets" / "labels.jsonl.torn").read_bytes().startswith(b'{"trial_id": "')
    res = runner.invoke(app, ["--json", "--home", str(home), "trials", "rebuild-catalog"])
    assert res.exit_code == 0, res.output
    objects = {r["id"]: r["object"] for r in json.loads(runner.invoke(
        app, ["--json", "--home", str(home), "trials", "list"]).stdout)["trials"]}
    assert objects == {a: "lemon", b: "pear"}


@pytest.mark.parametrize("where", ["metadata", "summary", "header"])
def test_a_flipped_byte_outside_the_chunks_is_a_corrupt_file(tmp_path, where):
    """Item 4: flips in the summary and in the metadata record (outside every checked chunk) were
    stored as new trials: `cake` -> `cqke`, a new class. The MCAP's own CRCs now say no."""
    import struct

    from cutlab.errors import InputError
    from cutlab.logs.mcap_read import read_mcap
    from tests.store.fixtures import sim_trial

    log = sim_trial(tmp_path / "a.mcap", "cake", 0)
    data = bytearray(log.read_bytes())
    read_mcap(log)  # whole, it reads
    if where == "metadata":
        at = data.index(b'"object": "cake"') + len(b'"object": "c')
        data[at] = ord("q")
    elif where == "summary":
        summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
        data[summary_start + 12] ^= 0x01
    else:
        data[20] ^= 0x01  # inside the Header record
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"flipped.mcap: corrupt MCAP file \(its (summary|data) section"):
        read_mcap(bad)
    res = runner.invoke(app, ["--json", "--home", str(tmp_path / "home"), "ingest", str(bad)])
    assert res.exit_code == 2 and "CRC does not match" in json.loads(res.stdout)["files"][0]["reason"]


def _ingest_many(home: Path, tmp: Path, n: int) -> list[Path]:
    from tests.store.fixtures import sim_trial

    return [sim_trial(tmp / f"cake-{s}.mcap", "cake", s, time_limit=0.6) for s in range(n)]


def test_a_rebuild_waits_for_no_ingest_and_an_ingest_for_no_rebuild(tmp_path):
    """Item 3, in one process: the catalog's lock is shared by writers, exclusive for a rebuild."""
    from cutlab.errors import InputError
    from cutlab.paths import Home
    from cutlab.store.rebuild import rebuild_catalog
    from cutlab.store.trials import TrialStore, catalog_lock

    home = tmp_path / "home"
    (log,) = _ingest_many(home, tmp_path, 1)
    assert runner.invoke(app, ["--home", str(home), "ingest", str(log)]).exit_code == 0
    with TrialStore(Home(home)), pytest.raises(InputError, match="in use by another cutlab process"):
        rebuild_catalog(Home(home))
    with catalog_lock(Home(home), exclusive=True):
        res = runner.invoke(app, ["--home", str(home), "ingest", str(log)])
    assert res.exit_code == 2 and "being rebuilt by pid" in res.output, res.output
    assert rebuild_catalog(Home(home)).trials == 1


def test_rebuild_catalog_during_an_ingest_loses_no_row(tmp_path):
    """Item 3 as it was met: a rebuild started while an ingest in another process has stored some
    of its files. The rebuild is refused (exit 2, naming the ingest) or runs whole before the
    ingest's first write; the ingest's every file ends in the catalog."""
    import os
    import subprocess
    import sys
    import time

    home = tmp_path / "home"
    n = 24
    logs = _ingest_many(home, tmp_path, n)
    root = Path(__file__).resolve().parents[1]
    p = subprocess.Popen([sys.executable, "-m", "cutlab", "--home", str(home), "ingest", *map(str, logs)],
                         env={**os.environ, "PYTHONPATH": str(root)}, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    res = None
    while p.poll() is None:
        stored = len(list((home / "datasets" / "trials").glob("*/*.mcap")))
        if 0 < stored < n:  # mid-ingest: one rebuild, as a user would start it
            res = runner.invoke(app, ["--home", str(home), "trials", "rebuild-catalog"])
            break
        time.sleep(0.005)
    out, err = p.communicate()
    assert p.returncode == 0 and f"{n} added" in out + err, out + err
    if res is None:
        pytest.skip("the ingest finished before a rebuild could start")
    assert res.exit_code == 2 and "in use by another cutlab process" in res.output, res.output
    res = runner.invoke(app, ["--home", str(home), "trials", "verify"])
    assert res.exit_code == 0, res.output  # no stored file missing from the catalog


def test_the_catalog_set_aside_holds_every_row_without_its_wal(tmp_path):
    import sqlite3

    home = tmp_path / "home"
    logs = _ingest_many(home, tmp_path, 3)
    assert runner.invoke(app, ["--home", str(home), "ingest", str(logs[0])]).exit_code == 0
    # a reader left open (a `trials list` of another shell) keeps later rows in the WAL
    reader = sqlite3.connect(home / "datasets" / "catalog.sqlite")
    assert reader.execute("SELECT count(*) FROM trials").fetchone() == (1,)  # opens it (lazily done)
    assert runner.invoke(app, ["--home", str(home), "ingest", *map(str, logs[1:])]).exit_code == 0
    res = runner.invoke(app, ["--json", "--home", str(home), "trials", "rebuild-catalog"])
    reader.close()
    assert res.exit_code == 0, res.output
    (aside,) = [Path(p) for p in json.loads(res.stdout)["moved_aside"] if Path(p).name.startswith(
        "catalog.sqlite.aside")]
    alone = tmp_path / "alone.sqlite"
    shutil.copyfile(aside, alone)  # the file by itself, no -wal beside it
    with sqlite3.connect(alone) as db:
        assert db.execute("SELECT count(*) FROM trials").fetchone()[0] == 3


def test_a_run_being_trained_is_not_trained_twice_at_once(tmp_path):
    """One writer per run folder: a second `train --resume` of a run in training is refused."""
    import os

    from cutlab.errors import InputError
    from cutlab.model import train as train_mod
    from cutlab.model.stages import STAGES, load_config
    from cutlab.paths import Home
    from tests.model.helpers import synthetic_pre
    from tests.model.test_train import FAST, create_run

    home = Home(tmp_path)
    folder = synthetic_pre(tmp_path / "datasets" / "syn" / "v1" / "pre-000000000000")
    mcfg, tcfg = load_config(None, 4, FAST)
    run_dir = create_run(home, folder, mcfg, tcfg, STAGES, "lock")
    held = f"run {run_dir.name} is being trained by pid {os.getpid()}"
    with train_mod.run_lock(run_dir), pytest.raises(InputError, match=held):
        train_mod.train_run(home, run_dir)
    assert train_mod.train_run(home, run_dir).status == "done"
    assert not list(run_dir.rglob(".*.lock"))  # the run's folder holds only the run


def test_a_write_past_a_file_size_limit_names_the_file(tmp_path):
    """Item 10: disk-full and file-size errors said `writing a file` without naming it."""
    import os
    import subprocess
    import sys

    limit = 40_000  # bytes: a 3 s trial's log is ~110 kB
    code = ("import resource, sys; "
            f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit})); "
            "sys.argv = ['cutlab', 'collect', '--objects', 'cake', '--trials-per-object', '1', '--out', "
            "'out', '--workers', '1', '--param', 'time_limit=3']; from cutlab.entry import main; main()")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(
        "error: cannot write out/cake-0000.mcap: larger than this process may write"), r.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".cutlab.lock", "collect.json"]


def test_an_unnamed_os_error_is_given_the_file_it_was_writing(tmp_path):
    import errno

    from cutlab.atomic import naming

    with pytest.raises(OSError) as caught, naming(tmp_path / "x.json"):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert caught.value.filename == str(tmp_path / "x.json") and caught.value.errno == errno.ENOSPC
    with pytest.raises(OSError) as caught, naming(tmp_path / "x.json"):
        raise FileNotFoundError(errno.ENOENT, "gone", "/elsewhere")
    assert caught.value.filename == "/elsewhere"  # a name the error had is kept


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
def test_a_run_folder_without_its_forces_file_is_named(tmp_path):
    """Item 10: such a folder gave `0 added, 0 rejected`, exit 0, and no reason."""
    run = tmp_path / "06_05" / "12"
    shutil.copytree(REAL / "06_05" / "12", run)
    (run / "forces.txt").unlink()
    for given in (run, tmp_path / "06_05"):  # the run itself, and a tree holding it
        res = runner.invoke(app, ["--json", "--home", str(tmp_path / "home"), "ingest", str(given),
                                  "--object", "carrot"])
        assert res.exit_code == 2, res.output
        (row,) = json.loads(res.stdout)["files"]
        assert row["status"] == "rejected" and "a rostopic CSV run folder without forces.txt" in row["reason"]


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
def test_a_huge_sparse_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    """Item 10: a 2 GB sparse forces.txt was read whole (2.3 GB peak, 17 s) before being rejected."""
    import time

    from cutlab.ingest import rostopic_csv

    run = tmp_path / "06_05" / "12"
    shutil.copytree(REAL / "06_05" / "12", run)
    (run / "forces.txt").chmod(0o644)
    with open(run / "forces.txt", "r+b") as f:
        f.truncate(2 * 2**30)  # sparse: no disk used
    read = []
    monkeypatch.setattr(Path, "read_bytes", lambda self: read.append(self) or b"")
    t0 = time.monotonic()
    with pytest.raises(rostopic_csv.InputError, match=r"forces.txt: 2048 MiB, more than the 512 MiB"):
        rostopic_csv.read_run(run, object_name="carrot")
    assert time.monotonic() - t0 < 5 and not [p for p in read if p.name == "forces.txt"]


class _NotATensor:
    pass


def test_a_checkpoint_holding_an_object_is_refused_without_torchs_unsafe_advice(tmp_path):
    """Item 10: torch's own text, shown to the user, suggested weights_only=False."""
    import torch

    from cutlab.errors import InputError
    from cutlab.model.checkpoints import load_torch

    torch.save({"x": _NotATensor()}, tmp_path / "a.pt")
    with pytest.raises(InputError) as caught:
        load_torch(tmp_path / "a.pt", "checkpoint")
    text = str(caught.value)
    assert "holds a Python object (" in text and "_NotATensor), not only tensors" in text, text
    assert "weights_only" not in text and "\x1b" not in text
    (tmp_path / "b.pt").write_bytes(b"garbage\x00\x01")
    with pytest.raises(InputError, match="corrupt or unreadable checkpoint") as caught:
        load_torch(tmp_path / "b.pt", "checkpoint")
    assert "weights_only" not in str(caught.value)


def test_blocks_show_of_an_edited_stats_file_warns(tmp_path):
    """Item 9: training refused a preprocessing whose stats.json was edited; showing it said nothing."""
    from tests.preprocess.helpers import cli, home_with, pre_folders, preprocess
    from tests.store.fixtures import sim_trial

    logs = [sim_trial(tmp_path / f"cake-{s}.mcap", "cake", s, time_limit=1.0) for s in range(2)]
    home = home_with(tmp_path / "home", logs)
    preprocess(home, "--block-size", "5")
    res = cli(home, "blocks", "show", "d@v1")
    assert res.exit_code == 0 and json.loads(res.stdout)["problems"] == [] and "warning" not in res.stderr
    (folder,) = pre_folders(home)
    stats = folder / "stats.json"
    doc = json.loads(stats.read_text())
    doc["fitted_on"] = "all"  # a hand edit
    stats.write_text(json.dumps(doc))
    res = cli(home, "blocks", "show", "d@v1")
    assert res.exit_code == 0, res.output
    (problem,) = json.loads(res.stdout)["problems"]
    assert "stats.json: differs from the hash its manifest records" in problem
    assert "warning:" in res.stderr and "stats.json" in res.stderr


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
def test_stored_as_unknown_is_said_by_the_ingest_that_stores_it_only(tmp_path):
    """A second ingest of the same run is a duplicate: it does not say 'stored as unknown' again."""
    run = REAL / "06_05" / "12"
    home = str(tmp_path / "home")
    first = runner.invoke(app, ["--json", "--home", home, "ingest", str(run)])
    assert first.exit_code == 0, first.output
    (row,) = json.loads(first.stdout)["files"]
    assert row["status"] == "added" and "stored as 'unknown'" in row.get("warning", "")
    again = runner.invoke(app, ["--json", "--home", home, "ingest", str(run)])
    (row,) = json.loads(again.stdout)["files"]
    assert row["status"] == "duplicate" and "stored as 'unknown'" not in (row.get("warning") or "")
