"""The paper's MPC cost over predicted blocks, batched over candidates.

For every candidate, over all ``M`` samples of every predicted block (positions in mm, forces in N,
so that the default weights are of order one):

``C = c_cut Σ (p_z − p_table)² + c_T (p_z,H − p_table) + c_saw Σ (p_y − p_centre)² + c_v Σ ‖v‖²``

where ``p_z,H`` is the last predicted sample and ``v`` the candidate reference force on Y and Z.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cutlab.errors import InputError


@dataclass(frozen=True)
class CostWeights:
    """Weights of the MPC cost (units make every term a plain number)."""

    c_cut: float = 1.0  # 1/mm^2: squared height above the table, every sample
    c_terminal: float = 10.0  # 1/mm: height above the table at the horizon's last sample
    c_saw: float = 1.0  # 1/mm^2: squared distance to the sawing centre on Y, every sample
    c_v: float = 0.05  # 1/N^2: squared reference force (Y, Z), every sample

    def validate(self) -> CostWeights:
        for key in ("c_cut", "c_terminal", "c_saw", "c_v"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and v >= 0 and v == v):
                raise InputError(f"mpc.{key} = {v!r}: must be a non-negative number")
        return self


def trajectory_cost(position: torch.Tensor, forces: torch.Tensor, table_height: float,
                    saw_centre: float, w: CostWeights) -> torch.Tensor:
    """Cost of each candidate.

    Args:
        position: predicted absolute edge positions (m), (K, H, M, 3).
        forces: candidate reference forces on (Y, Z) per block (N), (K, H, 2); held over a block's
            M samples.
        table_height: ``p_table`` (m); saw_centre: ``p_centre`` on Y (m).

    Returns:
        (K,) costs; a candidate whose prediction holds a NaN gets NaN (the caller's safety check).
    """
    m = position.shape[2]
    dz = (position[..., 2] - table_height) * 1e3  # mm, (K, H, M)
    dy = (position[..., 1] - saw_centre) * 1e3
    cost = w.c_cut * dz.square().sum(dim=(1, 2)) + w.c_saw * dy.square().sum(dim=(1, 2))
    cost = cost + w.c_terminal * dz[:, -1, -1]
    return cost + (w.c_v * m) * forces.square().sum(dim=(1, 2))
