"""Tuning: candidate sets, the ranking rule, tuning seeds apart from evaluation seeds, halving, TPE
until a plateau, parameters left at a bound."""

from __future__ import annotations

import pytest

from cutlab.eval.protocol import EVAL_SEED_BASE
from cutlab.eval.spaces import BASELINE_SPACE, MPC_SPACE, Param, Space, push_space
from cutlab.eval.tuning import (
    CandidateResult,
    Search,
    TuningConfig,
    TuningRow,
    TuningRun,
    drawn_candidates,
    reached_plateau,
    score,
    tune,
)
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryConfig
from cutlab.rig.push import PushConfig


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


def _param(space: Space, key: str) -> Param:
    return next(p for p in space.params if p.key == key)


def test_candidates_start_with_the_default_and_stay_in_range():
    cfg = TuningConfig(candidates=16, seeds=3, seed=5)
    cands = [c for _, c in drawn_candidates(BASELINE_SPACE, FixedTrajectoryConfig(), cfg, 1)]
    assert len(cands) == 16 and cands[0] == FixedTrajectoryConfig()
    k_a = _param(BASELINE_SPACE, "k_a")
    assert all(k_a.low <= c.k_a <= k_a.high and c.kp_y == c.kp_z for c in cands[1:])
    assert [c for _, c in drawn_candidates(BASELINE_SPACE, FixedTrajectoryConfig(), cfg, 1)] == cands  # seed
    m = [c for _, c in drawn_candidates(MPC_SPACE, MpcConfig(samples=100), cfg, 2)]
    assert m[0] == MpcConfig(samples=100) and all(c.samples == 100 for c in m)
    c_t = _param(MPC_SPACE, "weights.c_terminal")
    assert all(c_t.low <= c.weights.c_terminal <= c_t.high for c in m[1:])
    assert min(cfg.seed_list()) > EVAL_SEED_BASE + 1000


def test_the_baseline_box_reaches_what_the_arm_can_track():
    """Descent up to 0.2 m/s (the arm's speed limit is 0.25 m/s) and K_a up to the admittance loop's
    stability limit against the holder (K_a k T = 1 at 0.04 m/(s N))."""
    z, stroke = _param(BASELINE_SPACE, "z_decrement"), _param(BASELINE_SPACE, "stroke_duration")
    assert z.high / stroke.low == pytest.approx(0.2) and z.high / stroke.low <= RigConfig().robot.max_speed
    k_a = _param(BASELINE_SPACE, "k_a")
    assert k_a.high * RigConfig().robot.holder_stiffness / RigConfig().control_rate == pytest.approx(1.0)
    assert _param(BASELINE_SPACE, "kp").low < 1.0 < _param(BASELINE_SPACE, "kp").high  # the real runs' 1/s


def test_at_bounds_flags_parameters_near_an_edge_of_their_box():
    space = push_space(8.0)
    mid = {"k_a": 0.005, "saw_amplitude": 4.0, "saw_period": 1.0}
    assert space.at_bounds(mid) == ()
    edge = {"k_a": 0.0005 * 1.1, "saw_amplitude": 7.9, "saw_period": 1.0}  # log scale for k_a
    assert space.at_bounds(edge) == ("k_a=low", "saw_amplitude=high")
    assert space.values_of(PushConfig(saw_amplitude=2.0))["saw_amplitude"] == 2.0


def test_a_plateau_is_less_than_the_share_over_the_last_quarter():
    p = FixedTrajectoryConfig()

    def table(rates):
        return [score(i, p, [_row(True, 30.0, rate=r)]) for i, r in enumerate(rates)]

    assert reached_plateau(table([1, 2, 5, 5, 5, 5, 5, 5.05]), 0.02)  # +1 % over the last two
    assert not reached_plateau(table([1, 2, 5, 5, 5, 5, 5, 5.2]), 0.02)  # +4 %
    assert not reached_plateau(table([5.0]), 0.02)  # nothing before the last quarter
    assert reached_plateau(table([5] * 7 + [1.0]), 0.02)  # a worse candidate keeps the best where it was
    deeper = [*table([5] * 7), score(7, p, [_row(True, 30.0, rate=1.0)] * 2)]  # more completions
    assert not reached_plateau(deeper, 0.02)  # a better rank (completions) is an improvement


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


def _baseline_search() -> list[Search]:
    return [Search("baseline", "zucchini", BASELINE_SPACE, FixedTrajectoryConfig(), ("zucchini",),
                   {"object": "zucchini"}, stream=1)]


def test_a_halving_search_drops_weak_candidates_and_keeps_the_default(tmp_path):
    cfg = TuningConfig(candidates=5, seeds=3, method="halving", eta=2)
    run = TuningRun(tmp_path, Backend(workers=1), RigConfig(time_limit=4.0))
    doc = tune("tuning baseline", _baseline_search(), cfg, run)["zucchini"]
    trials = {c.candidate: c.trials for c in doc.candidates}
    # rungs (1, 2, 3): 5 candidates on seed 1; the best 3 (with the default) on seed 2; 2 or 3 on seed 3.
    assert sorted(trials.values(), reverse=True)[:2] == [3, 3] and min(trials.values()) == 1
    assert trials[0] == 3 and doc.default.trials == 3
    assert doc.best.trials == 3 and doc.method == "halving"
    assert doc.trials == sum(trials.values()) < 5 * 3
    assert 0 < doc.sim_time_s <= doc.trials * 4.0 + 1e-9
    again = tune("tuning baseline", _baseline_search(), cfg, run)["zucchini"]  # cached
    assert again == doc
    assert doc.best_so_far == () and doc.plateau is None  # halving ranks on unequal seeds: no curve


def test_tpe_proposes_rounds_until_a_plateau_or_the_budget(tmp_path):
    """TPE with a budget of 12 and batches of 4: the default first, rounds of 4 candidates on every
    seed, deterministic (a second search in a fresh cache proposes the same), never worse than the
    default, the best so far a non-decreasing curve, and a stop on the plateau once allowed."""
    run = TuningRun(tmp_path / "a", Backend(workers=2), RigConfig(time_limit=3.0))
    cfg = TuningConfig(candidates=12, seeds=1, method="tpe", batch=4, min_candidates=8, plateau=0.02)
    doc = tune("tuning baseline", _baseline_search(), cfg, run)["zucchini"]
    n = len(doc.candidates)
    assert n in (8, 12) and doc.candidates[0].params == FixedTrajectoryConfig()
    assert all(c.trials == 1 for c in doc.candidates) and doc.trials == n
    assert doc.best.rank_key() >= doc.default.rank_key()
    assert len(doc.best_so_far) == n and doc.best_so_far[-1] == doc.best.mean_rate_mm_s
    assert doc.plateau == (n == 8 or reached_plateau(list(doc.candidates), 0.02))
    again = tune("tuning baseline", _baseline_search(), cfg,
                 TuningRun(tmp_path / "b", Backend(workers=1), RigConfig(time_limit=3.0)))["zucchini"]
    assert [c.values for c in again.candidates] == [c.values for c in doc.candidates]
