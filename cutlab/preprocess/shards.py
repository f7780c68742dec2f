"""Parquet shards of blocks and the channel statistics (deterministic bytes)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cutlab.atomic import write_durable
from cutlab.preprocess.manifest import CHANNELS, ChannelStats, Shard

QUANTILES = (0.01, 0.05, 0.5, 0.95, 0.99)


def _fixed_list(values: np.ndarray) -> pa.FixedSizeListArray:
    flat = np.ascontiguousarray(values, dtype=np.float32).reshape(values.shape[0], -1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])


def _layout_metadata(cols: dict[str, np.ndarray]) -> dict[bytes, bytes]:
    """The fixed-size list columns' shape and channel names, in the Arrow schema (``cutlab.columns``):
    a reader need not take them from prose."""
    state_shape = list(np.shape(cols["state"])[1:]) or [0]
    input_shape = list(np.shape(cols["input"])[1:]) or [0]
    state, inputs = list(CHANNELS[:6]), list(CHANNELS[6:])
    doc = {"state": {"shape": state_shape, "channels": state, "normalised": True},
           "input": {"shape": input_shape, "channels": inputs, "normalised": True},
           "state_raw": {"shape": state_shape, "channels": state, "units": "m, N"},
           "input_raw": {"shape": input_shape, "channels": inputs, "units": "N"},
           "layout": "row-major: block step, then channel"}
    return {b"cutlab.columns": json.dumps(doc, sort_keys=True).encode()}


def block_table(cols: dict[str, np.ndarray]) -> pa.Table:
    """One row per block: trial_id, block_index, start_time_ns, object, split, fold and the fixed-size
    list columns ``state``/``input`` (normalised) and ``state_raw``/``input_raw`` (physical units);
    their shapes and channel names are in the schema metadata (``cutlab.columns``)."""
    return pa.table({
        "trial_id": pa.array(cols["trial_id"], pa.string()),
        "block_index": pa.array(cols["block_index"], pa.int32()),
        "start_time_ns": pa.array(cols["start_time_ns"], pa.int64()),
        "object": pa.array(cols["object"], pa.string()),
        "split": pa.array(cols["split"], pa.string()),
        "fold": pa.array(cols["fold"], pa.int32()),
        "state": _fixed_list(cols["state"]),
        "input": _fixed_list(cols["input"]),
        "state_raw": _fixed_list(cols["state_raw"]),
        "input_raw": _fixed_list(cols["input_raw"]),
    }).replace_schema_metadata(_layout_metadata(cols))


def write_shards(folder: Path, split: str, table: pa.Table, max_rows: int) -> list[Shard]:
    """``<split>-<nnnnn>.parquet`` files of at most ``max_rows`` rows (zstd); their manifest entries."""
    out = []
    for i, start in enumerate(range(0, max(table.num_rows, 1), max_rows)):
        part = table.slice(start, max_rows)
        if part.num_rows == 0:
            break
        name = f"{split}-{i:05d}.parquet"
        sink = pa.BufferOutputStream()
        pq.write_table(part, sink, compression="zstd", row_group_size=max_rows)
        digest = write_durable(folder / name, sink.getvalue().to_pybytes())
        out.append(Shard(file=name, split=split, rows=part.num_rows, sha256=digest))
    return out


def channel_stats(values: np.ndarray, mean: np.ndarray, std: np.ndarray) -> dict[str, ChannelStats]:
    """Per channel (columns of ``values``, N x 9): the scaler's mean/std plus count, min, max, quantiles."""
    q = np.quantile(values, QUANTILES, axis=0) if len(values) else np.full((len(QUANTILES), 9), np.nan)
    out = {}
    for c, name in enumerate(CHANNELS):
        lo, hi = float(values[:, c].min()), float(values[:, c].max())
        out[name] = ChannelStats(
            mean=float(mean[c]), std=float(std[c]), count=int(values.shape[0]), min=lo, max=hi,
            quantiles={f"q{round(p * 100):02d}": float(q[i, c]) for i, p in enumerate(QUANTILES)},
            measured_std=0.0 if lo == hi else None)
    return out
