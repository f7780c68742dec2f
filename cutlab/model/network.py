"""The paper's dynamics network (Mitsioni et al. 2019, "Network Architecture and Training").

Blocks of ``M`` samples: a state block ``x_b`` is ``M x 6`` (3 relative positions, 3 forces, normalised),
an input block ``v_b`` is ``M x 3``. From ``x_b`` and the next input ``v_{b+1}`` the network predicts the
relative positions of block ``b + 1`` (``M x 3``)::

    x_b (M*6) -> FC_en (2 layers, tanh) -> z_b -> RNN_latent (2 x 30, one step per block) --+
    x_b (M*6) -> FC_state (tanh) -----------------------------------------------------------+-> FC_out -> p
    v_{b+1} (M*3) -> FC_input (tanh) -------------------------------------------------------+

A decoder (latent -> ``M*6``, mirror of the encoder) serves the autoencoder stage only. With the
recurrent layers bypassed (stage 2, ``single_step``) their slot in the output layer is fed zeros, so the
full network (stage 3) starts from every stage-2 weight.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from cutlab.config import from_table
from cutlab.errors import InputError

CELLS = ("rnn", "gru", "lstm")
STATE_BRANCH_FROM = ("state", "latent")

Hidden = torch.Tensor | tuple[torch.Tensor, torch.Tensor] | None


@dataclass(frozen=True)
class DynamicsConfig:
    """Architecture; every size is configuration (defaults: the paper's)."""

    block_size: int = 10  # M
    latent_dim: int = 3
    encoder_hidden: int = 30  # the encoder is 2 FC layers: M*6 -> encoder_hidden -> latent_dim
    rnn_cell: str = "rnn"  # rnn | gru | lstm
    rnn_layers: int = 2
    rnn_units: int = 30
    state_branch: int = 30  # FC_state width
    input_branch: int = 30  # FC_input width
    state_branch_from: str = "state"  # what FC_state reads: the flattened state block, or the latent
    use_latent: bool = True  # ablation: False feeds the flattened state to the RNN (no encoder)
    use_rnn: bool = True  # ablation: False drops the recurrent layers (no RNN slot in FC_out)
    use_input: bool = True  # ablation: False drops FC_input (the prediction ignores v_{b+1})

    def __post_init__(self) -> None:
        # Upper bounds keep a network buildable on a workstation (1e9 hidden units would not be).
        limits = {"block_size": 10_000, "latent_dim": 4096, "encoder_hidden": 4096, "rnn_layers": 16,
                  "rnn_units": 4096, "state_branch": 4096, "input_branch": 4096}
        for f, hi in limits.items():
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= hi:
                raise InputError(f"model.{f} = {v!r}: must be an integer from 1 to {hi}")
        if self.rnn_cell not in CELLS:
            raise InputError(f"model.rnn_cell = {self.rnn_cell!r}: expected one of {', '.join(CELLS)}")
        if self.state_branch_from not in STATE_BRANCH_FROM:
            raise InputError(f"model.state_branch_from = {self.state_branch_from!r}: expected one of "
                             f"{', '.join(STATE_BRANCH_FROM)}")
        if self.state_branch_from == "latent" and not self.use_latent:
            raise InputError("model.state_branch_from = 'latent' needs model.use_latent = true")
        for f in ("use_latent", "use_rnn", "use_input"):
            if not isinstance(getattr(self, f), bool):
                raise InputError(f"model.{f} = {getattr(self, f)!r}: must be true or false")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], where: str = "model") -> DynamicsConfig:
        return from_table(cls, doc, where)


