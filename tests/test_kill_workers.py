"""A killed parent leaves no workers behind (issue 16, defect 4), and a re-run completes to the same
results with no scratch files left."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not Path("/proc").exists(), reason="needs /proc to find the workers")


def _children(pid: int) -> set[int]:
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _kill_mid_run(args: list[str], started: callable) -> set[int]:
    """Start ``cutlab ARGS``; once ``started()`` and two workers run, SIGKILL it; its workers."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "cutlab.cli", *args], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    t0 = time.monotonic()
    while p.poll() is None and time.monotonic() - t0 < 120:
        workers |= _children(p.pid)
        if len(workers) >= 2 and started():
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run finished before it could be killed"
    p.send_signal(signal.SIGKILL)
    p.wait()
    return workers


def _no_survivors(workers: set[int]) -> None:
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "workers outlived their killed parent by 10 s"


def test_a_killed_collect_leaves_no_worker_and_resumes_to_the_same_logs(tmp_path):
    from typer.testing import CliRunner

    from cutlab.cli import app

    out = tmp_path / "out"
    args = ["collect", "--objects", "carrot", "--trials-per-object", "16", "--seed", "2", "--out", str(out),
            "--param", "time_limit=20"]
    workers = _kill_mid_run([*args, "--workers", "2"], lambda: any(out.glob("*.mcap")))
    _no_survivors(workers)
    res = CliRunner().invoke(app, [*args, "--workers", "2"])
    assert res.exit_code == 0, res.output
    clean = tmp_path / "clean"
    res = CliRunner().invoke(app, [*args[:-4], "--out", str(clean), "--param", "time_limit=20",
                                   "--workers", "1"])
    assert res.exit_code == 0, res.output
    resumed = {p.name: p.read_bytes() for p in out.glob("*.mcap")}
    assert len(resumed) == 16 and resumed == {p.name: p.read_bytes() for p in clean.glob("*.mcap")}
    assert not [p for p in out.iterdir() if p.suffix in (".part", ".tmp") or ".part" in p.name]


def test_a_killed_eval_leaves_no_worker(tmp_path):
    from tests.eval.campaign_helpers import tiny_run

    run = tiny_run(tmp_path)
    tuning = tmp_path / "reports" / "tuning"
    args = ["--home", str(tmp_path), "eval", "--run", run, "--objects", "carrot,zucchini", "--trials", "2",
            "--tuning-candidates", "8", "--tuning-seeds", "2", "--mpc", "samples=32",
            "--param", "time_limit=20", "--workers", "2"]
    workers = _kill_mid_run(args, lambda: any(tuning.glob("*.partial.jsonl")))
    _no_survivors(workers)
