"""``BlockDataset``: training windows of ``H + 1`` consecutive blocks of one trial, as torch tensors.

The split's shards are read once with pyarrow into contiguous numpy arrays (no per-row Python
objects); an item is a slice of those arrays. Rows are stored sorted by (trial_id, block_index), so
a window starting at row ``i`` is valid when row ``i + H`` has the same trial and block index
``block_index[i] + H``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import Dataset

from cutlab.errors import InputError
from cutlab.preprocess.manifest import Stats, verify_preprocessing


def window_starts(trial_codes: np.ndarray, block_index: np.ndarray, horizon: int) -> np.ndarray:
    """Rows ``i`` where rows ``i .. i+horizon`` are consecutive blocks of one trial (sorted rows)."""
    n = trial_codes.shape[0] - horizon
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    same = trial_codes[horizon:] == trial_codes[:n]
    consecutive = (block_index[horizon:] - block_index[:n]) == horizon
    return np.flatnonzero(same & consecutive).astype(np.int64)


def _fixed(col: pa.ChunkedArray, width: int) -> np.ndarray:
    arr = col.combine_chunks()
    return arr.values.to_numpy(zero_copy_only=False).reshape(len(arr), -1, width)


class BlockDataset(Dataset):
    """Map-style dataset of windows over one split of a ``pre-<hash>/`` folder.

    Args:
        folder: the preprocessed folder (holding manifest.json).
        split: ``train``, ``val``, ``test`` or ``all`` (every block); for a k-fold folder
            (``--folds``) ``all``, or ``train`` / ``val`` / ``test`` with ``fold`` (test: that
            fold, val: the next fold, train: the other K - 2 folds).
        horizon: ``H``; an item holds ``H + 1`` consecutive blocks.
        fold: the held-out fold of a k-fold folder.

    An item is a dict: ``states`` ((H+1) x M x 6) and ``inputs`` ((H+1) x M x 3), normalised
    float32; ``states_raw`` / ``inputs_raw`` the same in physical units (m, N); ``trial`` (index into
    :attr:`trial_ids`) and ``block_index`` of the first block. Row ``b``'s input is ``v_b``; the
    model pairs ``states[k]`` with ``inputs[k + 1]``.
    """

    def __init__(self, folder: Path | str, split: str, horizon: int, fold: int | None = None):
        if horizon < 0:
            raise InputError(f"horizon {horizon}: must be >= 0")
        self.folder = Path(folder)
        self.manifest = verify_preprocessing(self.folder)
        self.stats = Stats.load(self.folder)
        self.horizon = horizon
        m = self.manifest.block_size
        k = self.manifest.k_folds
        if k is not None:
            if split not in ("all", "train", "val", "test") or (split != "all" and fold is None):
                raise InputError(f"{self.folder}: a {k}-fold folder serves split 'all', or "
                                 "'train'/'val'/'test' with fold=")
            files = [s.file for s in self.manifest.shards]
        else:
            if fold is not None:
                raise InputError(f"{self.folder}: not a k-fold folder (fold={fold})")
            known = sorted({s.split for s in self.manifest.shards})
            if split not in (*known, "all"):
                raise InputError(f"{self.folder}: no split {split!r} (splits: {', '.join(known)}, all)")
            files = [s.file for s in self.manifest.shards if split in (s.split, "all")]
        cols = ["trial_id", "block_index", "fold", "state", "input", "state_raw", "input_raw"]
        table = pa.concat_tables([pq.read_table(self.folder / f, columns=cols) for f in files])
        if k is not None and split != "all":
            # Fold `fold` is the test data; the next fold validates (early stopping), so model
            # selection never sees the test fold; the other K - 2 folds train.
            folds = table.column("fold").to_numpy()
            val_fold = (fold + 1) % int(k)
            keep = {"test": folds == fold, "val": folds == val_fold,
                    "train": (folds != fold) & (folds != val_fold)}[split]
            table = table.filter(pa.array(keep))
        tid = table.column("trial_id").combine_chunks().dictionary_encode()
        self.trial_ids: list[str] = tid.dictionary.to_pylist()
        self.trial_codes = tid.indices.to_numpy(zero_copy_only=False).astype(np.int64)
        self.block_index = table.column("block_index").to_numpy().astype(np.int64)
        self.state = _fixed(table.column("state"), 6)
        self.input = _fixed(table.column("input"), 3)
        self.state_raw = _fixed(table.column("state_raw"), 6)
        self.input_raw = _fixed(table.column("input_raw"), 3)
        assert self.state.shape[1] == m
        self.starts = window_starts(self.trial_codes, self.block_index, horizon)

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def __getitem__(self, i: int) -> dict[str, Any]:
        r = int(self.starts[i])
        w = slice(r, r + self.horizon + 1)
        return {"states": torch.from_numpy(self.state[w].copy()),
                "inputs": torch.from_numpy(self.input[w].copy()),
                "states_raw": torch.from_numpy(self.state_raw[w].copy()),
                "inputs_raw": torch.from_numpy(self.input_raw[w].copy()),
                "trial": int(self.trial_codes[r]), "block_index": int(self.block_index[r])}

    def denormalise(self, states: torch.Tensor | np.ndarray, inputs: torch.Tensor | np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Normalised states/inputs back in physical units with stats.json (float64)."""
        mean, std = self.stats.mean(), self.stats.std()
        s = np.asarray(states, dtype=np.float64) * std[:6] + mean[:6]
        v = np.asarray(inputs, dtype=np.float64) * std[6:] + mean[6:]
        return s, v


def raw_windows(folder: Path, split: str, horizon: int, fold: int | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Windows of ``horizon + 1`` blocks in physical units (m, N): states (N, H+1, M, 6), inputs
    (N, H+1, M, 3). A model normalises them with its own statistics, not the folder's."""
    ds = BlockDataset(folder, split, horizon, fold)
    if len(ds) == 0:
        where = f"split {split!r}" + (f" of fold {fold}" if fold is not None else "")
        raise InputError(f"{folder}: {where} has no run of {horizon + 1} consecutive blocks in one trial")
    rows = ds.starts[:, None] + np.arange(horizon + 1)
    return ds.state_raw[rows].astype(np.float64), ds.input_raw[rows].astype(np.float64)
