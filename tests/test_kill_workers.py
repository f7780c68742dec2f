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


def _dead_pid() -> int:
    return int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True, check=True).stdout)


def _leftovers(folder: Path) -> list[Path]:
    """Scratch a run could leave: temporaries of any writer (dead or not: the run is over)."""
    return [p for p in folder.rglob("*")
            if p.is_file() and (p.name.endswith((".part", ".tmp")) or ".partial" in p.name)]


def _stable(results_file: Path):
    """A campaign's results without what a re-run legitimately changes (timings)."""
    import pandas as pd

    df = pd.read_parquet(results_file)
    keep = [c for c in df.columns if "latency" not in c and c != "wall_time_s"]
    return df[keep].sort_values(["object", "controller", "seed"]).reset_index(drop=True)


def test_a_killed_eval_leaves_no_worker_and_resumes_to_the_same_results(tmp_path):
    from typer.testing import CliRunner

    from cutlab.cli import app
    from tests.eval.campaign_helpers import small_eval, twin_homes

    home, clean_home, run = twin_homes(tmp_path)
    reports = home / "reports"
    args = small_eval(run, "carrot,zucchini")
    # Killed in the trial phase, once the first evaluation trial is stored.
    workers = _kill_mid_run(["--home", str(home), *args],
                            lambda: any(reports.glob("eval-*/trials/*.mcap")))
    _no_survivors(workers)
    # A kill during a log's write leaves its temporary (the driver writes atomically): as if here.
    (trials,) = reports.glob("eval-*/trials")
    half = trials / f".carrot-mpc-s10001.mcap.{_dead_pid()}.part"
    half.write_bytes(b"half a log")
    res = CliRunner().invoke(app, ["--home", str(home), "--json", *args])
    assert res.exit_code == 0, res.output
    assert not half.exists()
    res_clean = CliRunner().invoke(app, ["--home", str(clean_home), "--json", *args[:-2], "--workers", "1"])
    assert res_clean.exit_code == 0, res_clean.output
    (folder,) = reports.glob("eval-*")
    (clean_folder,) = (clean_home / "reports").glob("eval-*")
    assert folder.name == clean_folder.name
    a, b = _stable(folder / "results.parquet"), _stable(clean_folder / "results.parquet")
    assert len(a) == 2 * 3 * 2 and a.equals(b)
    assert not _leftovers(reports), _leftovers(reports)


REAL = ROOT.parent / "shared" / "real-cutting"


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
def test_a_killed_calibrate_leaves_no_worker_and_reruns_to_the_same_fit(tmp_path):
    from typer.testing import CliRunner

    from cutlab.cli import app

    home = tmp_path / "home"
    runs = [str(REAL / r) for r in ("12_05/04", "12_05/09", "12_05/10", "12_05/19")]
    runner = CliRunner()
    assert runner.invoke(app, ["--home", str(home), "ingest", *runs, "--descriptions",
                               str(REAL / "descriptions.csv")]).exit_code == 0
    assert runner.invoke(app, ["--home", str(home), "dataset", "create", "yumi"]).exit_code == 0
    args = ["--home", str(home), "calibrate", "--dataset", "yumi@v1", "--object", "potato", "--budget", "3",
            "--seed", "7"]
    t0 = [None]

    def a_while_in() -> bool:  # workers replaying for a second
        t0[0] = t0[0] or time.monotonic()
        return time.monotonic() - t0[0] > 1.0

    workers = _kill_mid_run([*args, "--out", str(tmp_path / "killed"), "--workers", "2"], a_while_in)
    _no_survivors(workers)
    fits = {}
    for name, w in (("killed", "2"), ("clean", "1")):
        res = runner.invoke(app, ["--json", *args, "--out", str(tmp_path / name), "--workers", w])
        assert res.exit_code == 0, res.output
        fits[name] = (tmp_path / name / "potato.toml").read_bytes()
        assert not _leftovers(tmp_path / name), _leftovers(tmp_path / name)
    assert fits["killed"] == fits["clean"]
    assert not _leftovers(home)
