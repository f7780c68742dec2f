"""The three training stages (the paper's staged training; docs/mpc.md): autoencoder -> single step ->
full network, and the checkpoint each stage keeps.

Each stage keeps one checkpoint (``stages/<stage>/checkpoint.pt``), written atomically after every
epoch: model, optimizer, epoch, best loss and weights, early-stopping counter, the shuffle
generator's and torch's RNG states, the configuration and the stage's metric rows. A stage killed
between epochs continues from there to the same final weights as an uninterrupted one: every stage
starts from the previous stage's best weights (the whole state dict), and shuffling draws from a
per-stage generator whose state is saved.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cutlab.config import ConfigError, from_table, load_table, to_table
from cutlab.data.windows import BlockDataset
from cutlab.errors import InputError
from cutlab.model.checkpoints import CHECKPOINT, load_torch, load_weights, save_torch
from cutlab.model.network import DynamicsConfig, DynamicsNet
from cutlab.progress import Progress, tell

STAGES = ("ae", "single", "full")
FORMAT = 1

#: (stage, epoch, val_loss) after each epoch's checkpoint is on disk; raising stops the run there.
EpochHook = Callable[[str, int, float], None]
#: A stage's torch checkpoint: tensors, state dicts and plain values (read with ``weights_only=True``).
Checkpoint = dict[str, Any]


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    batch_size: int = 64
    lr: float = 1e-3
    horizon: int = 5  # H_b, blocks predicted in stage 3
    ae_epochs: int = 100
    single_epochs: int = 100
    full_epochs: int = 100
    patience: int = 10  # epochs without a better val loss before stopping

    def __post_init__(self) -> None:
        # Upper bounds keep a run's memory and time sane (a horizon of 1e6 blocks, 1e9 epochs).
        limits = {"batch_size": 1 << 20, "horizon": 1000, "ae_epochs": 100_000, "single_epochs": 100_000,
                  "full_epochs": 100_000, "patience": 100_000}
        for f, hi in limits.items():
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= hi:
                raise InputError(f"train.{f} = {v!r}: must be an integer from 1 to {hi}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**31:
            raise InputError(f"train.seed = {self.seed!r}: must be an integer from 0 to 2**31 - 1")
        if not isinstance(self.lr, int | float) or isinstance(self.lr, bool) or not 0 < self.lr <= 10:
            raise InputError(f"train.lr = {self.lr!r}: must be a number in (0, 10]")

    def epochs(self, stage: str) -> int:
        return int(getattr(self, f"{stage}_epochs"))

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], where: str = "train") -> TrainConfig:
        return from_table(cls, doc, where)


@dataclass(frozen=True)
class RunConfig:
    """A run's whole configuration: the network and its training."""

    model: DynamicsConfig
    train: TrainConfig

    def table(self) -> dict[str, Any]:
        """As stored in run.json and every checkpoint (compared on resume)."""
        return to_table(self)


def load_config(path: Path | None, block_size: int, overrides: Mapping[str, Any] | None = None
                ) -> tuple[DynamicsConfig, TrainConfig]:
    """``[model]`` and ``[train]`` tables of a TOML file (all keys optional) with ``train`` overrides;
    M comes from the data."""
    doc = load_table(path) if path is not None else {}
    where = str(path) if path is not None else "config"
    unknown = sorted(set(doc) - {"model", "train"})
    if unknown:
        raise InputError(f"{where}: unknown table(s) {', '.join(unknown)} (expected [model], [train])")
    model = dict(doc.get("model", {}))
    if model.get("block_size", block_size) != block_size:
        raise ConfigError("model.block_size", f" = {model['block_size']} ({where}) but the data has blocks "
                          f"of {block_size} samples")
    model["block_size"] = block_size
    train = {**doc.get("train", {}), **(overrides or {})}
    return (DynamicsConfig.from_dict(model, "model"), TrainConfig.from_dict(train, "train"))


def parse_stages(text: str) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in items if s not in STAGES]
    if bad or not items:
        raise ConfigError("train.stages", f" = {text!r}: expected a comma-separated subset of "
                          f"{','.join(STAGES)}")
    if len(set(items)) != len(items):
        raise ConfigError("train.stages", f" = {text!r}: a stage is named twice")
    return tuple(s for s in STAGES if s in items)


