"""Stand-ins for the learned predictor: the MPC's controls.

The same MPC (cost, sampling, start-up, tuning) with the network replaced by a predictor that it
did not learn, so that the difference between ``mpc`` and ``mpc-cv`` is what the learned dynamics
add (docs/evaluation.md, "Controls"). They predict as ``cutlab runs evaluate``'s baselines do, from
the latest measured block:

* ``zero_motion``: the edge stays where it is;
* ``constant_velocity``: every predicted block repeats the latest block's displacement (its positions
  relative to the block before), i.e. the edge keeps its velocity;
* ``arx``: the linear ARX fitted on the run's training split (:mod:`cutlab.model.arx`), rolled out
  over the horizon with the candidate forces as its inputs, the measured forces held.

The first two do not read the candidate forces, so every candidate's predicted path is the same and
the plan is decided by the cost's force term alone (``c_v``; ties: the optimizer's first candidate):
what the cost and the sampling do without a model of the forces' effect. The ARX does read them: it
is what a linear model of their effect does in the network's place.
"""

from __future__ import annotations

import numpy as np
import torch

from cutlab.model.arx import LinearArx
from cutlab.model.package import ModelPackage
from cutlab.mpc.predictor import BlockPredictor, CostFn

#: What an MPC can plan with (``MpcConfig.predictor``): the learned model, an ensemble of several, or
#: a stand-in.
PREDICTORS = ("model", "ensemble", "constant_velocity", "zero_motion", "arx")

class ModelFreePredictor:
    """:class:`cutlab.mpc.predictor.BlockPredictor`'s interface without a network.

    Args:
        kind: ``constant_velocity`` or ``zero_motion``.
        package: the run's model package, for the block size ``M`` and the rate (its weights are not
            used).
    """

    def __init__(self, kind: str, package: ModelPackage):
        if kind not in ("constant_velocity", "zero_motion"):
            raise ValueError(f"model-free predictor {kind!r}: constant_velocity or zero_motion")
        self.kind = kind
        self.package = package
        self.m = package.block_size
        self.rate_hz = package.rate_hz
        self.last_positions: torch.Tensor | None = None
        self._step: tuple[torch.Tensor, torch.Tensor] | None = None

    def reset(self) -> None:
        self._step = None

    def measured_block(self, rel_pos: np.ndarray, force: np.ndarray) -> torch.Tensor:
        """A measured block as it is: relative positions (M, 3) m and forces (M, 3) N -> (M, 6)."""
        return torch.cat([torch.as_tensor(rel_pos, dtype=torch.float32),
                          torch.as_tensor(force, dtype=torch.float32)], dim=-1)

    def start(self, x0: torch.Tensor, force_now: np.ndarray, position_now: np.ndarray) -> None:
        """Begin an MPC step from the latest measured block ``x0`` ((M, 6), :meth:`measured_block`)
        and the current position (3,) m."""
        self._step = (x0[:, :3], torch.as_tensor(position_now, dtype=torch.float32))

    def predict(self, u: torch.Tensor, horizon: int) -> torch.Tensor:
        """Absolute positions (K, H, M, 3) m for candidates ``u`` (K, H, 2) N (not read)."""
        if self._step is None:
            raise RuntimeError("start() must be called before predict()")
        rel, anchor = self._step
        n = u.shape[0]
        if self.kind == "zero_motion":
            block = anchor.expand(horizon, self.m, 3)
        else:  # each block repeats the last one's displacement: p[b, j] = anchor + b rel[M-1] + rel[j]
            b = torch.arange(horizon, dtype=torch.float32)[:, None, None]
            block = anchor + b * rel[-1] + rel[None]
        pos = block.expand(n, horizon, self.m, 3)
        self.last_positions = pos
        return pos

    def evaluate(self, u: torch.Tensor, horizon: int, cost: CostFn) -> torch.Tensor:
        """Costs (K,) of candidates ``u`` (K, H, 2) N: ``cost(predict(u), u)``."""
        return cost(self.predict(u, horizon), u)

    def advance(self, state_block: torch.Tensor | None = None) -> None:
        """Nothing to carry: a model-free predictor has no state."""


