"""A tiny dynamics model package in memory (random weights, hand-set statistics) for MPC tests."""

from __future__ import annotations

from typing import Any

import torch

from cutlab.model.network import DynamicsConfig, DynamicsNet

CHANNELS = ("rel_x", "rel_y", "rel_z", "force_x", "force_y", "force_z", "input_x", "input_y", "input_z")


def tiny_meta(m: int = 10, horizon: int = 3, pos_std: float = 1e-3) -> dict[str, Any]:
    std = [pos_std] * 3 + [1.0] * 6
    return {"block_size": m, "rate_hz": 100.0, "input": "measured_force", "horizon": horizon,
            "run_id": "test", "stage": "full",
            "stats": {"order": list(CHANNELS),
                      "channels": {c: {"mean": 0.0, "std": s} for c, s in zip(CHANNELS, std, strict=True)}}}


def tiny_net(m: int = 10, seed: int = 0, cell: str = "rnn") -> DynamicsNet:
    torch.manual_seed(seed)
    cfg = DynamicsConfig(block_size=m, encoder_hidden=8, rnn_units=6, state_branch=6, input_branch=6,
                         rnn_cell=cell)
    return DynamicsNet(cfg).eval()
