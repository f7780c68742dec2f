"""The linear ARX baseline: the learned network's linear counterpart on the same blocks.

A ridge regression (scikit-learn's, ``alpha = 1e-3``) from a block's normalised state ``x_b`` (its
``M x 6`` relative positions and forces, flattened) and the next block's normalised input
``v_{b+1}`` (``M x 3``) to that block's normalised relative positions (``M x 3``), fitted on the
single-step pairs of a run's training split. ``cutlab runs evaluate`` reports it beside the model
(the "linear" row), and ``mpc-arx`` plans with it (:mod:`cutlab.mpc.control_predictors`): what a
linear model of the forces' effect does in the MPC's place.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class LinearArx:
    """A fitted ARX: ``p = [x, v] @ coef.T + intercept`` on normalised values.

    Attributes:
        coef: (3M, 9M) as nested tuples (typed data: it travels in controller specs).
        intercept: (3M,).
    """

    coef: tuple[tuple[float, ...], ...]
    intercept: tuple[float, ...]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.coef, dtype=np.float64), np.asarray(self.intercept, dtype=np.float64)

    def predict(self, state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Normalised relative positions (N, M, 3) of the next blocks from normalised states
        (N, M, 6) and the next blocks' normalised inputs (N, M, 3)."""
        coef, intercept = self.arrays()
        n = len(state)
        feats = np.concatenate([state.reshape(n, -1), inputs.reshape(n, -1)], 1)
        return (feats @ coef.T + intercept).reshape(n, -1, 3)


def fit_arx(train_folder: Path, train_fold: int | None, mean: np.ndarray, std: np.ndarray) -> LinearArx:
    """The ARX fitted on the single-step pairs of ``train_folder``'s train split (of ``train_fold``),
    normalised with a model package's statistics (``mean``, ``std``: the 9 channels)."""
    from sklearn.linear_model import Ridge

    from cutlab.data.windows import raw_windows

    states, inputs = raw_windows(train_folder, "train", 1, train_fold)
    ts, tv = (states - mean[:6]) / std[:6], (inputs - mean[6:]) / std[6:]
    feats = np.concatenate([ts[:, 0].reshape(len(ts), -1), tv[:, 1].reshape(len(tv), -1)], 1)
    arx = Ridge(alpha=1e-3).fit(feats, ts[:, 1, :, :3].reshape(len(ts), -1))
    return LinearArx(tuple(tuple(float(v) for v in row) for row in arx.coef_),
                     tuple(float(v) for v in arx.intercept_))
