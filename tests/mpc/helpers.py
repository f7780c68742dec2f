"""A tiny dynamics model package in memory (random weights, hand-set statistics) for MPC tests."""

from __future__ import annotations

import torch

from cutlab.model.network import DynamicsConfig, DynamicsNet
from cutlab.model.package import ModelPackage, TrainedOn
from cutlab.preprocess.manifest import CHANNELS, ChannelStats, Stats


def tiny_meta(m: int = 10, horizon: int = 3, pos_std: float = 1e-3, rate_hz: float = 100.0,
              channels: dict[str, dict[str, float]] | None = None) -> ModelPackage:
    """The package of :func:`tiny_net`: positions of std ``pos_std`` m, forces and inputs of 1 N, means
    0; ``channels`` overrides single channels' statistics (e.g. ``{"pos_x": {"min": 0, "max": 0}}``)."""
    std = [pos_std] * 3 + [1.0] * 6
    chans = {c: ChannelStats(mean=0.0, std=s, count=1, min=-1.0, max=1.0, quantiles={})
             for c, s in zip(CHANNELS, std, strict=True)}
    for c, changes in (channels or {}).items():
        chans[c] = ChannelStats(**{**chans[c].__dict__, **changes})
    return ModelPackage(run_id="test", stage="full", architecture=tiny_config(m), block_size=m,
                        rate_hz=rate_hz, input="measured_force", horizon=horizon,
                        dataset=TrainedOn("x@v1", "pre-abc", "0" * 64),
                        stats=Stats(fitted_on="train", channels=chans), code_version="test")


def tiny_config(m: int = 10, cell: str = "rnn") -> DynamicsConfig:
    return DynamicsConfig(block_size=m, encoder_hidden=8, rnn_units=6, state_branch=6, input_branch=6,
                          rnn_cell=cell)


def tiny_net(m: int = 10, seed: int = 0, cell: str = "rnn") -> DynamicsNet:
    torch.manual_seed(seed)
    return DynamicsNet(tiny_config(m, cell)).eval()
