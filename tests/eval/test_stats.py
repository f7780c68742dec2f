"""Campaign statistics: paired bootstrap and Wilcoxon against closed forms, per-class summaries by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from cutlab.errors import InputError
from cutlab.eval.stats import paired_difference, summarise


def test_constant_difference_gives_a_point_interval():
    a = np.array([3.0, 5.5, 7.25, 4.0, 6.0])
    c = paired_difference(a, a - 1.25, labels=("mpc", "baseline"))
    assert c.n == 5
    assert c.mean_diff == pytest.approx(1.25)
    assert (c.ci_low, c.ci_high) == (c.mean_diff, c.mean_diff)
    assert c.better == "mpc" and c.ci_excludes_zero
    # Five tied positive differences: the exact (permutation) null puts 2 of 32 sign patterns at
    # least this extreme.
    assert c.wilcoxon_p == pytest.approx(2 / 32)


def test_wilcoxon_exact_small_samples():
    c = paired_difference([1.0, 2.0, 3.0, 4.0, 5.0], np.zeros(5))
    assert c.wilcoxon_statistic == 0.0
    assert c.wilcoxon_p == pytest.approx(2 / 32)  # all five signs positive, two-sided
    # d = 1, -2, 3, 4, 5, 6: the negative rank sum is 2; the subsets of {1..6} with sum <= 2 are
    # {}, {1}, {2}, so the two-sided exact p is 2 * 3 / 64.
    c = paired_difference([1.0, -2.0, 3.0, 4.0, 5.0, 6.0], np.zeros(6))
    assert c.wilcoxon_statistic == 2.0
    assert c.wilcoxon_p == pytest.approx(6 / 64)


def test_zero_differences_are_dropped_by_wilcoxon():
    # zero_method="wilcox": the zero pair is left out, leaving the n = 5 all-positive case.
    c = paired_difference([1.0, 2.0, 3.0, 4.0, 5.0, 7.0], [0.0, 0.0, 0.0, 0.0, 0.0, 7.0])
    assert c.n == 6
    assert c.wilcoxon_p == pytest.approx(2 / 32)


def test_degenerate_samples():
    same = paired_difference([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert same.mean_diff == 0.0 and (same.ci_low, same.ci_high) == (0.0, 0.0)
    assert math.isnan(same.wilcoxon_p) and math.isnan(same.wilcoxon_statistic)
    assert same.better is None and not same.ci_excludes_zero
    one = paired_difference([4.0], [1.5], labels=("x", "y"))
    assert (one.n, one.mean_diff, one.better) == (1, 2.5, "x")
    assert math.isnan(one.ci_low) and math.isnan(one.ci_high) and not one.ci_excludes_zero
    assert math.isnan(one.wilcoxon_p)
    none = paired_difference([], [])
    assert none.n == 0 and math.isnan(none.mean_diff) and none.better is None


def test_bootstrap_is_the_seeded_percentile_interval():
    d = np.random.default_rng(0).normal(1.0, 1.0, 15)
    c = paired_difference(d, np.zeros_like(d), n_boot=2000, confidence=0.9, seed=7)
    assert c == paired_difference(d, np.zeros_like(d), n_boot=2000, confidence=0.9, seed=7)
    means = d[np.random.default_rng(7).integers(0, d.size, size=(2000, d.size))].mean(axis=1)
    lo, hi = np.quantile(means, [0.05, 0.95])
    assert (c.ci_low, c.ci_high) == pytest.approx((lo, hi), abs=1e-12)
    assert c.ci_low < c.mean_diff < c.ci_high
    other = paired_difference(d, np.zeros_like(d), n_boot=2000, confidence=0.9, seed=8)
    assert (other.ci_low, other.ci_high) != (c.ci_low, c.ci_high)


def test_series_pair_by_seed_and_non_finite_pairs_are_left_out():
    a = pd.Series([10.0, 20.0, 30.0, np.nan], index=[1, 2, 3, 4])
    b = pd.Series([29.0, 18.0, 9.0, 1.0, 5.0], index=[3, 2, 1, 4, 5])
    c = paired_difference(a, b, labels=("x", "y"))
    assert c.n == 3 and c.mean_diff == pytest.approx((1.0 + 2.0 + 1.0) / 3)
    lower = paired_difference(a, b, labels=("x", "y"), higher_is_better=False)
    assert lower.better == "y"


@pytest.mark.parametrize("kwargs", [{"n_boot": 0}, {"confidence": 1.0}, {"confidence": 0.0}])
def test_bad_arguments(kwargs):
    with pytest.raises(InputError):
        paired_difference([1.0, 2.0], [0.0, 0.0], **kwargs)


def test_bad_samples():
    with pytest.raises(InputError, match="length"):
        paired_difference([1.0, 2.0], [0.0])
    with pytest.raises(InputError, match="unique"):
        paired_difference(pd.Series([1.0, 2.0], index=[1, 1]), pd.Series([1.0], index=[1]))


def _frame() -> pd.DataFrame:
    rows = [
        # object, controller, seed, completed, rate, cut time, peak, stops, critical, p50, p99, seen
        ("cake", "mpc", 1, True, 4.0, 10.0, 5.0, 0, 0.0, 20.0, 40.0, True),
        ("cake", "mpc", 2, True, 6.0, 8.0, 7.0, 0, 0.5, 30.0, 50.0, True),
        ("cake", "mpc", 3, False, 2.0, np.nan, 16.0, 1, 1.5, 25.0, 90.0, True),
        ("cake", "baseline", 1, True, 3.0, 12.0, 4.0, 0, 0.0, np.nan, np.nan, True),
        ("cake", "baseline", 2, True, 5.0, 9.0, 6.0, 0, 0.2, np.nan, np.nan, True),
        ("cake", "baseline", 3, True, 4.0, 11.0, 5.0, 0, 0.1, np.nan, np.nan, True),
        ("potato", "mpc", 1, False, 1.0, np.nan, 12.0, 0, 2.0, 22.0, 44.0, False),
        ("potato", "baseline", 1, False, 0.5, np.nan, 15.5, 2, 3.0, np.nan, np.nan, False),
    ]
    cols = ["object", "controller", "seed", "completed", "cutting_rate_mm_s", "cut_time_s", "peak_force_n",
            "protective_stops", "critical_time_s", "mpc_latency_p50_ms", "mpc_latency_p99_ms", "seen"]
    return pd.DataFrame(rows, columns=cols)


def test_summarise_by_hand():
    s = summarise(_frame())
    assert list(zip(s["object"], s["controller"], strict=True)) == [
        ("cake", "mpc"), ("cake", "baseline"), ("potato", "mpc"), ("potato", "baseline")]
    mpc = s.iloc[0]
    assert (mpc.trials, mpc.completions, mpc.protective_stops) == (3, 2, 1)
    assert mpc.rate_mean_mm_s == pytest.approx(4.0)
    assert mpc.rate_std_mm_s == pytest.approx(2.0)  # sample std of 4, 6, 2
    assert mpc.rate_mean_completed_mm_s == pytest.approx(5.0)
    assert mpc.cut_time_mean_s == pytest.approx(9.0)
    assert mpc.peak_force_max_n == 16.0
    assert mpc.critical_time_mean_s == pytest.approx(2.0 / 3)
    assert (mpc.latency_p50_ms, mpc.latency_p99_ms) == (25.0, 50.0)
    base = s.iloc[1]
    assert base.rate_mean_mm_s == pytest.approx(4.0) and base.rate_std_mm_s == pytest.approx(1.0)
    assert math.isnan(base.latency_p50_ms)
    potato = s.iloc[3]
    assert potato.completions == 0 and math.isnan(potato.rate_mean_completed_mm_s)
    assert math.isnan(potato.rate_std_mm_s) and potato.protective_stops == 2
    assert list(s["seen"]) == [True, True, False, False]


def test_summarise_optional_and_required_columns():
    df = _frame()[["object", "controller", "seed", "completed", "cutting_rate_mm_s"]]
    s = summarise(df)
    assert list(s["protective_stops"]) == [0, 0, 0, 0]
    assert s["peak_force_max_n"].isna().all() and "seen" not in s.columns
    with pytest.raises(InputError, match="cutting_rate_mm_s"):
        summarise(df.drop(columns=["cutting_rate_mm_s"]))


def test_nested_pairing_over_model_runs_matches_a_hand_computation():
    from scipy.stats import wilcoxon

    from cutlab.eval.stats import model_spread, nested_paired_difference

    seeds = [10, 11, 12, 13]
    a = pd.DataFrame([[5.0, 6.0, 7.0, 9.0], [4.0, 6.5, 8.0, 7.0], [6.0, 5.0, 7.5, np.nan]],
                     index=["r0", "r1", "r2"], columns=seeds)
    b = pd.Series([3.0, 4.0, 9.0, 5.0, 1.0], index=[10, 11, 12, 13, 14])  # seed 14: no MPC trial
    c = nested_paired_difference(a, b, labels=("mpc", "baseline"))
    # Seed 13 has a NaN in one run: it leaves (every run must have the seed).
    d = a[[10, 11, 12]].to_numpy() - b[[10, 11, 12]].to_numpy()
    assert c.n == 9 and c.mean_diff == pytest.approx(d.mean())
    assert c.wilcoxon_p == pytest.approx(wilcoxon(d.mean(axis=0)).pvalue)
    assert c.ci_low <= c.mean_diff <= c.ci_high and c.better == "mpc"
    const = nested_paired_difference(pd.DataFrame([[2.0, 2.0], [2.0, 2.0]], columns=[1, 2]),
                                     pd.Series([1.0, 1.0], index=[1, 2]))
    assert (const.ci_low, const.mean_diff, const.ci_high) == (1.0, 1.0, 1.0)
    one = nested_paired_difference(a.iloc[:1], b)  # one run: the plain paired comparison
    assert one.n == 4 and one.mean_diff == pytest.approx(np.mean([2.0, 2.0, -2.0, 4.0]))

    rates = {"r0": [2.0, 4.0], "r1": [6.0, 6.0]}
    rows = [{"object": "cake", "controller": "mpc", "run_id": r, "seed": s, "cutting_rate_mm_s": v}
            for r, vals in rates.items() for s, v in zip((1, 2), vals, strict=True)]
    rows.append({"object": "cake", "controller": "baseline", "run_id": None, "seed": 1,
                 "cutting_rate_mm_s": 9.0})
    spread = model_spread(pd.DataFrame(rows), "mpc").iloc[0]
    assert (spread.runs, spread.rate_min_mm_s, spread.rate_max_mm_s, spread.ratio) == (2, 3.0, 6.0, 2.0)
    assert spread.per_run == {"r0": 3.0, "r1": 6.0}