def windows(folder: Path, split: str, horizon: int, fold: int | None = None
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """All windows of ``horizon + 1`` blocks of a split: states (N, H+1, M, 6), inputs (N, H+1, M, 3).

    With ``fold`` (a k-fold folder), ``test`` is fold ``fold``, ``val`` the next fold, ``train`` the rest."""
    ds = BlockDataset(folder, split, horizon, fold)
    if len(ds) == 0:
        where = f"split {split!r}" + (f" of fold {fold}" if fold is not None else "")
        raise InputError(f"{folder.name}: {where} has no run of {horizon + 1} consecutive blocks "
                         "in one trial (lower train.horizon or use longer trials)")
    rows = ds.starts[:, None] + np.arange(horizon + 1)
    return torch.from_numpy(ds.state[rows].copy()), torch.from_numpy(ds.input[rows].copy())


def stage_loss(net: DynamicsNet, stage: str, states: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
    """Mean squared error of a stage on a batch of windows (normalised units)."""
    if stage == "ae":
        return torch.mean((net.reconstruct(states[:, 0]) - states[:, 0]) ** 2)
    if stage == "single":
        return torch.mean((net.single_step(states[:, 0], inputs[:, 1]) - states[:, 1, :, :3]) ** 2)
    pred, _ = net.rollout(states[:, 0], inputs[:, 1:], states[:, 1:, :, 3:])
    return torch.mean((pred - states[:, 1:, :, :3]) ** 2)


def stage_parameters(net: DynamicsNet, stage: str) -> list[torch.nn.Parameter]:
    """What a stage trains: the autoencoder; everything but the RNN (and decoder); all but the decoder."""
    if stage == "ae":
        mods = [net.encoder, net.decoder]
    else:
        mods = [m for name, m in net.named_children()
                if name != "decoder" and (stage == "full" or name != "rnn")]
    return [p for m in mods for p in m.parameters()]


def stage_horizon(stage: str, cfg: TrainConfig) -> int:
    return {"ae": 0, "single": 1, "full": cfg.horizon}[stage]


def load_checkpoint(path: Path, stage: str, config: RunConfig) -> Checkpoint:
    """A stage's checkpoint, which must be of this stage and configuration."""
    configs = config.table()
    ck = load_torch(path, "checkpoint")
    need = ("format", "stage", "epoch", "model", "optimizer", "best_loss", "best_model", "rng", "config",
            "metrics", "done", "bad_epochs", "best_epoch", "seconds")
    if not isinstance(ck, dict) or any(k not in ck for k in need):
        raise InputError(f"{path}: not a cutlab checkpoint (missing fields)")
    if ck["format"] != FORMAT or ck["stage"] != stage:
        raise InputError(f"{path}: checkpoint of stage {ck['stage']!r} format {ck['format']}, expected "
                         f"stage {stage!r} format {FORMAT}")
    if ck["config"] != configs:
        diff = sorted(f"{t}.{k}" for t in configs for k in configs[t]
                      if ck["config"].get(t, {}).get(k) != configs[t][k])
        raise InputError(f"{path}: checkpoint was written with another configuration "
                         f"(differs in {', '.join(diff) or 'layout'}); start a new run")
    return ck


def build_net(mcfg: DynamicsConfig, seed: int) -> DynamicsNet:
    torch.manual_seed(seed)
    return DynamicsNet(mcfg)


def run_stage(net: DynamicsNet, stage: str, stage_dir: Path, config: RunConfig,
              train: tuple[torch.Tensor, torch.Tensor], val: tuple[torch.Tensor, torch.Tensor],
              hook: EpochHook | None = None, progress: Progress | None = None) -> Checkpoint:
    """Train one stage from ``net``'s weights (or continue its checkpoint); leaves the best weights in
    ``net`` and returns the final checkpoint."""
    tcfg = config.train
    params = stage_parameters(net, stage)
    # The fused kernel updates every parameter in one pass: 8 % off a full-stage batch on one thread
    # (3.61 -> 3.33 ms). A checkpoint of an older run resumes with the loop it was written with
    # (its optimizer state carries the setting).
    opt = torch.optim.Adam(params, lr=tcfg.lr, fused=True)
    gen = torch.Generator().manual_seed(tcfg.seed * 1000 + STAGES.index(stage))
    path = stage_dir / CHECKPOINT
    max_epochs = tcfg.epochs(stage)
    if path.exists():
        ck = load_checkpoint(path, stage, config)
        load_weights(net, ck["model"], path)
        try:
            opt.load_state_dict(ck["optimizer"])
            gen.set_state(ck["rng"]["gen"])
            torch.set_rng_state(ck["rng"]["torch"])
        except (RuntimeError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: optimizer or RNG state does not fit ({exc})") from None
    else:
        ck = {"format": FORMAT, "stage": stage, "epoch": 0, "best_loss": float("inf"), "best_epoch": 0,
              "bad_epochs": 0, "done": False, "metrics": [], "seconds": 0.0, "config": config.table(),
              "best_model": copy.deepcopy(net.state_dict()), "init_model": copy.deepcopy(net.state_dict())}
    n = train[0].shape[0]
    while not ck["done"]:
        t0 = time.perf_counter()
        epoch = ck["epoch"] + 1
        net.train()
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for start in range(0, n, tcfg.batch_size):
            idx = perm[start:start + tcfg.batch_size]
            loss = stage_loss(net, stage, train[0][idx], train[1][idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.shape[0]
        net.eval()
        with torch.no_grad():
            val_loss = float(stage_loss(net, stage, *val))
        ck["metrics"] += [{"stage": stage, "epoch": epoch, "split": sp, "metric": "mse", "value": v}
                          for sp, v in (("train", total / n), ("val", val_loss))]
        if val_loss < ck["best_loss"]:
            ck.update(best_loss=val_loss, best_epoch=epoch, bad_epochs=0,
                      best_model=copy.deepcopy(net.state_dict()))
        else:
            ck["bad_epochs"] += 1
        ck.update(epoch=epoch, done=epoch >= max_epochs or ck["bad_epochs"] >= tcfg.patience,
                  model=net.state_dict(), optimizer=opt.state_dict(),
                  rng={"gen": gen.get_state(), "torch": torch.get_rng_state()},
                  seconds=ck["seconds"] + time.perf_counter() - t0)
        save_torch(path, ck)
        tell(progress, stage, epoch, max_epochs)
        if hook:
            hook(stage, epoch, val_loss)
    load_weights(net, ck["best_model"], path)
    return ck


def stage_metrics(run_dir: Path, stages: tuple[str, ...], config: RunConfig) -> list[dict[str, Any]]:
    """Every metric row (stage, epoch, split, metric, value) of the stages' checkpoints so far."""
    rows: list[dict[str, Any]] = []
    for s in stages:
        p = run_dir / "stages" / s / CHECKPOINT
        if p.exists():
            rows += load_checkpoint(p, s, config)["metrics"]
    return rows
