"""The sections of the report drawn from the results table: header, cutting rates, seen/unseen."""

from __future__ import annotations

import math
from typing import Any

from cutlab.config import flatten
from cutlab.eval.report.context import Context, ReportCampaign
from cutlab.eval.report.document import Block, Figure, compact, num, p_value, short
from cutlab.eval.report.figures import rate_chart
from cutlab.eval.stats import (
    NEITHER_COMPLETED,
    PairedComparison,
    controller_comparisons,
    faster_among_completed,
    model_runs,
    model_spread,
)

#: Protocol keys the header's list already shows.
_LISTED = ("runs", "objects", "seeds", "controllers")
#: Tuning outcomes shown above the parameters, with their labels.
_TUNING_ROWS = (("candidate", "chosen candidate"), ("candidates", "candidates"), ("method", "search"),
                ("mean_rate_mm_s", "rate on tuning seeds (mm/s)"),
                ("default_mean_rate_mm_s", "default's rate (mm/s)"), ("completed", "completed"),
                ("trials", "tuning trials"))


def _value(v: Any) -> str:
    if isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v):
        return f"`{v[:12]}`"  # a sha256: its prefix names it
    if isinstance(v, list | tuple):
        return short(", ".join(_value(x).strip("`") for x in v), 200) or "–"
    if isinstance(v, float):
        return num(v, ".4g")
    return "–" if v is None else str(v).lower() if isinstance(v, bool) else str(v)


def header(ctx: Context, campaign: ReportCampaign) -> list[Block]:
    runs = campaign.runs
    seeds = campaign.seeds if campaign.seeds is not None else sorted(ctx.results["seed"].unique().tolist())
    items = [("Runs: " if len(runs) > 1 else "Run: ")
             + (", ".join(f"`{r}`" for r in runs) if runs else "`unknown`"),
             "Objects: " + ", ".join(f"`{o}`" for o in ctx.objects),
             "Seeds: " + short(compact(list(seeds))),
             "Controllers: " + ", ".join(f"`{c}`" for c in ctx.controllers)
             + f" (primary `{ctx.primary}`, baseline `{ctx.baseline}`)",
             f"Trials: {len(ctx.results)}"]
    if campaign.versions:
        items.append("Versions: " + ", ".join(f"{k} {v}" for k, v in campaign.versions.items()))
    blocks: list[Block] = [("ul", items)]
    proto = dict(campaign.protocol)
    if proto:
        blocks += [("h3", "Protocol"), ("table", ["part", "settings"], _protocol_rows(proto))]
    blocks.append(("h3", "Tuned parameters"))
    tuning = campaign.tuning
    if isinstance(tuning, dict) and tuning:
        given = proto.get("mpc")
        for group, per_key in tuning.items():
            blocks += _tuning_table(str(group), per_key, given if group == "mpc" else None)
    elif tuning:
        blocks.append(("p", short(compact(tuning))))
    else:
        blocks.append(("p", "None recorded."))
    return blocks


def _protocol_rows(proto: dict[str, Any]) -> list[list[str]]:
    """The protocol as one row per part (``tuning``, ``mpc``, ``rig``, ``rig.robot``, ...; loose
    settings under ``campaign``), every setting of it in the row: nothing is cut off."""
    parts: dict[str, list[str]] = {}
    for key, value in flatten({k: v for k, v in proto.items() if k not in _LISTED}).items():
        head, _, name = key.rpartition(".")
        part = head.split(".")[0] if head.startswith("mpc") else head  # mpc.weights.* within mpc
        if part == "mpc" and head != "mpc":
            name = key[len("mpc."):]
        parts.setdefault(part or "campaign", []).append(f"`{name}` {_value(value)}")
    return [[f"`{part}`", ", ".join(items)] for part, items in parts.items()]


def _tuning_table(group: str, per_key: Any, given: Any = None) -> list[Block]:
    """One tuning group (``baseline``: per class; ``mpc``: per variant) as a table: a column per
    class or variant, a row per outcome and per parameter; with ``given`` (the MPC table the
    tuning started from, in the protocol) only the parameters whose tuned value differs from it."""
    if not (isinstance(per_key, dict) and per_key and all(
            isinstance(v, dict) and isinstance(v.get("params"), dict) for v in per_key.values())):
        return [("p", f"`{group}`: " + (short(compact(per_key)) if per_key else "not tuned"))]
    keys = list(per_key)
    params = {k: flatten(v["params"]) for k, v in per_key.items()}
    names = list(dict.fromkeys(n for p in params.values() for n in p))
    note = ""
    if isinstance(given, dict):
        start = flatten(given)
        # The variant's optimizer is its own, not a tuned value: it stays out of the comparison.
        names = [n for n in names if n.partition(".")[0] != "optimizer"
                 and any(params[k].get(n) != start.get(n) for k in keys)]
        note = (" (parameters that differ from the protocol's `mpc` table; the others are as there)"
                if names else " (every parameter as in the protocol's `mpc` table)")
    rows = [[label, *(_value(per_key[k].get(field)) for k in keys)]
            for field, label in _TUNING_ROWS if any(field in per_key[k] for k in keys)]
    rows += [[f"`{n}`", *(_value(params[k].get(n)) for k in keys)] for n in names]
    return [("p", f"`{group}`, tuned per {'class' if group == 'baseline' else 'variant'}{note}:"),
            ("table", ["", *(f"`{k}`" for k in keys)], rows)]


