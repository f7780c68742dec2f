"""``cutlab doctor``: the environment passes here, and each kind of damage is found and explained."""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from cutlab import doctor
from cutlab.cli import app as cutlab_app
from cutlab.cli import root
from cutlab.cli.doctor import doctor_command
from cutlab.ingest.run import IngestOptions, ingest
from cutlab.logs.trial_mcap import write_trial
from cutlab.model.runs import FORMAT
from cutlab.paths import Home
from cutlab.store.trials import TrialStore
from cutlab.trial import TrialRecord

runner = CliRunner()

ENV_CHECKS = ["python", "torch", "mujoco", "rerun-sdk", "mcap", "numpy", "pandas", "pyarrow", "typer",
              "rosbags", "mcap-ros2-support", "gymnasium", "mlflow", "ray", "rerun-cli", "mujoco-headless",
              "home", "home-writable", "free-disk"]


def _app() -> typer.Typer:
    """The cutlab app if it registers ``doctor``, else a fresh one with the same root callback."""
    if any(c.name == "doctor" for c in cutlab_app.registered_commands):
        return cutlab_app
    app = typer.Typer()
    app.callback()(root)
    app.command("doctor")(doctor_command)
    return app


def _doctor(home: Path, *args: str) -> tuple[int, dict]:
    res = runner.invoke(_app(), ["--json", "--home", str(home), "doctor", *args])
    return res.exit_code, json.loads(res.stdout)


def _by_name(doc: dict) -> dict[str, dict]:
    return {c["name"]: c for c in doc["checks"]}


def _record(seed: int = 0, n: int = 100) -> TrialRecord:
    """A synthetic 1 s trial at 100 Hz that passes the store's validation."""
    rng = np.random.default_rng(seed)
    return TrialRecord(
        t_ns=np.arange(n, dtype=np.int64) * 10_000_000,
        position=np.column_stack([np.zeros(n), np.zeros(n), 0.1 - 1e-4 * np.arange(n)]),
        orientation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        force=rng.normal(size=(n, 3)), torque=rng.normal(size=(n, 3)) * 0.01,
        metadata={"object": "cake", "source": "sim", "seed": seed,
                  "controller": {"name": "fixed", "params": {"speed": 0.01}}},
    )


def _store_one(home: Path, src: Path) -> str:
    write_trial(src, _record())
    with TrialStore(Home(home)) as store:
        (result,) = ingest(store, [src], IngestOptions()).results
    assert result.status == "added", result.reason
    return result.trial_id


def test_fresh_home_environment_passes(tmp_path):
    code, doc = _doctor(tmp_path / "home")
    checks = _by_name(doc)
    assert code == 0 and doc["ok"] is True
    assert list(checks) == [*ENV_CHECKS, "store", "reports-scratch", "runs"]
    assert all(c["status"] in ("ok", "warn") for c in doc["checks"]), doc
    assert all(c["fix"] == "" for c in doc["checks"] if c["status"] == "ok")
    assert "no store yet" in checks["store"]["detail"]
    assert not (tmp_path / "home").exists()  # doctor only looks


def test_human_output_one_line_per_check(tmp_path):
    res = runner.invoke(_app(), ["--home", str(tmp_path), "doctor", "--min-free-gb", "1e12"])
    assert res.exit_code == 0, res.output  # a warning alone does not fail
    lines = res.stdout.splitlines()
    assert lines[0].startswith("ok") and "python" in lines[0]
    warn = next(i for i, line in enumerate(lines) if line.startswith("warn"))
    assert "free-disk" in lines[warn] and lines[warn + 1].strip().startswith("→")
    assert lines[-1].endswith("0 failed")


def test_stored_trial_passes_then_corruption_fails_naming_the_trial(tmp_path):
    home = tmp_path / "home"
    trial_id = _store_one(home, tmp_path / "t.mcap")
    code, doc = _doctor(home)
    checks = _by_name(doc)
    assert code == 0, doc
    assert [n for n in checks if n.startswith("store")] == ["store-catalog", "store-trials", "store-orphans",
                                                            "store-blocks", "store-scratch"]
    assert all(checks[n]["status"] == "ok" for n in checks if n.startswith("store")), doc
    assert "1 of 1 trials verified" in checks["store-trials"]["detail"]

    path = Home(home).trial_path(trial_id)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    code, doc = _doctor(home)
    trials = _by_name(doc)["store-trials"]
    assert code == 1 and doc["ok"] is False
    assert trials["status"] == "fail" and "1 damaged" in trials["detail"]
    assert trial_id[:12] in trials["fix"] and str(path) in trials["fix"] and "t.mcap" in trials["fix"]

    path.unlink()
    code, doc = _doctor(home)
    assert code == 1 and "1 missing" in _by_name(doc)["store-trials"]["detail"]
    code, doc = _doctor(home, "--no-store")  # the store is not looked at
    assert code == 0 and _by_name(doc)["store"]["detail"] == "skipped (--no-store)"


