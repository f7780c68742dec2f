"""Preprocessing defaults that fit the data (issue 29 item 7).

A real arm's topics are rarely at the paper's 100 Hz (a YuMi's pose at 78 Hz, say), and a bag seldom
logs a reference force, so fixed defaults failed on every real bag. What ``cutlab preprocess`` is
not told, it chooses from the catalog's per-trial rates and roles, before anything is read:

* the rate: the paper's 100 Hz, or, where a trial's pose or wrench is sampled slower, the highest
  rate every trial supports (its slowest role's mean rate, rounded down to a whole Hz above 1 Hz):
  resampling above a signal's own rate would invent samples;
* the input: the logged reference force (the MPC's action) when every trial has one, else the
  measured force (the paper's input).

Each choice comes back with its reason, which the command prints and the manifest keeps.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cutlab.store.catalog import TrialRow

#: The paper's grid (Hz): the rate chosen when every trial supports it.
DEFAULT_RATE_HZ = 100.0
#: The roles whose slowest rate bounds the grid: the state is position and force.
GRID_ROLES = ("ee_pose", "wrench")


def supported_rate(rows: Mapping[str, TrialRow]) -> tuple[float, str]:
    """(the highest rate every trial supports, the trial whose slowest grid role sets it)."""
    def slowest(t: str) -> float:
        # A force-only trial bounds nothing here: reading it refuses it by name (TrialLog.require_pose).
        return min(float(rows[t].rates.get(r) or math.inf) for r in GRID_ROLES)

    slow = min(rows, key=slowest)
    return slowest(slow), slow


def resolve(rate_hz: float | None, input_kind: str | None, rows: Mapping[str, TrialRow]
            ) -> tuple[float, str, dict[str, str]]:
    """(rate Hz, input) with what was not given (None) chosen from ``rows`` (trial id -> catalog
    row), and the reason for each choice (key ``rate_hz`` / ``input``; empty where both were given)."""
    chosen: dict[str, str] = {}
    if rate_hz is None:
        rate, slow = supported_rate(rows)
        if rate >= DEFAULT_RATE_HZ:
            pick = DEFAULT_RATE_HZ
            chosen["rate_hz"] = f"{pick:g} Hz, the default (every trial is sampled at least as fast)"
        else:
            pick = float(math.floor(rate)) if rate >= 2.0 else rate
            chosen["rate_hz"] = (f"{pick:g} Hz, the highest every trial supports (trial {slow[:12]}'s "
                                 f"slowest of pose and wrench is sampled at {rate:.3f} Hz)")
        rate_hz = pick
    if input_kind is None:
        lacking = sorted(t for t, row in rows.items() if not row.rates.get("reference_force"))
        if lacking:
            kind = "measured_force"
            chosen["input"] = (f"measured_force: {len(lacking)} of {len(rows)} trials logged no reference "
                               f"force (e.g. {lacking[0][:12]})")
        else:
            kind = "reference_force"
            chosen["input"] = "reference_force: every trial logged one (the MPC's action)"
        input_kind = kind
    return rate_hz, input_kind, chosen
