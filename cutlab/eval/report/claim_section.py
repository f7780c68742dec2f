"""The report's claim section: the MPC against every control, the rate-vs-critical-time plot per class,
and how the tuning searches converged (best so far per candidate, parameters left at a bound)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cutlab.eval.claims import CLAIM_CONTROL_SHARE, CONTROLS, ClaimRow, claim_table
from cutlab.eval.report.context import Context, ReportCampaign
from cutlab.eval.report.document import Block, Figure, num
from cutlab.eval.report.figures import _new_figure, _png
from cutlab.eval.report.sections import label

#: Files of this section under ``figures/``.
CLAIM_FIGURES = ("rate-vs-critical.png", "tuning-plateau.png")


def _ci(c: Any) -> str:
    if c.n == 0:
        return "–"
    mark = " **✓**" if c.n >= 2 and c.ci_excludes_zero else ""
    return f"{num(c.mean_diff, '+.2f')} [{num(c.ci_low, '+.2f')}, {num(c.ci_high, '+.2f')}]{mark}"


def _rate(cell: Any) -> str:
    return (f"{num(cell.rate_mean)} ({cell.completed}/{cell.trials}; "
            f"{num(cell.critical_time_mean, '.1f')} s, {num(cell.peak_force_max, '.1f')} N)")


def claim_section(ctx: Context, campaign: ReportCampaign) -> tuple[list[Block], list[Figure]]:
    """The claim table, the controls' cells, the trade-off plot and the tuning's convergence."""
    controls = [c for c in CONTROLS if c in ctx.controllers and c != ctx.primary]
    rows = claim_table(ctx.results, ctx.objects, ctx.primary, controls)
    blocks: list[Block] = [("h2", "Claims: the MPC against its controls")]
    if not rows or not controls:
        blocks.append(("p", f"No class has trials of `{ctx.primary}` and a control ({', '.join(CONTROLS)}); "
                            "no claim can be made."))
        tblocks, tfigs = tuning_blocks(campaign)
        return blocks + tblocks, tfigs
    blocks.append(("p", f"Per class, `{ctx.primary}`'s cutting rate minus each control's (mm/s), paired by "
                        "seed (over model runs × seeds with several runs): mean [95% bootstrap CI]; ✓ where "
                        "the CI excludes zero. `mpc − mpc-cv` is what the learned model adds: the same MPC, "
                        "cost, sampling and tuning with a constant-velocity predictor. An MPC trial counts "
                        f"only when the MPC did at least {CLAIM_CONTROL_SHARE:.0%} of its cut (the column "
                        "`counted`); the others were cut by the start-up controller. Rates are shown beside "
                        "the time above the critical force and the peak force: faster by pressing longer "
                        "above it is a trade-off, not a win."))
    head = ["class", f"`{ctx.primary}` mm/s (k/n; critical s, peak N)", "counted",
            *(f"`{ctx.primary}` − `{c}`" for c in controls)]
    table = [[label(ctx, r.object), _rate(r.primary), f"{r.counted}/{r.trials}",
              *(_ci(r.differences[c]) if c in r.differences else "–" for c in controls)] for r in rows]
    blocks.append(("table", head, table))
    if "mpc-cv" in controls:
        adds = [r.object for r in rows if "mpc-cv" in r.differences and r.differences["mpc-cv"].n >= 2
                and r.differences["mpc-cv"].ci_excludes_zero and r.differences["mpc-cv"].mean_diff > 0]
        worse = [r.object for r in rows if "mpc-cv" in r.differences and r.differences["mpc-cv"].n >= 2
                 and r.differences["mpc-cv"].ci_excludes_zero and r.differences["mpc-cv"].mean_diff < 0]
        blocks.append(("p", "The learned model adds a rate whose CI excludes zero on: "
                            + (", ".join(f"**{o}**" for o in adds) or "no class") + "; it costs rate on: "
                            + (", ".join(f"**{o}**" for o in worse) or "no class") + "."))
    blocks += [("h3", "The controls"),
               ("table", ["class", *(f"`{c}`" for c in controls)],
                [[label(ctx, r.object), *(_rate(r.controls[c]) if c in r.controls else "–" for c in controls)]
                 for r in rows])]
    fig = Figure("figures/rate-vs-critical.png", _tradeoff_png(ctx, rows, [ctx.primary, *controls]),
                 "Cutting rate against time above the critical force, per class (diamonds: means)")
    blocks.append(("fig", fig))
    tblocks, tfigs = tuning_blocks(campaign)
    return blocks + tblocks, [fig, *tfigs]


def _tradeoff_png(ctx: Context, rows: list[ClaimRow], controllers: list[str]) -> bytes:
    """Per class a panel: every trial as (time above the critical force, rate), one colour per
    controller, the controller's mean as a large marker."""
    n = len(rows)
    cols = min(5, n)
    nrows = math.ceil(n / cols)
    fig = _new_figure(3.0 * cols, 2.6 * nrows + 0.4)
    axes = fig.subplots(nrows, cols, squeeze=False)
    for ax, r in zip(axes.ravel(), rows, strict=False):
        here = ctx.results[ctx.results["object"] == r.object]
        for c in controllers:
            pts = here[here["controller"] == c]
            if not len(pts):
                continue
            x, y = pts["critical_time_s"].to_numpy(float), pts["cutting_rate_mm_s"].to_numpy(float)
            color = ctx.colors.get(c, "gray")
            ax.plot(x, y, "o", ms=3, alpha=0.5, color=color)
            ax.plot([np.nanmean(x)], [np.nanmean(y)], "D", ms=7, color=color, markeredgecolor="black",
                    label=c)
        ax.set_title(label(ctx, r.object), fontsize=8)
        ax.set_xlabel(f"s above {ctx.critical_force:g} N", fontsize=7)
        ax.set_ylabel("mm/s", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=7)
    return _png(fig)


