"""Cutting a resampled trial into non-overlapping blocks of M steps (vectorised, no per-block loop).

Block ``b`` holds grid samples ``b*M .. b*M + M - 1``; the ``n mod M`` trailing samples are dropped,
so a trial of ``n`` resampled samples gives ``floor(n / M)`` blocks.

Positions are relative to the previous block's last position: ``rel[b, j] = p[b*M + j] - p[b*M - 1]``.
The first block has no previous block; it is relative to the trial's first sample,
``rel[0, j] = p[j] - p[0]`` (so its first step is 0). Positions are therefore rebuilt from ``p[0]``:
``p[b*M + j] = p[0] + sum_{c<b} rel[c, M-1] + rel[b, j]``.

Forces are kept as measured. Row ``b``'s input is ``v_b``, the input applied while block ``b``
happens (the measured forces of block ``b``, or the logged reference force over block ``b``); the
model pairs the state ``x_b`` with the next row's input ``v_{b+1}``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cutlab.preprocess.resample import Resampled


@dataclass
class TrialBlocks:
    """``state`` (B x M x 6: relative position, force), ``input`` (B x M x 3), ``start_time_ns`` (B)."""

    state: np.ndarray
    input: np.ndarray
    start_time_ns: np.ndarray

    def __len__(self) -> int:
        return int(self.state.shape[0])


def relative_positions(position: np.ndarray, m: int) -> np.ndarray:
    """``B x M x 3`` positions relative to the previous block's last position (see the module doc)."""
    b = position.shape[0] // m
    p = position[: b * m].reshape(b, m, 3)
    anchors = np.empty((b, 3), dtype=position.dtype)
    anchors[0] = position[0]
    anchors[1:] = p[:-1, -1]
    return p - anchors[:, None, :]


def rebuild_positions(rel: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Absolute positions (``B*M x 3``) from relative blocks and the trial's first position."""
    rel = np.asarray(rel, dtype=np.float64)
    last = rel[:, -1, :]
    anchors = first[None, :] + np.concatenate([np.zeros((1, 3)), np.cumsum(last[:-1], axis=0)])
    return (anchors[:, None, :] + rel).reshape(-1, 3)


def cut_blocks(r: Resampled, m: int, input_kind: str = "measured_force") -> TrialBlocks:
    b = len(r) // m
    rel = relative_positions(r.position, m)
    force = r.force[: b * m].reshape(b, m, 3)
    src = r.force if input_kind == "measured_force" else r.reference_force
    assert src is not None
    return TrialBlocks(
        state=np.concatenate([rel, force], axis=2).astype(np.float32),
        input=src[: b * m].reshape(b, m, 3).astype(np.float32),
        start_time_ns=r.t_ns[: b * m : m].copy(),
    )
