"""The claim table: per class, the MPC against every control run on the same seeds.

A claim about the MPC compares it with controllers that lack what it is meant to add
(docs/evaluation.md, "Controls"): the same MPC without the learned model (``mpc-cv``, ``mpc-zero``;
``mpc-arx`` with a linear one),
no planning at the same force bound (``push``), the tuned fixed trajectory at that bound
(``baseline-bounded``) and unbounded (``baseline``). Each difference is the MPC's cutting rate minus
the control's, paired by seed, over model runs x seeds with a two-level bootstrap CI
(:func:`cutlab.eval.stats.nested_paired_difference`); ``mpc − mpc-cv`` is what the learned model
adds. An MPC trial counts only when the MPC did at least :data:`CLAIM_CONTROL_SHARE` of its cut
(the rest were the start-up controller's, so they say nothing about the MPC); how many were left
out is reported. Beside each rate: the time above the force-critical threshold and the peak force,
since a controller that is faster by pressing longer above the critical force makes a trade-off,
not a win.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import pandas as pd

from cutlab.eval.stats import PairedComparison, model_runs, nested_paired_difference

#: The share of its cut depth an MPC trial must have done under the MPC's control to count.
CLAIM_CONTROL_SHARE = 0.8
#: The controls of a claim, in the order the tables show them.
CONTROLS = ("mpc-cv", "mpc-zero", "mpc-arx", "push", "baseline-bounded", "baseline")


@dataclass(frozen=True)
class Cell:
    """One controller on one class: trials, completions, mean rate (mm/s), mean time above the
    critical force (s), highest peak force (N)."""

    controller: str
    trials: int
    completed: int
    rate_mean: float
    critical_time_mean: float
    peak_force_max: float


@dataclass(frozen=True)
class ClaimRow:
    """One class of the claim table.

    Attributes:
        object, seen: the class, and whether the runs were trained on it (None: unknown).
        primary: the MPC's cell over the trials that count.
        counted, trials: the MPC's trials that count, and all of them.
        controls: each control's cell (every trial).
        differences: the MPC's rate minus each control's (mm/s), paired by seed.
    """

    object: str
    seen: bool | None
    primary: Cell
    counted: int
    trials: int
    controls: dict[str, Cell]
    differences: dict[str, PairedComparison]


def _cell(rows: pd.DataFrame, controller: str) -> Cell:
    def mean(col: str) -> float:
        return float(rows[col].mean()) if col in rows and len(rows) else math.nan

    peak = float(rows["peak_force_n"].max()) if "peak_force_n" in rows and len(rows) else math.nan
    return Cell(controller, len(rows), int(rows["completed"].astype(bool).sum()) if len(rows) else 0,
                mean("cutting_rate_mm_s"), mean("critical_time_s"), peak)


def counts_in_claim(rows: pd.DataFrame) -> pd.Series:
    """Which of a planner's trials count: at least :data:`CLAIM_CONTROL_SHARE` of the cut under its
    control (a results frame without ``controlled_depth_fraction`` counts every trial)."""
    if "controlled_depth_fraction" not in rows:
        return pd.Series(True, index=rows.index)
    share = rows["controlled_depth_fraction"].astype(float)
    return share.isna() | (share >= CLAIM_CONTROL_SHARE)


def claim_table(results: pd.DataFrame, objects: Sequence[str], primary: str = "mpc",
                controls: Sequence[str] = CONTROLS) -> list[ClaimRow]:
    """The claim table of a campaign's results (module docstring); classes without trials of the
    primary are left out, as are controls the campaign did not run."""
    out = []
    nested = len(model_runs(results, primary)) > 1
    for obj in objects:
        here = results[results["object"] == obj]
        mine = here[here["controller"] == primary]
        if not len(mine):
            continue
        keep = counts_in_claim(mine)
        counted = mine[keep]
        cells, diffs = {}, {}
        for c in controls:
            theirs = here[here["controller"] == c]
            if not len(theirs) or c == primary:
                continue
            cells[c] = _cell(theirs, c)
            # A control with several model runs (another learned variant): its mean over runs per seed.
            b = theirs.groupby("seed")["cutting_rate_mm_s"].mean()
            rates = mine.assign(cutting_rate_mm_s=mine["cutting_rate_mm_s"].where(keep))
            if nested:
                a = rates.pivot(index="run_id", columns="seed", values="cutting_rate_mm_s")
            else:
                a = rates.set_index("seed")["cutting_rate_mm_s"].to_frame().T
            diffs[c] = nested_paired_difference(a, b, labels=(primary, c), cells=True)
        seen = bool(here["seen"].astype(bool).any()) if "seen" in here and len(here) else None
        out.append(ClaimRow(obj, seen, _cell(counted, primary), int(keep.sum()), len(mine), cells, diffs))
    return out
