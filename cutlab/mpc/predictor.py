"""The model package as the MPC uses it: normalisation, the recurrent state carried over measured
blocks, and one batched rollout of K candidate inputs rebuilt into absolute positions.

Shapes: ``K`` candidates, ``H`` horizon blocks, ``M`` samples per block. Blocks are as in
:mod:`cutlab.preprocess.blocks`: positions relative to the previous block's last sample, forces as
measured, both normalised with the dataset's statistics; the input ``v`` of a predicted block is the
candidate reference force (Y, Z) with X held at the latest measured force (the paper trains on the
measured forces as inputs and deploys the reference force in their place).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from cutlab.errors import InputError
from cutlab.model.network import DynamicsNet, Hidden
from cutlab.model.package import normaliser


def _expand(hidden: Hidden, k: int) -> Hidden:
    if hidden is None:
        return None
    if isinstance(hidden, tuple):
        return tuple(h.expand(-1, k, -1).contiguous() for h in hidden)
    return hidden.expand(-1, k, -1).contiguous()


class BlockPredictor:
    """Batched multi-block prediction for the MPC.

    Args:
        net: the dynamics network (eval mode).
        meta: its ``model.json`` (block size, rate, input kind, stats).
    """

    def __init__(self, net: DynamicsNet, meta: dict[str, Any]):
        self.net = net
        self.m = int(meta["block_size"])
        self.rate_hz = float(meta["rate_hz"])
        self.input_kind = str(meta.get("input", "measured_force"))
        mean, std = normaliser(meta)
        if mean.shape != (9,) or not np.all(std > 0):
            raise InputError("model.json: stats must give 9 channels with positive std")
        self.mean = torch.tensor(mean, dtype=torch.float32)
        self.std = torch.tensor(std, dtype=torch.float32)
        self.hidden: Hidden = None  # the RNN state before the latest measured block

    def reset(self) -> None:
        self.hidden = None

    # -- normalisation ---------------------------------------------------------------------------
    def norm_state(self, rel_pos: torch.Tensor, force: torch.Tensor) -> torch.Tensor:
        """(…, M, 3) relative positions (m) and forces (N) -> normalised state block (…, M, 6)."""
        x = torch.cat([rel_pos, force], dim=-1)
        return (x - self.mean[:6]) / self.std[:6]

    def norm_input(self, v: torch.Tensor) -> torch.Tensor:
        """(…, 3) inputs (N) -> normalised."""
        return (v - self.mean[6:]) / self.std[6:]

    def held_x_input(self, latest_force_x: float) -> float:
        """The X channel of a predicted input: the latest measured F_x for measured-force models,
        the training mean for reference-force models (X has no reference force under the MPC)."""
        return latest_force_x if self.input_kind == "measured_force" else float(self.mean[6])

    # -- recurrent state -------------------------------------------------------------------------
    def advance(self, state_block: torch.Tensor) -> None:
        """Feed one measured, normalised block (M, 6) through the recurrent layers."""
        net = self.net
        if net.rnn is None:
            return
        x = state_block.unsqueeze(0)
        seq = (net.encode(x) if net.config.use_latent else x.flatten(-2)).unsqueeze(1)
        _, self.hidden = net.rnn(seq, self.hidden)

    # -- rollout ---------------------------------------------------------------------------------
    @torch.inference_mode()
    def rollout(self, x0: torch.Tensor, inputs: torch.Tensor, held_force: torch.Tensor,
                anchor: torch.Tensor) -> torch.Tensor:
        """Predict the absolute positions of K candidates.

        Args:
            x0: the latest measured block, normalised, (M, 6); the RNN state before it is ``hidden``.
            inputs: normalised inputs ``v_1..v_H`` per candidate, (K, H, M, 3).
            held_force: the normalised force channels of predicted blocks, (M, 3) (the latest
                measurement, held).
            anchor: the current absolute position (m), (3,): the last sample of ``x0``.

        Returns:
            (K, H, M, 3) absolute positions (m); NaN where the model produced one.
        """
        net = self.net
        k, horizon = inputs.shape[0], inputs.shape[1]
        # Block 0's encoder, recurrent and state branches are the same for every candidate: run
        # them once and broadcast, so the batch pays only for what differs (the input branch).
        x = x0.unsqueeze(0)
        hidden = self.hidden
        rnn_out = None
        if net.rnn is not None:
            seq = (net.encode(x) if net.config.use_latent else x.flatten(-2)).unsqueeze(1)
            y, hidden = net.rnn(seq, hidden)
            rnn_out = y[:, 0].expand(k, -1)
        hidden = _expand(hidden, k)
        state_in = net.encode(x) if net.config.state_branch_from == "latent" else x.flatten(-2)
        parts = [] if rnn_out is None else [rnn_out]
        parts.append(net.state_fc(state_in).expand(k, -1))
        if net.input_fc is not None:
            parts.append(net.input_fc(inputs[:, 0].flatten(-2)))
        p = net.out(torch.cat(parts, dim=-1)).unflatten(-1, (self.m, 3))
        preds = [p]
        f = held_force.unsqueeze(0).expand(k, -1, -1)
        for b in range(1, horizon):
            p, hidden = net.step(torch.cat([p, f], dim=-1), inputs[:, b], hidden)
            preds.append(p)
        rel = torch.stack(preds, dim=1) * self.std[:3] + self.mean[:3]  # (K, H, M, 3), m
        # Each block is relative to the previous block's last sample: anchors by cumulative sums.
        last = rel[:, :, -1:, :]
        offsets = torch.cumsum(last, dim=1) - last
        return anchor + offsets + rel
