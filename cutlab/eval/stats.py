"""Statistics of an evaluation campaign: paired controller comparisons and per-class summaries.

Every controller runs the same seeds of an object class, so two controllers are compared on the
per-seed differences ``d = a - b``: a percentile bootstrap of the mean of ``d`` and the Wilcoxon
signed-rank test (both are valid for the handful of trials per class that a campaign has).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from cutlab.errors import InputError

#: Columns of ``results.parquet`` that :func:`summarise` needs.
REQUIRED_COLUMNS = ("object", "controller", "seed", "completed", "cutting_rate_mm_s")
#: Columns it summarises when present, with the value a missing column stands for.
OPTIONAL_COLUMNS = {
    "cut_time_s": math.nan, "peak_force_n": math.nan, "protective_stops": 0, "critical_time_s": math.nan,
    "mpc_latency_p50_ms": math.nan, "mpc_latency_p99_ms": math.nan, "depth_fraction": math.nan,
    "time_to_90_s": math.nan, "reference_force_p95_n": math.nan,
}


@dataclass(frozen=True)
class PairedComparison:
    """Paired comparison of two samples ``a`` and ``b`` (same units as the samples).

    Attributes:
        n: number of pairs (seeds present, and finite, in both).
        mean_diff: mean of ``d = a - b``; NaN when ``n == 0``.
        ci_low, ci_high: percentile bootstrap confidence interval of that mean; NaN when
            ``n < 2`` (one pair has no spread to resample).
        wilcoxon_statistic: the signed-rank statistic (scipy's: the smaller rank sum for a
            two-sided test); NaN when ``n < 2`` or every difference is zero.
        wilcoxon_p: its two-sided p-value (exact where scipy allows); NaN as the statistic.
        better: label of the sample with the larger mean (the smaller when lower is better);
            None when ``n == 0`` or the means are equal.
    """

    n: int
    mean_diff: float
    ci_low: float
    ci_high: float
    wilcoxon_statistic: float
    wilcoxon_p: float
    better: str | None

    @property
    def ci_excludes_zero(self) -> bool:
        """Whether the confidence interval lies strictly on one side of zero."""
        return bool(self.ci_low > 0.0 or self.ci_high < 0.0)


def _paired(a: Any, b: Any) -> np.ndarray:
    """``a - b`` over the pairs where both are finite. Two pandas Series are paired by index
    (the seed); anything else by position."""
    if isinstance(a, pd.Series) and isinstance(b, pd.Series):
        if not (a.index.is_unique and b.index.is_unique):
            raise InputError("paired_difference: the seeds (Series index) must be unique")
        a, b = a.align(b, join="inner")
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise InputError(f"paired_difference: samples differ in length ({x.size} vs {y.size})")
    d = x - y
    return d[np.isfinite(d)]


def _wilcoxon(d: np.ndarray) -> tuple[float, float]:
    """Signed-rank statistic and two-sided p of ``d``; NaN for fewer than two or all-zero."""
    if d.size < 2 or not np.any(d != 0.0):
        return math.nan, math.nan
    from scipy.stats import wilcoxon

    # "auto": exact distribution for n <= 50 without ties or zeros, an exhaustive permutation
    # test for n <= 13 with them, the normal approximation beyond.
    res = wilcoxon(d, zero_method="wilcox", alternative="two-sided", method="auto")
    return float(res.statistic), float(res.pvalue)


def paired_difference(a: Any, b: Any, *, n_boot: int = 10000, confidence: float = 0.95, seed: int = 0,
                      labels: Sequence[str] = ("a", "b"), higher_is_better: bool = True
                      ) -> PairedComparison:
    """Compare ``a`` with ``b`` on their paired differences ``d = a - b``.

    Args:
        a, b: the two samples: pandas Series indexed by seed (paired by index, seeds missing from
            either are left out) or equal-length arrays paired by position. Pairs with a
            non-finite value are left out.
        n_boot: bootstrap resamples of the ``n`` differences.
        confidence: level of the percentile interval, in (0, 1).
        seed: seed of the bootstrap's generator (the same inputs give the same interval).
        labels: names of ``a`` and ``b`` for :attr:`PairedComparison.better`.
        higher_is_better: whether the larger mean is the better one (a cutting rate) or the
            smaller (a time).

    Raises:
        InputError: unequal lengths, repeated seeds, or ``n_boot``/``confidence`` out of range.
    """
    if n_boot < 1:
        raise InputError(f"paired_difference: n_boot must be >= 1, got {n_boot}")
    if not 0.0 < confidence < 1.0:
        raise InputError(f"paired_difference: confidence must be in (0, 1), got {confidence}")
    d = _paired(a, b)
    n = int(d.size)
    if n == 0:
        return PairedComparison(0, math.nan, math.nan, math.nan, math.nan, math.nan, None)
    mean = float(d.mean())
    if n == 1:
        return PairedComparison(1, mean, math.nan, math.nan, math.nan, math.nan,
                                _better(mean, labels, higher_is_better))
    # Resample the centred differences so that a constant difference gives exactly [mean, mean]
    # (no rounding of n_boot re-summed copies); the percentiles shift by the mean unchanged.
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(n_boot, n))
    boot = (d - mean)[idx].mean(axis=1)
    alpha = 1.0 - confidence
    lo, hi = np.quantile(boot, [alpha / 2.0, 1.0 - alpha / 2.0])
    stat, p = _wilcoxon(d)
    return PairedComparison(n, mean, mean + float(lo), mean + float(hi), stat, p,
                            _better(mean, labels, higher_is_better))


def _better(mean: float, labels: Sequence[str], higher_is_better: bool) -> str | None:
    if mean == 0.0:
        return None
    return labels[0] if (mean > 0.0) == higher_is_better else labels[1]


def nested_paired_difference(a: pd.DataFrame, b: pd.Series, *, n_boot: int = 10000,
                             confidence: float = 0.95, seed: int = 0, labels: Sequence[str] = ("a", "b"),
                             higher_is_better: bool = True, cells: bool = False) -> PairedComparison:
    """``a`` over several models against ``b``, paired by trial seed: the differences
    ``d[r, s] = a[r, s] - b[s]`` over model runs ``r`` (rows of ``a``) and the seeds ``s``
    (columns of ``a``, the index of ``b``) that every run and ``b`` have, all finite; with ``cells``,
    every finite ``d[r, s]`` instead (a cell left NaN, e.g. a trial left out of a claim, is left out
    alone; a seed or run with no finite cell is dropped).

    The mean is that of every ``d``; the interval a two-level percentile bootstrap (resample the
    runs, then, independently, the seeds: both are samples, of trainings and of object instances);
    the Wilcoxon test is over the per-seed mean differences (the seeds are the independent pairs).
    With one run this is :func:`paired_difference` of that run's row.
    """
    if n_boot < 1:
        raise InputError(f"nested_paired_difference: n_boot must be >= 1, got {n_boot}")
    if not 0.0 < confidence < 1.0:
        raise InputError(f"nested_paired_difference: confidence must be in (0, 1), got {confidence}")
    seeds = [s for s in a.columns if s in b.index]
    d = a[seeds].to_numpy(dtype=np.float64) - b[seeds].to_numpy(dtype=np.float64)[None, :]
    d[~np.isfinite(d)] = np.nan
    d = d[:, ~np.all(np.isnan(d), axis=0)] if cells else d[:, ~np.any(np.isnan(d), axis=0)]
    d = d[~np.all(np.isnan(d), axis=1)]
    runs, n = d.shape
    if d.size == 0:
        return PairedComparison(0, math.nan, math.nan, math.nan, math.nan, math.nan, None)
    if runs == 1:
        row = d[0][np.isfinite(d[0])]
        return paired_difference(row, np.zeros(row.size), n_boot=n_boot, confidence=confidence, seed=seed,
                                 labels=labels, higher_is_better=higher_is_better)
    mean = float(np.nanmean(d))
    pairs = int(np.isfinite(d).sum())
    if n == 1:
        return PairedComparison(pairs, mean, math.nan, math.nan, math.nan, math.nan,
                                _better(mean, labels, higher_is_better))
    rng = np.random.default_rng(seed)
    ri = rng.integers(0, runs, size=(n_boot, runs))
    si = rng.integers(0, n, size=(n_boot, n))
    cells = (d - mean)[ri[:, :, None], si[:, None, :]]
    with warnings.catch_warnings():  # a resample of only left-out cells has no mean (NaN, skipped)
        warnings.simplefilter("ignore", RuntimeWarning)
        boot = np.nanmean(cells, axis=(1, 2)) if np.isnan(d).any() else cells.mean(axis=(1, 2))
    alpha = 1.0 - confidence
    lo, hi = np.nanquantile(boot, [alpha / 2.0, 1.0 - alpha / 2.0])
    stat, p = _wilcoxon(np.nanmean(d, axis=0))
    return PairedComparison(pairs, mean, mean + float(lo), mean + float(hi), stat, p,
                            _better(mean, labels, higher_is_better))


def model_runs(results: pd.DataFrame, controller: str) -> list[Any]:
    """The model runs (``run_id``) of a controller's trials, in order; ``[None]`` when the results
    have no runs (the baseline, or results without the column)."""
    if "run_id" not in results.columns:
        return [None]
    return list(dict.fromkeys(results.loc[results["controller"] == controller, "run_id"].tolist())) or [None]


def controller_comparisons(results: pd.DataFrame, objects: Sequence[str], primary: str, baseline: str
                           ) -> dict[str, PairedComparison]:
    """Per class of ``objects`` with trials of both: ``primary``'s cutting rate (mm/s) against
    ``baseline``'s, paired by seed; with several model runs of ``primary``, over runs x seeds
    (:func:`nested_paired_difference`). ``PairedComparison.better`` names the faster controller."""
    out = {}
    nested = len(model_runs(results, primary)) > 1
    labels = (primary, baseline)
    for obj in objects:
        here = results[results["object"] == obj]
        mine = here[here["controller"] == primary]
        b = here[here["controller"] == baseline].set_index("seed")["cutting_rate_mm_s"]
        if not (len(mine) and len(b)):
            continue
        if nested:
            a = mine.pivot(index="run_id", columns="seed", values="cutting_rate_mm_s")
            out[obj] = nested_paired_difference(a, b, labels=labels)
        else:
            out[obj] = paired_difference(mine.set_index("seed")["cutting_rate_mm_s"], b, labels=labels)
    return out


def model_spread(results: pd.DataFrame, controller: str) -> pd.DataFrame:
    """Per class, how much ``controller``'s mean rate differs between its model runs (the
    ``run_id`` column): one row per object with ``runs``, the lowest and highest per-run mean rate
    (mm/s), their ratio (highest / lowest; inf when the lowest is 0) and the per-run means."""
    here = results[results["controller"] == controller]
    rows = []
    for obj, g in here.groupby("object", sort=False):
        means = g.groupby("run_id", sort=False)["cutting_rate_mm_s"].mean()
        lo, hi = float(means.min()), float(means.max())
        rows.append({"object": obj, "runs": int(means.size), "rate_min_mm_s": lo, "rate_max_mm_s": hi,
                     "ratio": hi / lo if lo > 0 else math.inf,
                     "per_run": {str(k): float(v) for k, v in means.items()}})
    return pd.DataFrame(rows, columns=["object", "runs", "rate_min_mm_s", "rate_max_mm_s", "ratio",
                                       "per_run"])


def summarise(results: pd.DataFrame) -> pd.DataFrame:
    """One row per (object, controller) of a campaign's results (``results.parquet`` rows).

    Columns: ``object``, ``controller``, ``trials``, ``completions``, ``rate_mean_mm_s`` and
    ``rate_std_mm_s`` (over all trials, incomplete ones with their depth-over-contact-time rate;
    sample std, NaN for one trial), ``rate_mean_completed_mm_s`` (over completed trials only;
    NaN if none), ``cut_time_mean_s`` (completed trials), ``peak_force_max_n``,
    ``protective_stops`` (sum), ``critical_time_mean_s``, ``latency_p50_ms`` and
    ``latency_p99_ms`` (medians over trials of each trial's MPC latency percentiles; NaN for the
    baseline), ``depth_fraction_mean`` (the fraction of the height cut, 1 for a completion),
    ``time_to_90_median_s`` (over the trials that reached 90 % of the height; NaN if none),
    ``reached_90`` (how many did), ``reference_force_p95_n`` (median over trials of each trial's
    p95 commanded |F_r|, N) and ``seen`` (whether the run's training data held the class, when known).
    Rows keep the order in which objects and controllers first appear.

    An optional column that is missing counts as NaN (zero protective stops).

    Raises:
        InputError: a column of :data:`REQUIRED_COLUMNS` is missing.
    """
    missing = [c for c in REQUIRED_COLUMNS if c not in results.columns]
    if missing:
        raise InputError(f"results: missing columns {missing}")
    df = results.copy()
    for column, default in OPTIONAL_COLUMNS.items():
        if column not in df.columns:
            df[column] = default
    df["protective_stops"] = df["protective_stops"].fillna(0)
    df["time_to_90_s"] = df["time_to_90_s"].astype(float)  # None (never reached) -> NaN
    df["completed"] = df["completed"].astype(bool)
    df["_rate_completed"] = df["cutting_rate_mm_s"].where(df["completed"])
    grouped = df.groupby(["object", "controller"], sort=False)
    out = grouped.agg(
        trials=("seed", "size"),
        completions=("completed", "sum"),
        rate_mean_mm_s=("cutting_rate_mm_s", "mean"),
        rate_std_mm_s=("cutting_rate_mm_s", "std"),
        rate_mean_completed_mm_s=("_rate_completed", "mean"),
        cut_time_mean_s=("cut_time_s", "mean"),
        peak_force_max_n=("peak_force_n", "max"),
        protective_stops=("protective_stops", "sum"),
        critical_time_mean_s=("critical_time_s", "mean"),
        latency_p50_ms=("mpc_latency_p50_ms", "median"),
        latency_p99_ms=("mpc_latency_p99_ms", "median"),
        depth_fraction_mean=("depth_fraction", "mean"),
        time_to_90_median_s=("time_to_90_s", "median"),
        reached_90=("time_to_90_s", "count"),
        reference_force_p95_n=("reference_force_p95_n", "median"),
    ).reset_index()
    out["completions"] = out["completions"].astype(int)
    out["protective_stops"] = out["protective_stops"].astype(int)
    if "seen" in df.columns:
        out["seen"] = grouped["seen"].agg(lambda s: bool(s.astype(bool).any())).to_numpy()
    return out


#: :func:`faster_among_completed`'s answer when neither controller cut through a trial of a class.
NEITHER_COMPLETED = "neither completed"


def faster_among_completed(results: pd.DataFrame, obj: str, primary: str, baseline: str,
                           comparison: PairedComparison) -> str | None:
    """Who was faster on ``obj``, among the two controllers that cut through: the one of them that
    completed a trial if only one did, else ``comparison``'s (the higher paired mean rate; None: a
    tie); :data:`NEITHER_COMPLETED` when neither cut through any trial (a rate of depth over
    contact time is then no cutting rate to rank by). The report, ``eval`` and ``campaigns show``
    all answer through this one rule."""
    here = results[results["object"] == obj]
    done = [bool(here.loc[here["controller"] == k, "completed"].astype(bool).any())
            for k in (primary, baseline)]
    if not any(done):
        return NEITHER_COMPLETED
    if not all(done):
        return primary if done[0] else baseline
    return comparison.better