def label(ctx: Context, obj: str) -> str:
    return f"{obj} (unseen)" if ctx.seen is not None and not ctx.seen.get(obj, True) else obj


def paired_comparisons(ctx: Context) -> dict[str, PairedComparison]:
    """Primary vs baseline cutting rate per class (:func:`~cutlab.eval.stats.controller_comparisons`)."""
    return controller_comparisons(ctx.results, ctx.objects, ctx.primary, ctx.baseline)


def model_runs_section(ctx: Context) -> list[Block]:
    """With several model runs of the primary: its rate per run and class, and their spread."""
    runs = model_runs(ctx.results, ctx.primary)
    if len(runs) < 2:
        return []
    spread = model_spread(ctx.results, ctx.primary)
    rows = []
    for r in spread.itertuples():
        rows.append([label(ctx, r.object), *[num(r.per_run.get(str(run), math.nan)) for run in runs],
                     num(r.rate_min_mm_s), num(r.rate_max_mm_s), num(r.ratio)])
    return [("h3", f"`{ctx.primary}` per model run"),
            ("p", f"{len(runs)} model runs; mean cutting rate (mm/s) over the seeds per run, and the "
                  "spread between runs (highest / lowest mean). The paired comparison above pools runs "
                  "x seeds: its interval resamples both (a two-level bootstrap), its Wilcoxon test the "
                  "per-seed mean differences."),
            ("table", ["class", *[f"`{run}`" for run in runs], "lowest", "highest", "highest / lowest"],
             rows)]


def faster_of(ctx: Context, obj: str, c: PairedComparison) -> str | None:
    """Who was faster on ``obj`` (:func:`cutlab.eval.stats.faster_among_completed`)."""
    return faster_among_completed(ctx.results, obj, ctx.primary, ctx.baseline, c)


def rate_section(ctx: Context, comparisons: dict[str, PairedComparison]) -> tuple[list[Block], Figure]:
    by_key = {(r.object, r.controller): r for r in ctx.summary.itertuples()}
    rows = []
    for obj in ctx.objects:
        cells = [label(ctx, obj)]
        for ctrl in ctx.controllers:
            r = by_key.get((obj, ctrl))
            if r is None:
                cells.append("–")
                continue
            spread = f" ± {num(r.rate_std_mm_s)}" if math.isfinite(r.rate_std_mm_s) else ""
            cells.append(f"{num(r.rate_mean_mm_s)}{spread} ({r.completions}/{r.trials})")
        rows.append(cells)
    unseen = {o for o in ctx.objects if ctx.seen is not None and not ctx.seen.get(o, True)}
    fig = Figure("figures/cutting-rate.png",
                  rate_chart(ctx.summary, ctx.objects, ctx.controllers, ctx.colors, ctx.results, unseen),
                  "Cutting rate per object class and controller (error bars: std over trials; dots: "
                  "trials; k/n: completed trials; hatched: some trials incomplete"
                  + ("; starred: unseen class" if unseen else "") + ").")
    blocks: list[Block] = [
        ("h2", "Cutting rate"),
        ("p", "Cutting rate: the height cut through over the time from first contact to cut-through; a "
              "trial that does not cut through counts with the depth reached over its time in contact. "
              "Cells: mean ± std over trials (mm/s), completed/total trials."),
        ("table", ["class", *ctx.controllers], rows),
        ("fig", fig),
        ("h3", f"Paired comparison: `{ctx.primary}` vs `{ctx.baseline}`"),
    ]
    if not comparisons:
        blocks.append(("p", f"No class has trials of both `{ctx.primary}` and `{ctx.baseline}`; "
                            "nothing to compare."))
        return blocks, fig
    blocks.append(("p", f"Differences `{ctx.primary}` − `{ctx.baseline}` of the cutting rate (mm/s), "
                        "paired by seed: mean, 95% percentile bootstrap interval of the mean, two-sided "
                        "Wilcoxon signed-rank p (exact for small samples; – for fewer than two pairs or "
                        "no non-zero difference). With n pairs the smallest two-sided p is 2/2^n "
                        "(0.25 for 3 seeds, 0.0625 for 5)."))
    runs = len(model_runs(ctx.results, ctx.primary))

    def over(n: int) -> str:
        """What the n pairs are: seeds, or runs x seeds with several model runs."""
        if runs < 2:
            return f"{n} seed{'s' if n != 1 else ''}"
        return f"{n} pairs ({runs} model runs x {n // runs} seeds)"

    table, statements = [], []
    for obj, c in comparisons.items():
        clear = "–" if c.n < 2 else ("yes" if c.ci_excludes_zero else "no")
        faster = faster_of(ctx, obj, c)
        table.append([label(ctx, obj), c.n, num(c.mean_diff, "+.2f"),
                      f"[{num(c.ci_low, '+.2f')}, {num(c.ci_high, '+.2f')}]", p_value(c.wilcoxon_p),
                      faster or "tie", clear])
        if faster == NEITHER_COMPLETED:
            statements.append(f"**{obj}**: neither `{ctx.primary}` nor `{ctx.baseline}` cut through a trial "
                              f"(difference of depth over contact time: {num(c.mean_diff, '+.2f')} mm/s).")
            continue
        if faster != c.better:
            statements.append(f"**{obj}**: only `{faster}` cut through a trial.")
            continue
        if c.better is None:
            statements.append(f"**{obj}**: no difference in mean cutting rate over {over(c.n)}.")
            continue
        other = ctx.baseline if c.better == ctx.primary else ctx.primary
        head = f"**{obj}**: `{c.better}` cut faster than `{other}` by {abs(c.mean_diff):.2f} mm/s"
        if c.n < 2:
            statements.append(f"{head} on the one paired seed (no interval or test from one pair).")
            continue
        verdict = ("the interval excludes zero" if c.ci_excludes_zero else
                   "the interval includes zero, so the difference is not clear at this sample size")
        statements.append(f"{head} on average over {over(c.n)} (95% CI [{num(c.ci_low, '+.2f')}, "
                          f"{num(c.ci_high, '+.2f')}]; {verdict}; Wilcoxon p = {p_value(c.wilcoxon_p)}).")
    blocks += [("table", ["class", "pairs", "mean diff (mm/s)", "95% CI", "Wilcoxon p", "faster",
                          "CI excludes 0"], table),
               ("ul", statements)]
    return blocks, fig