def _searches(campaign: ReportCampaign) -> list[tuple[str, dict[str, Any]]]:
    """Every tuning search of the campaign's document (group, its summary as JSON data)."""
    tuning = campaign.tuning if isinstance(campaign.tuning, dict) else {}
    out = []
    for kind, per_key in tuning.items():
        if isinstance(per_key, dict):
            out += [(f"{kind}: {key}", s) for key, s in per_key.items() if isinstance(s, dict)]
    return out


def tuning_blocks(campaign: ReportCampaign) -> tuple[list[Block], list[Figure]]:
    """How each search converged: candidates, whether the best reached a plateau, the parameters
    left within 5 % of a bound, and the best so far against the candidates spent."""
    searches = [(g, s) for g, s in _searches(campaign) if s.get("candidates")]
    if not searches:
        return [], []
    rows = []
    for g, s in searches:
        plateau = s.get("plateau")
        rows.append([g, s.get("method", "–"), s.get("candidates", "–"),
                     {True: "yes", False: "**no**", None: "–"}[plateau],
                     ", ".join(f"`{b}`" for b in s.get("at_bounds") or ()) or "none"])
    flagged = [g for g, s in searches if s.get("at_bounds")]
    protocol_tuning = campaign.protocol.get("tuning")
    held = protocol_tuning.get("hold") if isinstance(protocol_tuning, dict) else None
    blocks: list[Block] = [
        ("h3", "Tuning: convergence and bounds"),
        ("p", "A search has reached a plateau when its best improved its mean rate on the tuning seeds by "
              "less than the protocol's share over the last quarter of its candidates (`no`: the budget "
              "ran out first). A parameter within 5 % of a bound of its range is flagged: the search "
              "wanted to go further than its box. "
              + (f"Flagged: {', '.join(flagged)}." if flagged else "No parameter ended at a bound.")
              + (f" Held out of every search (the value the campaign's configuration gives): "
                 f"{', '.join(f'`{k}`' for k in held)}." if held else "")),
        ("table", ["search", "method", "candidates", "plateau", "at a bound"], rows)]
    curves = [(g, s["best_so_far"]) for g, s in searches if s.get("best_so_far")]
    if not curves:
        return blocks, []
    fig = _new_figure(7.5, 4.0)
    ax = fig.add_subplot()
    for g, ys in curves:
        ax.plot(np.arange(1, len(ys) + 1), ys, marker=".", ms=3, lw=1, label=g)
    ax.set_xlabel("candidates evaluated (each on every tuning seed)")
    ax.set_ylabel("best mean rate so far (mm/s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    figure = Figure("figures/tuning-plateau.png", _png(fig), "Best so far against the tuning budget")
    return [*blocks, ("fig", figure)], [figure]
