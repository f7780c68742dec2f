"""MLflow tracking of a tiny training run and a tiny campaign, read back with MLflow's own client."""

from __future__ import annotations

import sys

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.errors import InputError
from cutlab.model.stages import STAGES, RunConfig, load_config
from cutlab.model.train import train_run
from cutlab.paths import Home
from cutlab.workflows.tracking import TrackingConfig, track_campaign, track_training, tracking_uri
from tests.model.helpers import synthetic_pre

mlflow_tracking = pytest.importorskip("mlflow.tracking")
MLFLOW = TrackingConfig(backend="mlflow")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    import torch

    from cutlab.model.runs import create_run

    torch.set_num_threads(1)
    home = Home(tmp_path_factory.mktemp("home"))
    folder = synthetic_pre(home.root / "datasets" / "syn" / "v1" / "pre-000000000000")
    mcfg, tcfg = load_config(None, 4, {"ae_epochs": 2, "single_epochs": 3, "full_epochs": 2, "horizon": 2,
                                       "batch_size": 16})
    run_dir = create_run(home, folder, RunConfig(mcfg, tcfg), STAGES, "tracked")
    train_run(home, run_dir)
    return home, run_dir


def _client(home):
    client = mlflow_tracking.MlflowClient(tracking_uri=tracking_uri(home, MLFLOW))
    return client, client.get_experiment_by_name("cutlab").experiment_id


def test_training_run_reads_back(trained):
    home, run_dir = trained
    res = CliRunner().invoke(app, ["--home", str(home.root), "--json", "train", "--resume", run_dir.name,
                                   "--track", "mlflow"])
    assert res.exit_code == 0, res.output
    assert (home.root / "mlflow.db").is_file() and (home.root / "mlartifacts").is_dir()
    client, exp = _client(home)
    runs = client.search_runs([exp], filter_string=f"tags.`cutlab.id` = '{run_dir.name}'")
    assert len(runs) == 1
    run = runs[0]
    assert run.info.status == "FINISHED" and run.data.tags["cutlab.kind"] == "training"
    assert run.data.params["dataset.ref"] == "syn@v1" and run.data.params["train.single_epochs"] == "3"
    # Per epoch per stage, the values of the run's own metrics.parquet, step = epoch.
    rows = pq.read_table(run_dir / "metrics.parquet").to_pylist()
    for stage in STAGES:
        for split in ("train", "val"):
            mine = sorted((r["epoch"], r["value"]) for r in rows
                          if (r["stage"], r["split"], r["metric"]) == (stage, split, "mse"))
            history = sorted((m.step, m.value) for m in client.get_metric_history(
                run.info.run_id, f"{stage}/{split}_mse"))
            assert [e for e, _ in history] == [e for e, _ in mine]
            assert [v for _, v in history] == pytest.approx([v for _, v in mine])
    assert len(client.get_metric_history(run.info.run_id, "single/val_mse")) == 3
    assert len(client.get_metric_history(run.info.run_id, "eval/model_rmse_mm")) == 2  # one per block
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"run.json", "metrics.parquet", "training_curves.png", "model"} <= artifacts


def test_tracking_again_replaces_the_mlflow_run(trained):
    home, run_dir = trained
    first = track_training(home, run_dir, MLFLOW)
    second = track_training(home, run_dir, MLFLOW)
    client, exp = _client(home)
    active = client.search_runs([exp], filter_string=f"tags.`cutlab.id` = '{run_dir.name}'")
    assert [r.info.run_id for r in active] == [second.mlflow_run_id] != [first.mlflow_run_id]
    assert len(client.get_metric_history(second.mlflow_run_id, "single/val_mse")) == 3  # not 6


def test_campaign_reads_back(tmp_path):
    from cutlab.eval.protocol import CampaignConfig
    from cutlab.parallel import Backend
    from cutlab.rig.config import RigConfig
    from cutlab.workflows.campaign import run_campaign
    from tests.eval.campaign_helpers import tiny_run

    home = Home(tmp_path)
    cfg = CampaignConfig(runs=(tiny_run(tmp_path),), objects=("cake",), trials=2, controllers=("baseline",),
                         backend=Backend(workers=1), tune_baseline=False, rig=RigConfig(time_limit=3.0))
    result = run_campaign(cfg, home)
    tracked = track_campaign(home, result.folder, MLFLOW)
    client, _ = _client(home)
    run = client.get_run(tracked.mlflow_run_id)
    assert run.data.tags["cutlab.id"] == result.campaign and run.data.tags["cutlab.kind"] == "campaign"
    (row,) = result.summary
    assert run.data.metrics["cake/baseline/rate_mm_s"] == pytest.approx(row.rate_mean)
    assert run.data.metrics["cake/baseline/trials"] == 2
    assert run.data.params["rig.time_limit"] == "3.0" and run.data.params["seeds"] == "10000,10001"
    assert {"campaign.json", "results.parquet", "report.html"} <= {
        a.path for a in client.list_artifacts(run.info.run_id)}


def test_off_bad_and_missing(trained, monkeypatch):
    home, run_dir = trained
    assert track_training(home, run_dir, TrackingConfig()) is None
    res = CliRunner().invoke(app, ["--home", str(home.root), "train", "--resume", run_dir.name,
                                   "--track", "wandb"])
    assert res.exit_code == 2 and "--track" in res.output and "wandb" in res.output
    cli = ["--home", str(home.root), "train", "--resume", run_dir.name, "--track", "mlflow", "--track-uri"]
    res = CliRunner().invoke(app, [*cli, "foo://x"])
    assert res.exit_code == 2 and "--track-uri" in res.output and "foo://x" in res.output
    res = CliRunner().invoke(app, [*cli, "http://127.0.0.1:9"])  # nothing listens on the discard port
    assert res.exit_code == 2 and "no MLflow server answers there" in res.output
    # A store that fails after the work: exit 1, the run named as saved, no traceback.
    res = CliRunner().invoke(app, [*cli, "sqlite:////proc/no-such/mlflow.db"])
    assert res.exit_code == 1 and f"{run_dir} is saved" in res.output and "Traceback" not in res.output
    monkeypatch.setitem(sys.modules, "mlflow.tracking", None)  # MLflow not installed
    with pytest.raises(InputError, match=r"pip install 'cutlab\[track\]'"):
        track_training(home, run_dir, MLFLOW)
    # Before any work: a campaign does not run to fail at tracking it.
    res = CliRunner().invoke(app, ["--home", str(home.root), "eval", "--run", "no-such-run",
                                   "--track", "mlflow"])
    assert res.exit_code == 2 and "cutlab[track]" in res.output and "no-such-run" not in res.output
