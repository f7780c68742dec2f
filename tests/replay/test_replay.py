"""``cutlab replay`` on a real potato run with a model trained on the real runs: the per-horizon
error table is the one ``cutlab runs evaluate`` gives on that run's windows, and the MPC's plans on
the log come with a recording that verifies (issue 17)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cutlab.cli import app

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real-cutting"
RUNS = ("12_05/04", "12_05/09", "12_05/10", "12_05/19", "06_05/12", "06_05/13")
runner = CliRunner()

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")


def cli(home: Path, *args: str) -> dict:
    res = runner.invoke(app, ["--home", str(home), "--json", *args])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    home = tmp_path_factory.mktemp("replay")
    files = cli(home, "ingest", *(str(REAL / r) for r in RUNS), "--descriptions",
                str(REAL / "descriptions.csv"))["files"]
    cli(home, "dataset", "create", "real")
    cli(home, "preprocess", "real@v1")
    (home / "tiny.toml").write_text("[train]\nae_epochs = 2\nsingle_epochs = 2\nfull_epochs = 2\n"
                                    "horizon = 3\n[model]\nencoder_hidden = 16\nrnn_units = 8\n")
    run = cli(home, "train", "--dataset", "real@v1", "--config", str(home / "tiny.toml"), "--name", "tiny")
    potato = next(f for f in files if f["object"] == "potato")
    return home, run["run_id"], potato["trial_id"]


def test_replay_table_equals_runs_evaluate_on_that_runs_windows(trained):
    home, run, trial = trained
    cli(home, "dataset", "create", "one", "--trials", trial)
    cli(home, "preprocess", "one@v1")
    evaluated = cli(home, "runs", "evaluate", run, "--dataset", "one@v1", "--split", "all")
    replayed = cli(home, "replay", trial[:12], "--run", run, "--mpc", "samples=64")
    assert replayed["windows"] == evaluated["windows"] > 0
    assert replayed["horizon_rmse_mm"] == evaluated["horizon_rmse_mm"]
    assert set(replayed["horizon_rmse_mm"]) == {"model", "zero", "constant_velocity", "linear"}
    # The plans the MPC would have chosen on that log, with their latency, in a verified recording.
    from cutlab.viz.recording import verify_recording

    assert replayed["plans"] > 0 and replayed["plan_latency_ms_p99"] >= replayed["plan_latency_ms_p50"] > 0
    verify_recording(Path(replayed["recording"]))
    folder = Path(replayed["folder"])
    assert (folder / "replay.md").read_text().count("model") == 1 and (folder / "plans.mpc.npz").exists()


def test_replay_refuses_what_it_cannot_do(trained, tmp_path):
    home, run, trial = trained
    res = runner.invoke(app, ["--home", str(home), "replay", trial[:12], "--run", "nope"])
    assert res.exit_code == 2 and "nope" in res.output
    res = runner.invoke(app, ["--home", str(home), "replay", str(tmp_path / "x.mcap"), "--run", run])
    assert res.exit_code == 2 and "no such file" in res.output


def test_long_steps_show_progress_on_stderr_and_none_under_json(trained):
    """issue 31 item 3: `runs evaluate` and `replay` say how far they are (stderr), not under --json."""
    home, run, trial = trained
    cli(home, "dataset", "create", "two", "--trials", trial)
    cli(home, "preprocess", "two@v1")
    res = runner.invoke(app, ["--home", str(home), "runs", "evaluate", run, "--dataset", "two@v1",
                              "--split", "all"])
    assert res.exit_code == 0 and "evaluating" in res.stderr, res.output
    res = runner.invoke(app, ["--home", str(home), "replay", trial[:12], "--run", run, "--mpc", "samples=16"])
    assert res.exit_code == 0 and "evaluating" in res.stderr and "planning" in res.stderr, res.output
    res = runner.invoke(app, ["--home", str(home), "--json", "runs", "evaluate", run, "--dataset", "two@v1",
                              "--split", "all"])
    assert res.exit_code == 0 and "evaluating" not in res.stderr and "━" not in res.stderr