def test_orphans_and_leftover_temporaries_warn_and_stay(tmp_path):
    home = tmp_path / "home"
    _store_one(home, tmp_path / "t.mcap")
    h = Home(home)
    orphan_id = write_trial(tmp_path / "o.mcap", _record(seed=1))
    orphan = h.trial_path(orphan_id)
    orphan.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(tmp_path / "o.mcap", orphan)
    junk = h.trials / "notes.txt"
    junk.write_text("not a trial")
    leftover = h.tmp / "tmp-999999999-copy.part"  # above any pid_max: its writer is gone
    leftover.write_bytes(b"half a trial")

    code, doc = _doctor(home)
    checks = _by_name(doc)
    assert code == 0, doc  # warnings only
    assert checks["store-trials"]["status"] == "ok"
    orphans = checks["store-orphans"]
    assert orphans["status"] == "warn" and "1 trial file(s) not in the catalog" in orphans["detail"]
    assert str(orphan) in orphans["fix"] and "ingest" in orphans["fix"] and str(junk) in orphans["detail"]
    scratch = checks["store-scratch"]
    assert scratch["status"] == "warn" and "1 leftover temporary" in scratch["detail"]
    assert "delete" in scratch["fix"]
    assert leftover.exists() and orphan.exists()  # doctor only looks


def test_damaged_catalog_fails(tmp_path):
    home = tmp_path / "home"
    Home(home).datasets.mkdir(parents=True)
    Home(home).catalog.write_bytes(b"this is not an sqlite database" * 100)
    code, doc = _doctor(home)
    catalog = _by_name(doc)["store-catalog"]
    assert code == 1 and catalog["status"] == "fail" and "trials rebuild-catalog" in catalog["fix"]
    assert "not recovered" not in catalog["fix"]  # the advice loses no dataset version


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores file permissions")
def test_unwritable_home_fails(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    home.chmod(0o500)
    try:
        code, doc = _doctor(home)
    finally:
        home.chmod(0o700)
    writable = _by_name(doc)["home-writable"]
    assert code == 1 and writable["status"] == "fail" and "chmod" in writable["fix"]


def test_version_out_of_range_fails_naming_the_range(tmp_path, monkeypatch):
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, "version",
                        lambda name: "1.0" if name == "mujoco" else real(name))
    spec = doctor.requirements()["mujoco"]
    assert spec.startswith(">=")
    code, doc = _doctor(tmp_path)
    mujoco = _by_name(doc)["mujoco"]
    assert code == 1 and mujoco["status"] == "fail"
    assert "1.0" in mujoco["detail"] and f"mujoco{spec}" in mujoco["fix"]


def test_interrupted_and_killed_runs_warn_with_resume(tmp_path):
    runs = Home(tmp_path).runs
    for name, doc in {"a-done": {"status": "done"}, "b-stopped": {"status": "interrupted"},
                      "c-killed": {"status": "running", "pid": 999999999}}.items():
        (runs / name).mkdir(parents=True)
        (runs / name / "run.json").write_text(json.dumps({"format": FORMAT, "run_id": name, **doc}))
    check = doctor.check_runs(Home(tmp_path))
    assert check.status == "warn" and "3 runs" in check.detail
    assert "--resume" in check.fix and "b-stopped" in check.fix and "c-killed" in check.fix
    assert "a-done" not in check.fix


