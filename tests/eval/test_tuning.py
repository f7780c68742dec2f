"""Tuning: candidate sets, the ranking rule, tuning seeds apart from evaluation seeds."""

from __future__ import annotations

from cutlab.eval.campaign import EVAL_SEED_BASE
from cutlab.eval.tuning import (
    BASELINE_SPACE,
    TuningConfig,
    baseline_candidates,
    mpc_candidates,
    rank_key,
    score,
)
from cutlab.rig.controllers import FixedTrajectoryConfig


def _row(completed, depth, height=30.0, rate=1.0, stops=0):
    return {"completed": completed, "cut_depth_mm": depth, "object_height_mm": height,
            "cutting_rate_mm_s": rate, "protective_stops": stops}


def test_ranking_prefers_completion_then_depth_then_rate():
    ram = {"candidate": 1, **score([_row(False, 6.0, rate=4.2, stops=1)] * 3)}  # quick protective stop
    deep = {"candidate": 2, **score([_row(False, 18.0, rate=0.3)] * 3)}
    fast = {"candidate": 3, **score([_row(True, 30.0, rate=8.0)] * 2 + [_row(False, 29.0, rate=8.0)])}
    done = {"candidate": 4, **score([_row(True, 30.0, rate=2.0)] * 3)}
    assert abs(ram["depth_fraction"] - 0.2) < 1e-12 and ram["protective_stops"] == 3
    order = sorted([ram, deep, fast, done], key=rank_key, reverse=True)
    assert [e["candidate"] for e in order] == [4, 3, 2, 1]


def test_candidates_start_with_the_default_and_stay_in_range():
    cfg = TuningConfig(candidates=16, seeds=3, seed=5)
    cands = baseline_candidates(cfg)
    assert len(cands) == 16 and cands[0] == FixedTrajectoryConfig().__dict__
    lo, hi, _ = BASELINE_SPACE["k_a"]
    assert all(lo <= c["k_a"] <= hi and c["kp_y"] == c["kp_z"] for c in cands[1:])
    assert baseline_candidates(cfg) == cands  # seeded
    m = mpc_candidates(cfg, {"samples": 100})
    assert m[0] == {"samples": 100} and all(c["samples"] == 100 for c in m)
    assert min(cfg.seed_list()) > EVAL_SEED_BASE + 1000
