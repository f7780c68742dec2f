"""Relabelling a trial never changes an existing dataset version; a lost or corrupt catalog is
rebuilt from the store with every trial, label and version; read-only stores answer read commands;
a full disk is a message, not a traceback (issue 16, defects 7 and 12)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import sqlite3
import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.paths import Home
from cutlab.store.catalog import Catalog
from tests.store.fixtures import foreign_mcap, sim_trial

runner = CliRunner()


def cli(home: Path, *args: str, code: int = 0) -> dict:
    res = runner.invoke(app, ["--home", str(home), "--json", *args])
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output
    return json.loads(res.stdout) if res.stdout.strip() else {}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    return [sim_trial(d / "cake.mcap", "cake", 0, time_limit=1.0), foreign_mcap(d / "robot.mcap")]


@pytest.fixture
def home(tmp_path, inputs):
    home = tmp_path / "home"
    cli(home, "ingest", "--object", "apple", *map(str, inputs))
    cli(home, "dataset", "create", "all")
    return home


def _ids(home: Path) -> dict[str, str]:
    """source name -> trial id"""
    return {t["source_name"]: t["id"] for t in cli(home, "trials", "list")["trials"]}


def test_relabel_changes_later_versions_never_earlier_ones(home, inputs):
    robot = _ids(home)["robot.mcap"]
    before = cli(home, "dataset", "show", "all@v1")
    assert before["objects"] == {"apple": 1, "cake": 1}
    done = cli(home, "trials", "relabel", robot[:10], "--object", "pear")
    assert (done["previous"], done["object"], done["changed"]) == ("apple", "pear", True)
    assert done["versions_keeping"] == ["all@v1"]
    assert cli(home, "dataset", "show", "all@v1")["objects"] == before["objects"]  # unchanged
    assert cli(home, "dataset", "create", "all")["objects"] == {"cake": 1, "pear": 1}
    assert cli(home, "dataset", "create", "pears", "--object", "pear")["trial_ids"] == [robot]
    with Catalog(Home(home).catalog) as cat:
        assert cat.version_objects("all", 1)[robot] == "apple"  # what preprocessing splits by
        assert cat.version_objects("all", 2)[robot] == "pear"
    # Idempotent, and a bad name is refused before anything changes.
    assert cli(home, "trials", "relabel", robot[:10], "--object", "pear")["changed"] is False
    res = runner.invoke(app, ["--home", str(home), "trials", "relabel", robot[:10], "--object", "Pear\n"])
    assert res.exit_code == 2 and "object name" in res.output
    # Re-ingesting with another label warns and names the command that corrects it.
    out = cli(home, "ingest", "--object", "plum", str(inputs[1]))
    assert "trials relabel" in out["files"][0]["warning"]


def test_rebuild_restores_trials_labels_and_versions(home):
    robot = _ids(home)["robot.mcap"]
    cli(home, "trials", "relabel", robot[:10], "--object", "pear")
    cli(home, "dataset", "create", "all")
    want = {ref: cli(home, "dataset", "show", ref) for ref in ("all@v1", "all@v2")}
    trials = cli(home, "trials", "list")["trials"]
    catalog = Home(home).catalog
    catalog.write_bytes(b"not a database at all" * 100)  # corrupt (the WAL files go aside too)
    assert cli(home, "doctor", code=1) is not None
    res = runner.invoke(app, ["--home", str(home), "doctor"])
    assert "trials rebuild-catalog" in res.output and "not recovered" not in res.output
    out = cli(home, "trials", "rebuild-catalog")
    assert (out["trials"], out["relabelled"], out["versions"]) == (2, 1, ["all@v1", "all@v2"])
    assert out["moved_aside"] and Path(out["moved_aside"][0]).read_bytes().startswith(b"not a database")
    for ref, doc in want.items():
        got = cli(home, "dataset", "show", ref)
        assert {k: got[k] for k in ("trial_ids", "objects", "created_at", "filters")} == \
               {k: doc[k] for k in ("trial_ids", "objects", "created_at", "filters")}
    rebuilt = {t["id"]: t for t in cli(home, "trials", "list")["trials"]}
    for t in trials:  # every field but the ingest time comes back
        assert {k: v for k, v in rebuilt[t["id"]].items() if k != "ingested_at"} == \
               {k: v for k, v in t.items() if k != "ingested_at"} or t["format"] == "cutlab"
    assert rebuilt[robot]["object"] == "pear" and rebuilt[robot]["source_name"] == "robot.mcap"
    assert cli(home, "trials", "verify")["healthy"] is True


def test_rebuild_says_what_it_could_not_restore(home):
    ids = _ids(home)
    store = Home(home)
    damaged = store.trial_path(ids["robot.mcap"])
    damaged.write_bytes(damaged.read_bytes()[:-10] + b"0123456789")
    os.remove(store.catalog)
    out = cli(home, "trials", "rebuild-catalog", code=1)
    assert out["damaged"] == [str(damaged)] and out["trials"] == 1
    assert out["versions"] == [] and out["versions_left_out"][0].startswith("all@v1: 1 of its trials")
    assert (store.datasets / "all" / "v1" / "version.json").exists()  # kept for a later rebuild


def test_a_version_1_catalog_is_migrated_with_its_labels(tmp_path):
    path = tmp_path / "datasets" / "catalog.sqlite"
    path.parent.mkdir(parents=True)
    db = sqlite3.connect(path)
    db.executescript("""
        CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        INSERT INTO meta VALUES ('schema_version', '1');
        CREATE TABLE trials (id TEXT PRIMARY KEY, object TEXT NOT NULL, source TEXT NOT NULL,
            controller TEXT NOT NULL, duration_s REAL NOT NULL, samples INTEGER NOT NULL,
            rates TEXT NOT NULL, format TEXT NOT NULL, source_sha256 TEXT NOT NULL,
            source_name TEXT NOT NULL, provenance TEXT NOT NULL, params TEXT NOT NULL,
            bytes INTEGER NOT NULL, ingested_at TEXT NOT NULL);
        CREATE TABLE dataset_versions (name TEXT NOT NULL, version INTEGER NOT NULL,
            created_at TEXT NOT NULL, filters TEXT NOT NULL, n_trials INTEGER NOT NULL,
            PRIMARY KEY (name, version));
        CREATE TABLE dataset_trials (name TEXT NOT NULL, version INTEGER NOT NULL,
            trial_id TEXT NOT NULL REFERENCES trials (id), PRIMARY KEY (name, version, trial_id));
        INSERT INTO trials VALUES ('t1', 'carrot', 'real', 'fixed', 1, 2, '{}', 'cutlab', 't1', 'a',
                                   '{}', '{}', 3, 'now');
        INSERT INTO dataset_versions VALUES ('d', 1, 'then', '{}', 1);
        INSERT INTO dataset_trials VALUES ('d', 1, 't1');
    """)
    db.close()
    with Catalog(path, read_only=True) as cat:  # read-only: not migrated, still read
        assert cat.version_objects("d", 1) == {"t1": "carrot"}
    with Catalog(path) as cat:
        assert cat.db.execute("SELECT value FROM meta").fetchone()[0] == "2"
        cat.relabel("t1", "potato")
        assert cat.version_objects("d", 1) == {"t1": "carrot"}  # migrated with the label it had


@contextlib.contextmanager
def read_only_view(src: Path, mnt: Path):
    """``src`` bind-mounted read-only at ``mnt`` (root ignores permission bits, so a chmod would not
    do); skips when this machine cannot mount."""
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to bind-mount a read-only view")
    if subprocess.run(["mount", "--bind", str(src), str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot bind-mount here")
    try:
        if subprocess.run(["mount", "-o", "remount,ro,bind", str(mnt)], capture_output=True).returncode:
            pytest.skip("cannot remount read-only here")
        yield mnt
    finally:
        # Lazy: a handle the process still holds (SQLite, the mmap of a log) must not leave it mounted.
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_read_commands_work_on_a_read_only_store_and_doctor_says_so(home, tmp_path):
    cli(home, "dataset", "create", "all", "--force")  # a second version of the same trials
    with read_only_view(home, tmp_path / "ro") as ro:
        assert len(cli(ro, "trials", "list")["trials"]) == 2
        assert cli(ro, "dataset", "show", "all@v1")["n_trials"] == 2
        assert len(cli(ro, "dataset", "list")["versions"]) == 2
        assert cli(ro, "trials", "verify")["healthy"] is True
        res = runner.invoke(app, ["--home", str(ro), "doctor"])
        assert res.exit_code == 0, res.output  # a read-only store is not a failure
        assert "read-only file system" in res.output and "rebuild" not in res.output
        assert "ok    store-catalog" in res.output
        res = runner.invoke(app, ["--home", str(ro), "trials", "relabel", "a" * 10, "--object", "x"])
        assert res.exit_code == 1 and "read-only" in res.output and "Traceback" not in res.output


def test_a_full_disk_is_a_message_and_exit_1(home, inputs, tmp_path, monkeypatch):
    import cutlab.store.trials as trials

    def full(*_args, **_kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(Home(home).tmp / "x.part"))

    monkeypatch.setattr(trials.shutil, "copyfile", full)
    other = sim_trial(tmp_path / "new.mcap", "cake", 1, time_limit=1.0)
    res = runner.invoke(app, ["--home", str(home), "ingest", str(other)])
    assert res.exit_code == 1, res.output
    assert "no space left on the device writing" in res.output and "Traceback" not in res.output
    monkeypatch.undo()
    assert len(cli(home, "trials", "list")["trials"]) == 2 and cli(home, "trials", "verify")["healthy"]


def test_rebuild_of_a_readable_catalog_loses_nothing(home):
    trials = cli(home, "trials", "list")["trials"]
    before = cli(home, "dataset", "show", "all@v1")
    out = cli(home, "trials", "rebuild-catalog")
    assert out["trials"] == 2 and out["versions"] == ["all@v1"]
    assert cli(home, "trials", "list")["trials"] == trials  # names and ingest times from the old one
    after = cli(home, "dataset", "show", "all@v1")
    assert after == before


def test_a_re_ingest_with_another_topic_map_warns_that_it_was_not_applied(tmp_path):
    import numpy as np
    from mcap.writer import Writer

    from cutlab.logs import cdr, msgdefs, topics

    bag = tmp_path / "two-wrenches.mcap"
    with open(bag, "wb") as stream:
        w = Writer(stream)
        w.start(profile="ros2")
        ids = {}
        for topic, mt in (("/a", topics.WRENCH_STAMPED), ("/b", topics.WRENCH_STAMPED),
                          ("/p", topics.POSE_STAMPED)):
            schema = w.register_schema(mt, "ros2msg", msgdefs.schema_data(mt))
            ids[topic] = (w.register_channel(topic, "cdr", schema), mt)
        for i in range(300):
            t = 1_700_000_000_000_000_000 + i * 10_000_000
            for cid, mt in ids.values():
                v = np.zeros((1, cdr.message_type(mt).n_values))
                v[0, -1] = 1.0 if mt == topics.POSE_STAMPED else 0.0  # a unit quaternion
                w.add_message(cid, t, cdr.encode(mt, v, np.array([t]))[0].tobytes(), t)
        w.finish()
    home = tmp_path / "home"
    first = cli(home, "ingest", str(bag), "--wrench-topic", "/a", "--object", "carrot")["files"][0]
    assert first["status"] == "added" and "warning" not in first
    again = cli(home, "ingest", str(bag), "--wrench-topic", "/b", "--object", "carrot")["files"][0]
    assert again["status"] == "duplicate" and "'wrench': '/b'} were not applied" in again["warning"]


def test_unlabelled_trials_are_flagged_and_left_out_of_versions_unless_asked(tmp_path, inputs):
    """(issue 17, defect 3) A bag ingested without --object is stored as 'unknown' with a warning,
    and a version made by filters leaves it out unless --include-unknown or --object unknown."""
    home = tmp_path / "home"
    out = cli(home, "ingest", *map(str, inputs))
    robot = next(f for f in out["files"] if f["path"].endswith("robot.mcap"))
    assert robot["object"] == "unknown" and "--include-unknown" in robot["warning"]
    assert "trials relabel" in robot["warning"]
    assert cli(home, "dataset", "create", "all")["objects"] == {"cake": 1}
    assert cli(home, "dataset", "create", "all", "--include-unknown")["objects"] == {"cake": 1, "unknown": 1}
    assert cli(home, "dataset", "create", "odd", "--object", "unknown")["trial_ids"] == [robot["trial_id"]]
    assert cli(home, "dataset", "create", "one", "--trials", robot["trial_id"][:8])["n_trials"] == 1


def test_forces_and_positions_in_different_frames_are_flagged_once(tmp_path, inputs):
    home = tmp_path / "home"
    robot = str(inputs[1])  # wrench in 'tool0', pose in 'base'
    first = cli(home, "ingest", robot, "--object", "apple")["files"][0]
    assert "forces are in frame 'tool0', positions in 'base'" in first["warning"]
    assert "no transform is applied" in first["warning"]
    again = cli(home, "ingest", robot, "--object", "apple")["files"][0]
    assert again["status"] == "duplicate" and "warning" not in again