@pytest.mark.parametrize("version,spec,ok", [
    ("3.2", ">=3.2,<5", True), ("5.0", ">=3.2,<5", False), ("4.99.1", ">=3.2,<5", True),
    ("2.13.0+cpu", ">=2.2", True), ("0.41.0", ">=0.41,<0.42", True), ("0.42.0", ">=0.41,<0.42", False),
    ("1.4.2", "~=1.4", True), ("2.0", "~=1.4", False), ("1.4.2", "==1.4.*", True), ("1.5", "==1.4.*", False),
    ("3.11.7", ">=3.11,<3.14", True), ("1.0", "!=1.0", False),
    ("0.42.0rc1", ">=0.41", True),  # an installed pre-release is in range like its release
    ("not a version", ">=1", False), ("1.0", "=>1", False),  # neither PEP 440: not in range
])
def test_satisfies_reads_ranges_as_pip_does(version, spec, ok):
    assert doctor.satisfies(version, spec) is ok


def test_home_where_no_file_can_be_made_fails(tmp_path, monkeypatch):
    """The same failure as an unwritable home, also where the tests run as root."""
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(doctor.environment.tempfile, "mkstemp", refuse)
    code, doc = _doctor(tmp_path)
    writable = _by_name(doc)["home-writable"]
    assert code == 1 and writable["status"] == "fail" and "Permission denied" in writable["detail"]


def test_a_damaged_preprocessing_fails_naming_the_file(tmp_path):
    """(issue 16, defect 2)"""
    from tests.store.fixtures import sim_trial

    home = tmp_path / "home"
    logs = [sim_trial(tmp_path / f"c{i}.mcap", "cake", i, time_limit=2.0) for i in range(3)]
    for args in (["ingest", *map(str, logs)], ["dataset", "create", "d"], ["preprocess", "d@v1"]):
        assert CliRunner().invoke(cutlab_app, ["--home", str(home), *args]).exit_code == 0
    code, doc = _doctor(home)
    blocks = _by_name(doc)["store-blocks"]
    assert code == 0 and blocks["status"] == "ok" and "1 preprocessing" in blocks["detail"]
    shard = next((home / "datasets" / "d" / "v1").glob("pre-*/*.parquet"))
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0x01
    shard.write_bytes(bytes(data))
    code, doc = _doctor(home)
    blocks = _by_name(doc)["store-blocks"]
    assert code == 1 and blocks["status"] == "fail" and str(shard) in blocks["detail"]
    assert "cutlab preprocess" in blocks["fix"]


def test_killed_evaluations_leftovers_are_reported(tmp_path):
    """A killed eval's half-written trial logs (``.<name>.<pid>.part`` of a dead pid) are named, with
    the advice; a running writer's temporaries are not (issue 16, defect 14)."""
    import subprocess
    import sys

    home = tmp_path / "home"
    trials = home / "reports" / "eval-0123456789" / "trials"
    trials.mkdir(parents=True)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    left = trials / f".cake-mpc-s1.mcap.{dead}.part"
    left.write_bytes(b"half")
    (trials / f".cake-mpc-s2.mcap.{os.getpid()}.part").write_bytes(b"being written")  # alive: ours
    code, doc = _doctor(home)
    assert code == 0  # a warning, not a failure
    check = _by_name(doc)["reports-scratch"]
    assert check["status"] == "warn" and "1 leftover temporary" in check["detail"]
    assert "eval-0123456789/trials/.cake-mpc-s1" in check["detail"] and str(left) in check["fix"]
    assert left.exists()  # doctor only looks


def test_an_optional_package_missing_is_a_note_not_a_failure(monkeypatch):
    """(issue 18) mcap-ros2-support, gymnasium and ray are extras: absent, doctor says what for."""
    from cutlab.doctor import environment

    real = importlib.metadata.version

    def version(name):
        if name == "gymnasium":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "version", version)
    check = next(c for c in environment.check_packages() if c.name == "gymnasium")
    assert check.status == "ok" and "optional, not installed" in check.detail and "gym extra" in check.detail



def test_a_home_behind_a_loop_of_links_fails(tmp_path):
    """Issue 32 item 10: with l1 -> l2 -> l1 the home was reported creatable."""
    from cutlab.doctor.check import FAIL
    from cutlab.doctor.environment import check_home

    (tmp_path / "l1").symlink_to("l2")
    (tmp_path / "l2").symlink_to("l1")
    for home in (tmp_path / "l1", tmp_path / "l1" / "sub"):
        (first, *_) = check_home(home, 0.0)
        assert first.status == FAIL and "l1 is a link that leads nowhere (to l2" in first.detail, first
    (tmp_path / "gone").symlink_to("nothing")
    (first, *_) = check_home(tmp_path / "gone", 0.0)
    assert first.status == FAIL and "to nothing" in first.detail