class ArxPredictor:
    """:class:`cutlab.mpc.predictor.BlockPredictor`'s interface with the linear ARX in the network's
    place: normalisation as the model's package, inputs as the network's (X: the latest measured
    force for a measured-force model, else the training mean; Y, Z: the candidate forces), the
    predicted blocks' forces the latest measurement, held."""

    def __init__(self, package: ModelPackage, arx: LinearArx):
        self.package = package
        self.m = package.block_size
        self.rate_hz = package.rate_hz
        self.input_kind = package.input
        stats = package.stats.check("model.json: stats")
        self.mean = torch.tensor(stats.mean(), dtype=torch.float64)
        self.std = torch.tensor(stats.std(), dtype=torch.float64)
        self._fixed = torch.tensor(stats.constant()[:3])
        coef, intercept = arx.arrays()
        self._coef, self._intercept = torch.from_numpy(coef).t().contiguous(), torch.from_numpy(intercept)
        self.last_positions: torch.Tensor | None = None
        self._step: tuple[torch.Tensor, torch.Tensor, float, torch.Tensor] | None = None

    def reset(self) -> None:
        self._step = None

    def measured_block(self, rel_pos: np.ndarray, force: np.ndarray) -> torch.Tensor:
        """A measured block (M, 3) m and (M, 3) N -> normalised (M, 6)."""
        x = torch.cat([torch.as_tensor(rel_pos, dtype=torch.float64),
                       torch.as_tensor(force, dtype=torch.float64)], dim=-1)
        return (x - self.mean[:6]) / self.std[:6]

    def start(self, x0: torch.Tensor, force_now: np.ndarray, position_now: np.ndarray) -> None:
        f = torch.as_tensor(force_now, dtype=torch.float64)
        held = ((f - self.mean[3:6]) / self.std[3:6]).expand(self.m, 3)
        x_in = float(force_now[0]) if self.input_kind == "measured_force" else float(self.mean[6])
        self._step = (x0, held, float((x_in - self.mean[6]) / self.std[6]),
                      torch.as_tensor(position_now, dtype=torch.float64))

    def predict(self, u: torch.Tensor, horizon: int) -> torch.Tensor:
        """Absolute positions (K, H, M, 3) m of candidates ``u`` (K, H, 2) N."""
        if self._step is None:
            raise RuntimeError("start() must be called before predict()")
        x0, held, x_in_n, anchor = self._step
        n, m = u.shape[0], self.m
        x = x0.expand(n, m, 6)
        pos = torch.empty(n, horizon, m, 3, dtype=torch.float64)
        for b in range(horizon):
            v = torch.empty(n, m, 3, dtype=torch.float64)
            v[..., 0] = x_in_n
            v[..., 1:] = ((u[:, b].to(torch.float64) - self.mean[7:]) / self.std[7:])[:, None, :]
            feats = torch.cat([x.reshape(n, -1), v.reshape(n, -1)], 1)
            p = (feats @ self._coef + self._intercept).view(n, m, 3)
            rel = torch.where(self._fixed, self.mean[:3], p * self.std[:3] + self.mean[:3])
            pos[:, b] = rel
            x = torch.cat([p, held.expand(n, m, 3)], dim=2)
        # Each block is relative to the previous block's last sample: anchors by cumulative sums.
        last = pos[:, :, -1:, :]
        out = (pos + anchor + torch.cumsum(last, dim=1) - last).to(torch.float32)
        self.last_positions = out
        return out

    def evaluate(self, u: torch.Tensor, horizon: int, cost: CostFn) -> torch.Tensor:
        return cost(self.predict(u, horizon), u)

    def advance(self, state_block: torch.Tensor | None = None) -> None:
        """Nothing to carry: the ARX has no state beyond the block it starts from."""


class EnsemblePredictor:
    """Several learned predictors (a run's replicas over training seeds) as one: a candidate's cost
    is the mean of its cost under each member's prediction, so the plan is chosen against the
    members' disagreement rather than one draw of the training (``mpc-ensemble``). Every member keeps
    its own recurrent state; the blocks are normalised by the first member (replicas share their
    blocks and statistics, checked)."""

    def __init__(self, members: list[BlockPredictor]):
        if not members:
            raise ValueError("an ensemble needs at least one member")
        first = members[0]
        for other in members[1:]:
            if (other.m, other.rate_hz, other.input_kind) != (first.m, first.rate_hz, first.input_kind) or \
                    not (torch.equal(other.mean, first.mean) and torch.equal(other.std, first.std)):
                raise ValueError("ensemble members must share block size, rate, input and statistics")
        self.members = members
        self.m, self.rate_hz, self.package = first.m, first.rate_hz, first.package
        self.last_positions: torch.Tensor | None = None

    def reset(self) -> None:
        for p in self.members:
            p.reset()

    def measured_block(self, rel_pos: np.ndarray, force: np.ndarray) -> torch.Tensor:
        return self.members[0].measured_block(rel_pos, force)

    def start(self, x0: torch.Tensor, force_now: np.ndarray, position_now: np.ndarray) -> None:
        for p in self.members:
            p.start(x0, force_now, position_now)

    def evaluate(self, u: torch.Tensor, horizon: int, cost: CostFn) -> torch.Tensor:
        """The mean over the members of ``cost(member.predict(u), u)`` (K,); the members' mean
        prediction is :attr:`last_positions`."""
        total, positions = None, None
        for p in self.members:
            c = cost(p.predict(u, horizon), u)
            total = c if total is None else total + c
            positions = p.last_positions if positions is None else positions + p.last_positions
        n = len(self.members)
        self.last_positions = positions / n
        return total / n

    def advance(self, state_block: torch.Tensor | None = None) -> None:
        for p in self.members:
            p.advance(state_block)
