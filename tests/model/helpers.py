"""A tiny synthetic preprocessed blocks folder (no rig, no store): learnable block dynamics."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cutlab.preprocess.manifest import BlocksConfig, Manifest, Stats, TrialEntry
from cutlab.preprocess.shards import block_table, channel_stats, write_shards

SPLITS = {"train": 6, "val": 2, "test": 2}


def _synthetic_trial(rng: np.random.Generator, blocks: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Linear block dynamics: states ``blocks x m x 6`` (positions, forces), inputs ``blocks x m x 3``."""
    v = np.cumsum(rng.normal(0, 0.3, (blocks, m, 3)), axis=0) * 0.3
    f = np.zeros((blocks, m, 3))
    p = np.zeros((blocks, m, 3))
    for b in range(1, blocks):
        f[b] = 0.7 * f[b - 1] + 0.3 * v[b]
        p[b] = 0.5 * v[b] - 0.3 * f[b - 1] + rng.normal(0, 0.01, (m, 3))
    return np.concatenate([p, f], axis=2), v


def synthetic_pre(folder: Path, m: int = 4, blocks: int = 16, seed: int = 0, position_std: float = 0.001
                  ) -> Path:
    """``folder`` as a ``pre-<hash>/`` folder: trials per split of ``blocks`` blocks of ``m`` samples.

    Dynamics: the relative positions of block b+1 follow from the input v_{b+1} and the forces of b
    (positions in mm-scale metres, forces and inputs in N). The folder normalises positions with
    ``position_std`` (m): the same seed gives the same physical data whatever its normalisation.
    """
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    shards, trials, splits = [], {}, {}
    for split, n in SPLITS.items():
        ids, states, inputs = [], [], []
        for k in range(n):
            tid = f"{split}{k:02d}" + "0" * 58
            state, v = _synthetic_trial(rng, blocks, m)
            ids.append(tid)
            states.append(state)
            inputs.append(v)
            trials[tid] = TrialEntry(object="cake", split=split, fold=-1, samples=blocks * m,
                                     blocks=blocks, t0_ns=0, source="synthetic")
        splits[split] = ids
        raw = np.concatenate(states) * np.array([0.001] * 3 + [1.0] * 3)  # m, N
        s = (raw / np.array([position_std] * 3 + [1.0] * 3)).astype(np.float32)
        i = np.concatenate(inputs).astype(np.float32)
        cols = {"trial_id": np.repeat(np.array(ids, dtype=object), blocks),
                "block_index": np.tile(np.arange(blocks), n), "start_time_ns": np.zeros(n * blocks, np.int64),
                "object": np.array(["cake"] * (n * blocks), dtype=object),
                "split": np.array([split] * (n * blocks), dtype=object),
                "fold": np.full(n * blocks, -1, np.int32), "state": s, "input": i,
                "state_raw": raw.astype(np.float32), "input_raw": i}
        shards += write_shards(folder, split, block_table(cols), 10_000)
    mean = np.zeros(9)
    std = np.array([position_std] * 3 + [1.0] * 6)
    vals = np.concatenate([s.reshape(-1, 6), i.reshape(-1, 3)], axis=1)
    stats_sha = Stats(fitted_on="train", channels=channel_stats(vals, mean, std)).save(folder)
    config = BlocksConfig(dataset="syn@v1", block_size=m, rate_hz=100.0, input="measured_force", seed=0,
                          shard_rows=10_000, split={"train": 0.6, "val": 0.2, "test": 0.2})
    Manifest(config=config, config_hash="0" * 64, dataset="syn@v1", splits=splits, trials=trials,
             shards=tuple(shards), stats_sha256=stats_sha, columns={}, conventions={}, versions={}
             ).save(folder)
    return folder


def synthetic_kfold_pre(folder: Path, k: int = 3, trials: int = 6, m: int = 4, blocks: int = 16,
                        seed: int = 0) -> Path:
    """Like :func:`synthetic_pre`, as a grouped k-fold folder (``--folds k``): split ``all``, trial i in
    fold ``i % k``."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    ids, states, inputs, folds, info = [], [], [], [], {}
    for t in range(trials):
        tid = f"all{t:02d}" + "0" * 59
        state, v = _synthetic_trial(rng, blocks, m)
        ids.append(tid)
        states.append(state)
        inputs.append(v)
        folds.append(t % k)
        info[tid] = TrialEntry(object="cake", split="all", fold=t % k, samples=blocks * m, blocks=blocks,
                               t0_ns=0, source="synthetic")
    n = trials
    s = np.concatenate(states).astype(np.float32)
    i = np.concatenate(inputs).astype(np.float32)
    cols = {"trial_id": np.repeat(np.array(ids, dtype=object), blocks),
            "block_index": np.tile(np.arange(blocks), n), "start_time_ns": np.zeros(n * blocks, np.int64),
            "object": np.array(["cake"] * (n * blocks), dtype=object),
            "split": np.array(["all"] * (n * blocks), dtype=object),
            "fold": np.repeat(np.array(folds, np.int32), blocks), "state": s, "input": i,
            "state_raw": s * np.array([0.001] * 3 + [1.0] * 3, dtype=np.float32), "input_raw": i}
    shards = write_shards(folder, "all", block_table(cols), 10_000)
    vals = np.concatenate([s.reshape(-1, 6), i.reshape(-1, 3)], axis=1)
    stats_sha = Stats(fitted_on="all", channels=channel_stats(
        vals, np.zeros(9), np.array([0.001] * 3 + [1.0] * 6))).save(folder)
    config = BlocksConfig(dataset="syn@v1", block_size=m, rate_hz=100.0, input="measured_force", seed=0,
                          shard_rows=10_000, folds=k)
    Manifest(config=config, config_hash="1" * 64, dataset="syn@v1", splits={"all": tuple(ids)}, trials=info,
             shards=tuple(shards), stats_sha256=stats_sha, columns={}, conventions={}, versions={},
             folds=tuple(tuple(t for t, fo in zip(ids, folds, strict=True) if fo == j) for j in range(k))
             ).save(folder)
    return folder
