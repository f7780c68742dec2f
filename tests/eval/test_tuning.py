"""Tuning: candidate sets, the ranking rule, tuning seeds apart from evaluation seeds."""

from __future__ import annotations

from cutlab.eval.protocol import EVAL_SEED_BASE
from cutlab.eval.tuning import (
    BASELINE_SPACE,
    CandidateResult,
    TuningConfig,
    TuningRow,
    baseline_candidates,
    mpc_candidates,
    score,
)
from cutlab.mpc.controller import MpcConfig
from cutlab.rig.controllers import FixedTrajectoryConfig


def _row(completed, depth, height=30.0, rate=1.0, stops=0):
    return TuningRow(object="cake", seed=0, outcome="x", completed=completed, cut_depth_mm=depth,
                     object_height_mm=height, cutting_rate_mm_s=rate, peak_force_n=1.0,
                     protective_stops=stops)


def test_ranking_prefers_completion_then_depth_then_rate():
    p = FixedTrajectoryConfig()
    ram = score(1, p, [_row(False, 6.0, rate=4.2, stops=1)] * 3)  # quick protective stop
    deep = score(2, p, [_row(False, 18.0, rate=0.3)] * 3)
    fast = score(3, p, [_row(True, 30.0, rate=8.0)] * 2 + [_row(False, 29.0, rate=8.0)])
    done = score(4, p, [_row(True, 30.0, rate=2.0)] * 3)
    assert abs(ram.depth_fraction - 0.2) < 1e-12 and ram.protective_stops == 3
    order = sorted([ram, deep, fast, done], key=CandidateResult.rank_key, reverse=True)
    assert [e.candidate for e in order] == [4, 3, 2, 1]


def test_candidates_start_with_the_default_and_stay_in_range():
    cfg = TuningConfig(candidates=16, seeds=3, seed=5)
    cands = baseline_candidates(cfg)
    assert len(cands) == 16 and cands[0] == FixedTrajectoryConfig()
    lo, hi, _ = BASELINE_SPACE["k_a"]
    assert all(lo <= c.k_a <= hi and c.kp_y == c.kp_z for c in cands[1:])
    assert baseline_candidates(cfg) == cands  # seeded
    m = mpc_candidates(cfg, MpcConfig(samples=100))
    assert m[0] == MpcConfig(samples=100) and all(c.samples == 100 for c in m)
    lo, hi, _ = BASELINE_SPACE["k_a"]
    assert all(0.1 <= c.weights.c_terminal <= 100.0 for c in m[1:])
    assert min(cfg.seed_list()) > EVAL_SEED_BASE + 1000


def test_halving_rungs_and_survivors():
    import pytest

    from cutlab.config import ConfigError
    from cutlab.eval.tuning import _survivors

    assert TuningConfig(seeds=3).rungs() == (3,)
    assert TuningConfig(seeds=3, method="halving").rungs() == (1, 3)
    assert TuningConfig(seeds=10, method="halving", eta=3).rungs() == (1, 3, 9, 10)
    assert TuningConfig(seeds=1, method="halving").rungs() == (1,)
    with pytest.raises(ConfigError, match=r"tuning\.method"):
        TuningConfig(method="grid")
    p = FixedTrajectoryConfig()
    table = [score(i, p, [_row(True, 30.0, rate=float(i))]) for i in range(7)]
    assert _survivors(table, 3) == [0, 4, 5, 6]  # the best ceil(7/3) = 3, and the default
    assert _survivors(table[::-1], 3) == [0, 4, 5, 6]
    assert _survivors(table[1:], 2) == [0, 4, 5, 6]  # 6 of them: the best 3, the default besides
    assert _survivors(table[:1], 3) == [0]


def test_a_halving_search_drops_weak_candidates_and_keeps_the_default(tmp_path):
    from cutlab.eval.tuning import TuningRun, tune_baseline
    from cutlab.parallel import Backend
    from cutlab.rig.config import RigConfig

    cfg = TuningConfig(candidates=5, seeds=3, method="halving", eta=2)
    run = TuningRun(tmp_path, Backend(workers=1), RigConfig(time_limit=4.0))
    doc = tune_baseline(["zucchini"], cfg, run)["zucchini"]
    trials = {c.candidate: c.trials for c in doc.candidates}
    # rungs (1, 2, 3): 5 candidates on seed 1; the best 3 (with the default) on seed 2; 2 or 3 on seed 3.
    assert sorted(trials.values(), reverse=True)[:2] == [3, 3] and min(trials.values()) == 1
    assert trials[0] == 3 and doc.default.trials == 3
    assert doc.best.trials == 3 and doc.method == "halving"
    assert doc.trials == sum(trials.values()) < 5 * 3
    assert 0 < doc.sim_time_s <= doc.trials * 4.0 + 1e-9
    again = tune_baseline(["zucchini"], cfg, run)["zucchini"]  # cached
    assert again == doc
