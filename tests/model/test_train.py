"""Staged training: losses fall, stages chain by value, resume is exact, packages load, bad files fail."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from cutlab.cli import app
from cutlab.config import to_table
from cutlab.data.windows import BlockDataset
from cutlab.errors import RESUME, InputError
from cutlab.model import cv as cv_mod
from cutlab.model import evaluate as evaluate_mod
from cutlab.model import runs as runs_mod
from cutlab.model import train as train_mod
from cutlab.model.checkpoints import load_torch
from cutlab.model.network import CELLS, DynamicsConfig, DynamicsNet
from cutlab.model.package import load_model
from cutlab.model.stages import STAGES, RunConfig, load_config
from cutlab.paths import Home
from tests.model.helpers import synthetic_kfold_pre, synthetic_pre
from tests.preprocess.helpers import cli, home_with, preprocess, runner
from tests.store.fixtures import sim_trial

torch.set_num_threads(1)
FAST = {"ae_epochs": 6, "single_epochs": 6, "full_epochs": 6, "horizon": 3, "batch_size": 16, "lr": 3e-3,
        "patience": 50}


class Stop(Exception):
    pass


# The documents as their JSON, as the files hold them.
def train_run(*args, **kw) -> dict:
    return train_mod.train_run(*args, **kw).to_dict()


def train_cv(*args, **kw) -> dict:
    return cv_mod.train_cv(*args, **kw).to_dict()


def create_run(home, folder, mcfg, tcfg, stages, name):
    return runs_mod.create_run(home, folder, RunConfig(mcfg, tcfg), stages, name)


def create_cv(home, folder, mcfg, tcfg, stages, name):
    return cv_mod.create_cv(home, folder, RunConfig(mcfg, tcfg), stages, name)


def evaluate(*args, **kw) -> dict:
    return to_table(evaluate_mod.evaluate(*args, **kw))


@pytest.fixture
def home(tmp_path: Path) -> Home:
    synthetic_pre(tmp_path / "datasets" / "syn" / "v1" / "pre-000000000000")
    return Home(tmp_path)


def _new(home: Home, stages=STAGES, name: str = "t", **over) -> Path:
    folder = home.root / "datasets" / "syn" / "v1" / "pre-000000000000"
    mcfg, tcfg = load_config(None, 4, {**FAST, **over})
    return create_run(home, folder, mcfg, tcfg, stages, name)


def _ck(run: Path, stage: str) -> dict:
    return load_torch(run / "stages" / stage / "checkpoint.pt", "checkpoint")


def test_network_shapes_all_cells():
    x, v, f = torch.randn(2, 4, 6), torch.randn(2, 3, 4, 3), torch.randn(2, 3, 4, 3)
    for cell in CELLS:
        net = DynamicsNet(DynamicsConfig(block_size=4, rnn_cell=cell))
        pred, _ = net.rollout(x, v, f)
        assert pred.shape == (2, 3, 4, 3)
        assert net.single_step(x, v[:, 0]).shape == (2, 4, 3)
        assert net.reconstruct(x).shape == (2, 4, 6) and net.encode(x).shape == (2, 3)
        # one step of the rollout is `step`; feeding back the prediction gives step 2
        p1, h1 = net.step(x, v[:, 0])
        p2, _ = net.step(torch.cat([p1, f[:, 0]], -1), v[:, 1], h1)
        assert torch.allclose(pred[:, 0], p1) and torch.allclose(pred[:, 1], p2)
    for flags in ({"use_rnn": False}, {"use_input": False}, {"use_latent": False},
                  {"state_branch_from": "latent"}):
        assert DynamicsNet(DynamicsConfig(block_size=4, **flags)).rollout(x, v, f)[0].shape == (2, 3, 4, 3)
    with pytest.raises(InputError, match="rnn_cell"):
        DynamicsConfig(rnn_cell="transformer")


@pytest.mark.parametrize("layers", [1, 2, 3])
def test_the_rnn_cell_step_is_nn_rnn_bit_for_bit(layers):
    """recur runs a tanh RNN as its cell equations: the outputs, the state and the gradients of
    nn.RNN itself, exactly (so training is unchanged by it)."""
    torch.manual_seed(layers)
    net = DynamicsNet(DynamicsConfig(block_size=4, rnn_layers=layers, rnn_units=5, encoder_hidden=6))
    x = torch.randn(7, 4, 6)
    for hidden in (None, torch.randn(layers, 7, 5)):
        out, h = net.recur(x, hidden)
        seq = net.encode(x).unsqueeze(1)
        ref_y, ref_h = net.rnn(seq, hidden)
        assert torch.equal(out, ref_y[:, 0]) and torch.equal(h, ref_h)
        grads = torch.autograd.grad((out * out).sum() + h.sum(), list(net.rnn.parameters()))
        ref = torch.autograd.grad((ref_y[:, 0] * ref_y[:, 0]).sum() + ref_h.sum(), list(net.rnn.parameters()))
        assert all(torch.equal(a, b) for a, b in zip(grads, ref, strict=True))


def test_stages_reduce_loss_and_chain_by_value(home: Home):
    run = _new(home)
    doc = train_run(home, run)
    assert doc["status"] == "done" and all(doc["stages"][s]["status"] == "done" for s in STAGES)
    m = pq.read_table(run / "metrics.parquet").to_pandas()
    assert set(m.columns) == {"stage", "epoch", "split", "metric", "value"}
    for s in STAGES:
        tr = m[(m.stage == s) & (m.split == "train")].sort_values("epoch").value.to_numpy()
        assert len(tr) == FAST[f"{s}_epochs"] and tr[-1] < tr[0], (s, tr)
    # The curves as a picture beside the numbers (issue 18): a PNG, one panel per stage.
    png = (run / "training_curves.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 5000
    ae, single, full = (_ck(run, s) for s in STAGES)
    for k, w in ae["best_model"].items():
        if k.startswith("encoder."):
            assert torch.equal(single["init_model"][k], w), k
    for k, w in single["best_model"].items():
        assert torch.equal(full["init_model"][k], w), k
    # the packaged weights are the last stage's best
    weights = torch.load(run / "model" / "weights.pt", weights_only=True)
    assert all(torch.equal(weights[k], full["best_model"][k]) for k in weights)
    meta = json.loads((run / "model" / "model.json").read_text())
    assert meta["block_size"] == 4 and meta["rate_hz"] == 100.0 and meta["stats"]["order"][0] == "pos_x"


@pytest.mark.parametrize("stop_at", [("ae", 3), ("full", 2)])
def test_resume_after_kill_gives_same_weights(home: Home, stop_at):
    ref = _new(home, name="ref")
    train_run(home, ref)
    run = _new(home, name="killed")

    def hook(stage: str, epoch: int, val: float) -> None:
        if (stage, epoch) == stop_at:
            raise Stop

    with pytest.raises(Stop):
        train_run(home, run, hook=hook)
    doc = json.loads((run / "run.json").read_text())
    assert doc["status"] == "interrupted" and doc["stages"][stop_at[0]]["status"] == "interrupted"
    assert _ck(run, stop_at[0])["epoch"] == stop_at[1]
    train_run(home, run)
    a = torch.load(ref / "model" / "weights.pt", weights_only=True)
    b = torch.load(run / "model" / "weights.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    ma = pq.read_table(ref / "metrics.parquet").to_pandas()
    mb = pq.read_table(run / "metrics.parquet").to_pandas()
    assert ma.equals(mb)


def test_an_interrupt_while_the_run_is_packaged_leaves_it_interrupted_and_resumable(home: Home, monkeypatch):
    """Issue 32: the package and the run's evaluation (seconds: the ARX fit, the plots) were
    written after the stages' clean-up, so an interrupt or memory running out there left the run
    'running' with no word on resuming. Now it is 'interrupted', and --resume finishes it to the
    weights of an uninterrupted run."""
    ref = _new(home, name="ref")
    train_run(home, ref)
    run = _new(home, name="packaging")

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_mod, "write_run_evaluation", stop)
    with pytest.raises(KeyboardInterrupt) as caught:
        train_run(home, run)
    assert f"cutlab train --resume {run.name}" in getattr(caught.value, RESUME)
    doc = json.loads((run / "run.json").read_text())
    assert doc["status"] == "interrupted" and {s["status"] for s in doc["stages"].values()} == {"done"}
    monkeypatch.undo()
    train_run(home, run)
    assert json.loads((run / "run.json").read_text())["status"] == "done"
    a = torch.load(ref / "model" / "weights.pt", weights_only=True)
    b = torch.load(run / "model" / "weights.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_package_loads_in_fresh_process(home: Home, tmp_path: Path):
    run = _new(home, stages=("single", "full"), full_epochs=2, single_epochs=2)
    train_run(home, run)
    g = torch.Generator().manual_seed(5)
    x, v, f = torch.randn(3, 4, 6, generator=g), torch.randn(3, 2, 4, 3, generator=g), torch.randn(
        3, 2, 4, 3, generator=g)
    torch.save({"x": x, "v": v, "f": f}, tmp_path / "in.pt")
    net, _ = load_model(run / "model")
    with torch.no_grad():
        here = net.rollout(x, v, f)[0].numpy()
    code = ("import sys, torch, numpy as np; from cutlab.model.package import load_model; "
            "net, _ = load_model(sys.argv[1]); d = torch.load(sys.argv[2], weights_only=True); "
            "np.save(sys.argv[3], net.rollout(d['x'], d['v'], d['f'])[0].detach().numpy())")
    subprocess.run([sys.executable, "-c", code, str(run / "model"), str(tmp_path / "in.pt"),
                    str(tmp_path / "out.npy")], check=True, cwd=Path(__file__).resolve().parents[2])
    np.testing.assert_array_equal(np.load(tmp_path / "out.npy"), here)


def test_corrupt_and_mismatched_checkpoints(home: Home):
    run = _new(home, stages=("ae",))

    def hook(stage, epoch, val):
        if epoch == 2:
            raise Stop

    with pytest.raises(Stop):
        train_run(home, run, hook=hook)
    path = run / "stages" / "ae" / "checkpoint.pt"
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])
    with pytest.raises(InputError, match="corrupt or unreadable checkpoint"):
        train_run(home, run)
    path.write_bytes(good)
    doc = json.loads((run / "run.json").read_text())
    doc["config"]["train"]["lr"] = 0.5
    (run / "run.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"another configuration \(differs in train.lr\)"):
        train_run(home, run)
    with pytest.raises(InputError, match="corrupt or unreadable model weights"):
        from tests.mpc.helpers import tiny_meta

        tiny_meta(m=4).save(home.root / "m")
        (home.root / "m" / "weights.pt").write_bytes(b"not a zip")
        load_model(home.root / "m")


def test_config_errors(tmp_path: Path):
    bad = tmp_path / "c.toml"
    bad.write_text("[model]\nrnn_units = 0\n")
    with pytest.raises(InputError, match="rnn_units"):
        load_config(bad, 4)
    bad.write_text("[train]\nepochs = 3\n")
    with pytest.raises(InputError, match="unknown key"):
        load_config(bad, 4)
    bad.write_text("[model]\nblock_size = 5\n")
    with pytest.raises(InputError, match="block_size"):
        load_config(bad, 4)


@pytest.fixture(scope="module")
def sim_home(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("simhome")
    logs = [sim_trial(d / f"cake-{s}.mcap", "cake", s, time_limit=2.0) for s in range(3)]
    return home_with(d / "home", logs)


def test_cli_train_runs_and_no_absolute_paths(sim_home: Path, tmp_path: Path):
    res = cli(sim_home, "train", "--dataset", "d@v1")
    assert res.exit_code == 2 and "cutlab preprocess d@v1" in res.output
    preprocess(sim_home, "--block-size", "5")
    cfg = tmp_path / "small.toml"
    cfg.write_text("[model]\nrnn_cell = 'gru'\n[train]\nae_epochs = 2\nsingle_epochs = 2\nfull_epochs = 2\n"
                   "horizon = 2\n")
    res = cli(sim_home, "train", "--dataset", "d@v1", "--config", str(cfg), "--name", "cli")
    assert res.exit_code == 0, res.output
    run_id = json.loads(res.stdout)["run_id"]
    run = sim_home / "runs" / run_id
    assert {p.name for p in run.iterdir()} == {"run.json", "metrics.parquet", "training_curves.png", "stages",
                                               "model", "evaluation.json", "error_vs_horizon.png"}
    ev = json.loads((run / "evaluation.json").read_text())
    assert set(ev) >= {"run_id", "dataset", "split", "horizon_rmse_mm"} and ev["split"] == "test"
    assert ev["run_id"] == run_id and ev["dataset"] == "d@v1"
    assert all(len(v) == 2 for v in ev["horizon_rmse_mm"].values())
    assert (run / "error_vs_horizon.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(res.stdout)["evaluation"]["horizon_rmse_mm"] == ev["horizon_rmse_mm"]
    for p in run.rglob("*"):
        if p.is_file():
            data = p.read_bytes()
            assert str(sim_home.resolve()).encode() not in data and str(tmp_path).encode() not in data, p
    res = cli(sim_home, "runs", "list")
    assert res.exit_code == 0 and json.loads(res.stdout)["runs"][0]["status"] == "done"
    table = runner.invoke(app, ["--home", str(sim_home), "runs", "list"]).stdout.splitlines()
    assert table[0].split()[:3] == ["run", "status", "dataset"]  # a header over its columns
    assert table[1].split()[:2] == [run_id, "done"]
    res = cli(sim_home, "runs", "evaluate", run_id, "--dataset", "d@v1")
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["horizon_rmse_mm"]["constant_velocity"]) == 2
    res = cli(sim_home, "runs", "evaluate", run_id, "--dataset", "d@v1", "--split", "train", "--save")
    assert res.exit_code == 0, res.output
    saved = json.loads((run / "evaluation-d-v1-train.json").read_text())
    assert saved["split"] == "train" and saved["horizon_rmse_mm"] == json.loads(res.stdout)["horizon_rmse_mm"]
    res = cli(sim_home, "runs", "show", run_id)
    assert res.exit_code == 0 and json.loads(res.stdout)["config"]["model"]["rnn_cell"] == "gru"
    assert json.loads(res.stdout)["evaluation"]["horizon_rmse_mm"] == ev["horizon_rmse_mm"]
    text = runner.invoke(app, ["--home", str(sim_home), "runs", "show", run_id])
    assert text.exit_code == 0 and "constant_velocity" in text.output
    assert "evaluation on d@v1 test" in text.output
    cfg2 = tmp_path / "lstm.toml"
    cfg2.write_text(cfg.read_text().replace("'gru'", "'lstm'"))
    res = cli(sim_home, "train", "--dataset", "d@v1", "--config", str(cfg2), "--name", "cli2")
    assert res.exit_code == 0, res.output
    other = json.loads(res.stdout)["run_id"]
    res = cli(sim_home, "runs", "compare", run_id, other)
    assert res.exit_code == 0, res.output
    cmp_out = json.loads(res.stdout)
    assert cmp_out["config_differences"] == {"model.rnn_cell": ["gru", "lstm"]}
    assert [r["run"] for r in cmp_out["runs"]] == [run_id, other]
    assert all(r["best_val"]["full"] is not None for r in cmp_out["runs"])
    res = cli(sim_home, "runs", "compare", run_id)
    assert res.exit_code == 2 and "at least two" in res.output
    res = cli(sim_home, "train", "--resume", run_id)  # a finished run: every stage is done, no-op
    assert res.exit_code == 0, res.output
    (run / "stages" / "full" / "checkpoint.pt").write_bytes(b"garbage")
    res = cli(sim_home, "train", "--resume", run_id)
    assert res.exit_code == 2 and "corrupt or unreadable checkpoint" in res.output
    res = cli(sim_home, "runs", "show", "nope")
    assert res.exit_code == 2 and "no such run" in res.output
    res = cli(sim_home, "train", "--dataset", "d@v1", "--stages", "ae,bogus")
    assert res.exit_code == 2 and "--stages" in res.output


def test_evaluate_against_baselines(home: Home):

    run = _new(home, stages=("single", "full"))
    train_run(home, run)
    out = evaluate(run / "model", home.root / "datasets" / "syn" / "v1" / "pre-000000000000")
    assert out["horizon"] == 3 and out["windows"] > 0
    r = out["horizon_rmse_mm"]
    assert set(r) == {"model", "zero", "constant_velocity", "linear"}
    assert all(len(v) == 3 and all(np.isfinite(v)) for v in r.values())
    assert r["linear"][0] < r["zero"][0]  # the synthetic dynamics are linear


def test_another_datasets_blocks_are_read_with_the_models_own_statistics(home: Home):
    """The same physical data normalised differently by its own preprocessing: the model and the
    baselines see the same numbers (they read the raw blocks with the package's statistics), and
    the zero-motion error is that of the raw data alone (a closed form)."""
    run = _new(home, stages=("single", "full"))
    train_run(home, run)
    own = home.root / "datasets" / "syn" / "v1" / "pre-000000000000"
    other = synthetic_pre(home.root / "datasets" / "other" / "v1" / "pre-000000000000", position_std=0.004)
    mine = evaluate(run / "model", own, "test")
    theirs = evaluate(run / "model", other, "test", train_folder=own)
    for method, values in mine["horizon_rmse_mm"].items():
        np.testing.assert_allclose(theirs["horizon_rmse_mm"][method], values, rtol=1e-5)
    ds = BlockDataset(other, "test", 3)
    rows = ds.starts[:, None] + np.arange(4)
    pos = ds.state_raw[rows][:, 1:, :, :3].astype(np.float64)  # blocks 1..3, relative positions (m)
    absolute = pos + np.cumsum(pos[:, :, -1:], axis=1) - pos[:, :, -1:]
    zero = np.sqrt(np.mean(absolute ** 2, axis=(0, 2, 3))) * 1e3
    np.testing.assert_allclose(theirs["horizon_rmse_mm"]["zero"], zero, rtol=1e-5)
    every = evaluate(run / "model", other, "all", train_folder=own)
    assert every["windows"] > theirs["windows"] and every["split"] == "all"


def test_no_evaluation_without_full_stage(home: Home):
    run = _new(home, stages=("ae", "single"), ae_epochs=1, single_epochs=1)
    doc = train_run(home, run)
    assert "evaluation" not in doc and not (run / "evaluation.json").exists()


def test_cross_validation_by_fold(tmp_path: Path):
    folder = synthetic_kfold_pre(tmp_path / "datasets" / "syn" / "v1" / "pre-111111111111", k=3)
    home = Home(tmp_path)
    mcfg, tcfg = load_config(None, 4, {**FAST, "ae_epochs": 2, "single_epochs": 2, "full_epochs": 2})
    with pytest.raises(InputError, match=r"train\.cv is off"):
        create_run(home, folder, mcfg, tcfg, STAGES, "x")
    with pytest.raises(InputError, match="not a k-fold"):
        synthetic_pre(tmp_path / "plain")
        create_cv(home, tmp_path / "plain", mcfg, tcfg, STAGES, "x")
    run = create_cv(home, folder, mcfg, tcfg, STAGES, "cv")
    doc = train_cv(home, run)
    assert doc["status"] == "done" and doc["kind"] == "cv" and doc["folds"] == 3
    cv = json.loads((run / "cv.json").read_text())
    assert [f["fold"] for f in cv["per_fold"]] == [0, 1, 2]
    for k in range(3):
        fdoc = json.loads((run / "folds" / str(k) / "run.json").read_text())
        assert fdoc["dataset"]["fold"] == k and "validation" in fdoc["holdout"]
        ev = json.loads((run / "folds" / str(k) / "evaluation.json").read_text())
        assert ev["fold"] == k and ev["horizon_rmse_mm"] == cv["per_fold"][k]["horizon_rmse_mm"]
        # 3 folds of 2 trials of 16 blocks, H = 3: fold k is the evaluation data, fold k+1 the
        # early-stopping data, the third fold trains; model selection never sees the test fold
        assert ev["windows"] == fdoc["stages"]["full"]["val_windows"] == 2 * 13
        assert fdoc["stages"]["full"]["train_windows"] == 2 * 13
        test_ids = set(BlockDataset(folder, "test", 3, fold=k).trial_ids)
        val_ids = set(BlockDataset(folder, "val", 3, fold=k).trial_ids)
        train_ids = set(BlockDataset(folder, "train", 3, fold=k).trial_ids)
        assert test_ids.isdisjoint(val_ids | train_ids) and val_ids.isdisjoint(train_ids)
        assert (run / "folds" / str(k) / "error_vs_horizon.png").exists()
    mean = cv["mean_horizon_rmse_mm"]
    assert set(mean) == {"model", "zero", "constant_velocity", "linear"}
    for key, vals in mean.items():
        np.testing.assert_allclose(vals, np.mean([f["horizon_rmse_mm"][key] for f in cv["per_fold"]], 0))
    res = runner.invoke(app, ["--home", str(tmp_path), "runs", "show", run.name])
    assert res.exit_code == 0, res.output
    assert "mean RMSE mm over 3 folds" in res.output and "fold2" in res.output
    res = cli(tmp_path, "runs", "show", run.name)
    assert json.loads(res.stdout)["cv"]["mean_horizon_rmse_mm"] == mean
    # a finished cross-validation resumes as a no-op with the same table
    res = cli(tmp_path, "train", "--resume", run.name)
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["cv"]["mean_horizon_rmse_mm"] == mean


def test_cli_cross_validation(sim_home: Path, tmp_path: Path):
    out = preprocess(sim_home, "--block-size", "5", "--folds", "3")
    res = cli(sim_home, "train", "--dataset", "d@v1", "--pre", out["config_hash"])
    assert res.exit_code == 2 and "--cv" in res.output
    cfg = tmp_path / "small.toml"
    cfg.write_text("[train]\nae_epochs = 1\nsingle_epochs = 1\nfull_epochs = 2\nhorizon = 2\n")
    res = cli(sim_home, "train", "--dataset", "d@v1", "--pre", out["config_hash"], "--cv", "--config",
              str(cfg), "--name", "cv")
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)
    run = sim_home / "runs" / got["run_id"]
    assert sorted(p.name for p in (run / "folds").iterdir()) == ["0", "1", "2"]
    assert len(got["cv"]["per_fold"]) == 3 and len(got["cv"]["mean_horizon_rmse_mm"]["model"]) == 2
    assert json.loads((run / "cv.json").read_text()) == got["cv"]


@pytest.mark.parametrize("threads, expect", [(None, 1), (2, 2)])
def test_training_runs_on_the_chosen_thread_count_and_restores_it(home: Home, threads, expect):
    from cutlab.model.threads import TRAIN_THREADS

    assert TRAIN_THREADS == 1
    before = torch.get_num_threads()
    seen = set()
    train_run(home, _new(home, name=f"threads-{expect}"), hook=lambda *_: seen.add(torch.get_num_threads()),
              threads=threads)
    assert seen == {expect}
    assert torch.get_num_threads() == before


def test_replicas_train_one_run_per_seed_and_are_found_again(home: Home):
    from cutlab.cli.train import parse_seeds
    from cutlab.model.stages import RunConfig
    from cutlab.workflows.train import train_replicas

    folder = home.root / "datasets" / "syn" / "v1" / "pre-000000000000"
    mcfg, tcfg = load_config(None, 4, {**FAST, "ae_epochs": 1, "single_epochs": 1, "full_epochs": 1})
    folders = train_replicas(home, folder, RunConfig(mcfg, tcfg), STAGES, "rep", (0, 3))
    docs = [runs_mod.RunDoc.load(d) for d in folders]
    assert [d.seed for d in docs] == [0, 3] and all(d.status == "done" for d in docs)
    assert all(d.run_id.startswith(f"rep-s{s}-") for d, s in zip(docs, (0, 3), strict=True))
    w0 = load_torch(home.runs / docs[0].run_id / "model" / "weights.pt", "weights")
    w3 = load_torch(home.runs / docs[1].run_id / "model" / "weights.pt", "weights")
    assert any(not torch.equal(w0[k], w3[k]) for k in w0)  # the seed reaches the weights
    again = train_replicas(home, folder, RunConfig(mcfg, tcfg), STAGES, "rep", (3, 0))
    assert [d.name for d in again] == [docs[1].run_id, docs[0].run_id]  # found, not retrained
    assert parse_seeds("2, 0,2") == (2, 0)
    for bad in ("", "a", "-1"):
        with pytest.raises(InputError, match=r"train\.seeds"):
            parse_seeds(bad)


def test_a_warm_started_run_begins_from_its_parents_weights(home: Home):
    parent = _new(home, name="parent", ae_epochs=1, single_epochs=1, full_epochs=1)
    train_run(home, parent)
    folder = home.root / "datasets" / "syn" / "v1" / "pre-000000000000"
    mcfg, tcfg = load_config(None, 4, {**FAST, "ae_epochs": 1, "single_epochs": 1, "full_epochs": 1})
    child = runs_mod.create_run(home, folder, RunConfig(mcfg, tcfg), STAGES, "child", parent=parent.name)
    doc = train_run(home, child)
    assert doc["parent"] == parent.name
    start = _ck(child, "ae")["init_model"]
    weights = load_torch(parent / "model" / "weights.pt", "weights")
    assert all(torch.equal(start[k], weights[k]) for k in weights)
    cold = _ck(parent, "ae")["init_model"]
    assert any(not torch.equal(start[k], cold[k]) for k in weights)
    from cutlab.model.runs import find_run

    sha = doc["dataset"]["manifest_sha256"]
    assert find_run(home, sha, RunConfig(mcfg, tcfg), parent=parent.name) == child
    assert find_run(home, sha, RunConfig(mcfg, tcfg)) != child
    with pytest.raises(InputError, match="no such run"):
        runs_mod.create_run(home, folder, RunConfig(mcfg, tcfg), STAGES, "x", parent="nope")


def test_a_warm_started_cross_validation_begins_every_fold_from_the_parent(tmp_path: Path):
    # "Does pretraining help?" judged on every fold: each fold's run starts from the parent's weights.
    home = Home(tmp_path)
    plain = synthetic_pre(tmp_path / "datasets" / "syn" / "v1" / "pre-000000000000")
    kfold = synthetic_kfold_pre(tmp_path / "datasets" / "syn" / "v1" / "pre-111111111111", k=3)
    mcfg, tcfg = load_config(None, 4, {**FAST, "ae_epochs": 1, "single_epochs": 1, "full_epochs": 1})
    parent = runs_mod.create_run(home, plain, RunConfig(mcfg, tcfg), STAGES, "parent")
    train_run(home, parent)
    run = cv_mod.create_cv(home, kfold, RunConfig(mcfg, tcfg), STAGES, "cvwarm", parent=parent.name)
    doc = train_cv(home, run)
    assert doc["status"] == "done" and doc["parent"] == parent.name
    weights = load_torch(parent / "model" / "weights.pt", "weights")
    for k in range(3):
        fold = run / "folds" / str(k)
        assert json.loads((fold / "run.json").read_text())["parent"] == parent.name
        start = _ck(fold, "ae")["init_model"]
        assert all(torch.equal(start[n], weights[n]) for n in weights)
    with pytest.raises(InputError, match="no such run"):
        cv_mod.create_cv(home, kfold, RunConfig(mcfg, tcfg), STAGES, "x", parent="nope")