def details(ctx: Context) -> list[Block]:
    rows = [[label(ctx, r.object), r.controller, r.trials, r.completions, num(r.rate_mean_completed_mm_s),
             num(r.cut_time_mean_s), num(r.depth_fraction_mean), f"{num(r.time_to_90_median_s)} "
             f"({r.reached_90}/{r.trials})", num(r.reference_force_p95_n, ".1f"),
             num(r.peak_force_max_n, ".1f"), r.protective_stops, num(r.critical_time_mean_s),
             num(r.latency_p50_ms, ".1f"), num(r.latency_p99_ms, ".1f")]
            for r in ctx.summary.itertuples()]
    return [("h3", "Per class and controller"),
            ("table", ["class", "controller", "trials", "completed", "rate, completed only (mm/s)",
                       "cut time (s)", "depth fraction", "time to 90 % (s)", "p95 |F_r| (N)",
                       "peak |F_s| (N)", "protective stops", "critical time (s)", "MPC latency p50 (ms)",
                       "p99 (ms)"], rows),
            ("p", "Rate over completed trials only; cut time: mean over completed trials; depth fraction: "
                  "mean share of the height cut (1 for a completion); time to 90 %: median time from "
                  "first contact to 90 % of the height over the trials that got there (how many did); "
                  "p95 |F_r|: median over trials of the 95th percentile of the reference force each "
                  "controller commanded from first contact on (the force it actually asked for); peak "
                  "force: maximum over trials; critical time: mean time with |F_s| above "
                  f"{ctx.critical_force:g} N; latencies: medians over trials of each trial's percentile.")]


def seen_section(ctx: Context) -> list[Block]:
    blocks: list[Block] = [("h2", "Seen and unseen classes")]
    if ctx.seen is None:
        return [*blocks, ("p", "The results have no `seen` column: the split is unknown.")]
    seen = [o for o in ctx.objects if ctx.seen.get(o, True)]
    unseen = [o for o in ctx.objects if not ctx.seen.get(o, True)]
    blocks.append(("p", "Seen (in the run's training data): " + (", ".join(seen) or "none")
                   + ". Unseen: " + (", ".join(unseen) or "none")
                   + ". Cells: mean over classes of the per-class mean cutting rate (mm/s), "
                     "each class weighted equally; trials in brackets."))
    means = ctx.summary.set_index(["object", "controller"])
    rows = []
    for ctrl in ctx.controllers:
        cells: list[Any] = [ctrl]
        for group in (seen, unseen):
            keys = [(o, ctrl) for o in group if (o, ctrl) in means.index]
            if not keys:
                cells.append("–")
                continue
            sub = means.loc[keys]
            cells.append(f"{num(sub['rate_mean_mm_s'].mean())} ({int(sub['trials'].sum())})")
        rows.append(cells)
    blocks.append(("table", ["controller", "seen classes", "unseen classes"], rows))
    return blocks