class DynamicsNet(nn.Module):
    """Block dynamics model. Shapes: ``B`` batch, ``M`` block size, ``H`` horizon in blocks."""

    def __init__(self, config: DynamicsConfig):
        super().__init__()
        self.config = c = config
        m = c.block_size
        self.encoder = nn.Sequential(nn.Linear(m * 6, c.encoder_hidden), nn.Tanh(),
                                     nn.Linear(c.encoder_hidden, c.latent_dim), nn.Tanh())
        self.decoder = nn.Sequential(nn.Linear(c.latent_dim, c.encoder_hidden), nn.Tanh(),
                                     nn.Linear(c.encoder_hidden, m * 6))
        out_in = 0
        self.rnn: nn.Module | None = None
        if c.use_rnn:
            rnn_in = c.latent_dim if c.use_latent else m * 6
            kind = {"rnn": nn.RNN, "gru": nn.GRU, "lstm": nn.LSTM}[c.rnn_cell]
            kw = {"nonlinearity": "tanh"} if c.rnn_cell == "rnn" else {}
            self.rnn = kind(rnn_in, c.rnn_units, num_layers=c.rnn_layers, batch_first=True, **kw)
            out_in += c.rnn_units
        state_in = c.latent_dim if c.state_branch_from == "latent" else m * 6
        self.state_fc = nn.Sequential(nn.Linear(state_in, c.state_branch), nn.Tanh())
        out_in += c.state_branch
        self.input_fc: nn.Module | None = None
        if c.use_input:
            self.input_fc = nn.Sequential(nn.Linear(m * 3, c.input_branch), nn.Tanh())
            out_in += c.input_branch
        self.out = nn.Linear(out_in, m * 3)

    # -- pieces -----------------------------------------------------------------------------------
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (B, M, 6) -> latent (B, latent_dim)."""
        return self.encoder(x.flatten(-2))

    def reconstruct(self, x: torch.Tensor) -> torch.Tensor:
        """Autoencoder: ``x`` (B, M, 6) -> reconstruction (B, M, 6)."""
        return self.decoder(self.encode(x)).unflatten(-1, (self.config.block_size, 6))

    def recur(self, x: torch.Tensor, hidden: Hidden = None) -> tuple[torch.Tensor | None, Hidden]:
        """The recurrent layers over one block: ``x`` (B, M, 6) -> (their output (B, units), or None
        without them; the state after the block)."""
        if self.rnn is None:
            return None, hidden
        z = self.encode(x) if self.config.use_latent else x.flatten(-2)
        rnn = self.rnn
        if isinstance(rnn, nn.RNN) and rnn.nonlinearity == "tanh" and rnn.bias:
            # One step of a tanh RNN as its cell equations: the same operations nn.RNN runs on the
            # CPU (bit for bit, forward and gradients), without its per-call cost (9 % of a
            # full-stage training batch).
            hs = (z.new_zeros(rnn.num_layers, z.shape[0], rnn.hidden_size) if hidden is None
                  else hidden).unbind(0)
            out = []
            for i, h in enumerate(hs):
                z = torch.tanh(F.linear(z, getattr(rnn, f"weight_ih_l{i}"), getattr(rnn, f"bias_ih_l{i}"))
                               + F.linear(h, getattr(rnn, f"weight_hh_l{i}"), getattr(rnn, f"bias_hh_l{i}")))
                out.append(z)
            return z, torch.stack(out)
        y, hidden = rnn(z.unsqueeze(1), hidden)
        return y[:, 0], hidden

    def state_features(self, x: torch.Tensor) -> torch.Tensor:
        """FC_state of a block: ``x`` (B, M, 6) -> (B, state_branch)."""
        return self.state_fc(self.encode(x) if self.config.state_branch_from == "latent" else x.flatten(-2))

    def head(self, rnn_out: torch.Tensor | None, state_out: torch.Tensor, v_next: torch.Tensor
             ) -> torch.Tensor:
        """FC_out over the branches: RNN output (B, units) or None (its slot fed zeros), FC_state
        output (B, state_branch), ``v_{b+1}`` (B, M, 3) -> ``p_{b+1}`` (B, M, 3)."""
        parts = []
        if self.rnn is not None:
            parts.append(rnn_out if rnn_out is not None
                         else state_out.new_zeros(state_out.shape[0], self.config.rnn_units))
        parts.append(state_out)
        if self.input_fc is not None:
            parts.append(self.input_fc(v_next.flatten(-2)))
        return self.out(torch.cat(parts, dim=-1)).unflatten(-1, (self.config.block_size, 3))

    def single_step(self, x: torch.Tensor, v_next: torch.Tensor) -> torch.Tensor:
        """Stage 2: ``x_b`` (B, M, 6), ``v_{b+1}`` (B, M, 3) -> ``p_{b+1}`` (B, M, 3); RNN slot fed zeros."""
        return self.head(None, self.state_features(x), v_next)

    def step(self, x: torch.Tensor, v_next: torch.Tensor, hidden: Hidden = None
             ) -> tuple[torch.Tensor, Hidden]:
        """One block of the full network: ``x_b`` (B, M, 6), ``v_{b+1}`` (B, M, 3), ``hidden`` (the RNN
        state, None for zeros; (layers, B, units), a pair of them for LSTM) -> (``p_{b+1}`` (B, M, 3),
        hidden after block b)."""
        rnn_out, hidden = self.recur(x, hidden)
        return self.head(rnn_out, self.state_features(x), v_next), hidden

    def rollout(self, x0: torch.Tensor, inputs: torch.Tensor, forces: torch.Tensor, hidden: Hidden = None
                ) -> tuple[torch.Tensor, Hidden]:
        """Predict ``H`` blocks feeding the predicted positions back.

        Args:
            x0: the current state block ``x_0`` (B, M, 6).
            inputs: ``v_1 .. v_H`` (B, H, M, 3).
            forces: the force part of the future states ``x_1 .. x_H`` (B, H, M, 3): the data's forces
                during training (as the paper), the latest measurement held online. Block ``H``'s
                forces are not used (no block after it is predicted).
            hidden: the RNN state before ``x_0`` (None: zeros).

        Returns:
            (predicted relative positions ``p_1 .. p_H`` (B, H, M, 3), RNN state after ``x_{H-1}``).
        """
        horizon = inputs.shape[1]
        preds = []
        x = x0
        for k in range(horizon):
            p, hidden = self.step(x, inputs[:, k], hidden)
            preds.append(p)
            x = torch.cat([p, forces[:, k]], dim=-1)
        return torch.stack(preds, dim=1), hidden
