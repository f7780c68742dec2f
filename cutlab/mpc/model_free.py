"""Model-free stand-ins for the learned predictor: the MPC's controls.

The same MPC (cost, sampling, start-up, tuning) with the network replaced by a predictor that does
not learn, so that the difference between ``mpc`` and ``mpc-cv`` is what the learned dynamics add
(docs/evaluation.md, "Controls"). They predict as ``cutlab runs evaluate``'s baselines do, from the
latest measured block:

* ``zero_motion``: the edge stays where it is;
* ``constant_velocity``: every predicted block repeats the latest block's displacement (its positions
  relative to the block before), i.e. the edge keeps its velocity.

Neither reads the candidate forces, so every candidate's predicted path is the same and the plan
is decided by the cost's force term alone (``c_v``; ties: the optimizer's first candidate): what
the cost and the sampling do without a model of the forces' effect.
"""

from __future__ import annotations

import numpy as np
import torch

from cutlab.model.package import ModelPackage
from cutlab.mpc.predictor import CostFn

#: What an MPC can plan with (``MpcConfig.predictor``): the learned model, or a model-free stand-in.
PREDICTORS = ("model", "constant_velocity", "zero_motion")

class ModelFreePredictor:
    """:class:`cutlab.mpc.predictor.BlockPredictor`'s interface without a network.

    Args:
        kind: ``constant_velocity`` or ``zero_motion``.
        package: the run's model package, for the block size ``M`` and the rate (its weights are not
            used).
    """

    def __init__(self, kind: str, package: ModelPackage):
        if kind not in PREDICTORS[1:]:
            raise ValueError(f"model-free predictor {kind!r}: one of {', '.join(PREDICTORS[1:])}")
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
