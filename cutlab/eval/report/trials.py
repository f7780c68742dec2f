"""Trials as the report reads them: logs and MPC sidecars, critical instants and stall onsets."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cutlab.errors import InputError
from cutlab.trial import TrialRecord

#: Stall: a window of at least this long (s) in which the cut depth advanced less than this (m).
STALL_WINDOW_S = 5.0
STALL_ADVANCE_M = 0.5e-3


def stall_onset(t_s: np.ndarray, depth_m: np.ndarray, window_s: float = STALL_WINDOW_S,
                advance_m: float = STALL_ADVANCE_M) -> float | None:
    """Start (s) of the last window of at least ``window_s`` in which the cut depth advanced by
    less than ``advance_m``; None when the cut never stalled that long. Only time after the cut
    began counts: the approach before contact (depth 0) is no stall, however long it takes.

    Args:
        t_s: ``N`` increasing sample times (s).
        depth_m: ``N`` cut depth (m); its running maximum is used (the depth reached).
    """
    t = np.asarray(t_s, dtype=np.float64)
    d = np.asarray(depth_m, dtype=np.float64)
    keep = np.isfinite(t) & np.isfinite(d)
    t, d = t[keep], d[keep]
    began = np.flatnonzero(d > 0)
    if not began.size:
        return None  # never entered the object: nothing stalled
    start = max(int(began[0]) - 1, 0)  # the last sample at depth 0: where cutting starts
    t, d = t[start:], d[start:]
    if t.size < 2:
        return None
    reached = np.maximum.accumulate(d)
    # For each start i, the last sample j whose depth is still within advance_m of the start;
    # [t_i, t_j] is a stall window when it is long enough. Both ends grow with i, so the windows
    # that overlap form runs; the last run's first start is the onset.
    last = np.searchsorted(reached, reached + advance_m, side="left") - 1
    starts = np.flatnonzero((t[last] - t) >= window_s - 1e-9)
    if starts.size == 0:
        return None
    breaks = np.flatnonzero(t[last[starts[:-1]]] < t[starts[1:]])
    return float(t[starts[breaks[-1] + 1] if breaks.size else starts[0]])


def step_s(t: np.ndarray) -> float:
    """The sample period (s) of a record's times: their median step; 0 for one sample."""
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


@dataclass
class Trial:
    """One loaded trial of a force-critical figure, with its marked instants (s from start)."""

    controller: str
    row: pd.Series
    record: TrialRecord | None
    note: str | None
    t: np.ndarray | None = None
    critical: np.ndarray | None = None
    stop_s: float | None = None
    stall_s: float | None = None
    sidecar: dict[str, np.ndarray] | None = None


def load(campaign_dir: Path, row: pd.Series) -> tuple[TrialRecord | None, str | None]:
    """The trial's record, or None and why not."""
    from cutlab.logs.trial_mcap import read_trial

    rel = row.get("trial_file")
    if not isinstance(rel, str) or not rel:
        return None, "no trial file in the results"
    path = campaign_dir / rel
    if not path.exists():
        return None, f"trial log `{rel}` is missing"
    try:
        record, _ = read_trial(path)
    except InputError as exc:
        return None, f"trial log `{rel}` is unreadable ({exc})"
    return record, None


def load_sidecar(campaign_dir: Path, row: pd.Series) -> dict[str, np.ndarray] | None:
    """The MPC sidecar ``<stem>.mpc.npz`` of a trial, if present and well formed."""
    rel = row.get("trial_file")
    if not isinstance(rel, str) or not rel.endswith(".mcap"):
        return None
    path = campaign_dir / (rel[: -len(".mcap")] + ".mpc.npz")
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            t_ns, predicted = np.asarray(z["t_ns"]), np.asarray(z["predicted"], dtype=np.float64)
    except (OSError, ValueError, KeyError):
        return None
    if predicted.ndim != 3 or predicted.shape[0] != t_ns.shape[0] or predicted.shape[2] != 3:
        return None
    return {"t_ns": t_ns, "predicted": predicted}


def prepare(trial: Trial, critical_force: float) -> None:
    """Times and critical instants of a loaded trial."""
    rec = trial.record
    assert rec is not None
    t0 = int(rec.t_ns[0]) if len(rec) else 0
    trial.t = (np.asarray(rec.t_ns, dtype=np.int64) - t0) * 1e-9
    trial.critical = np.linalg.norm(rec.force, axis=1) > critical_force
    outcome = str(trial.row.get("outcome", ""))
    stops = trial.row.get("protective_stops", 0)
    if len(rec) and (outcome == "protective_stop" or (pd.notna(stops) and int(stops) > 0)):
        # The supervisor stops the trial: its last sample is the stop instant.
        trial.stop_s = float(trial.t[-1])
    if "cut_depth" in rec.sim:
        trial.stall_s = stall_onset(trial.t, np.asarray(rec.sim["cut_depth"]).reshape(len(rec), -1)[:, 0])
