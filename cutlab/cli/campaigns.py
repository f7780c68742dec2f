"""``cutlab campaigns list|show|compare``: the evaluation campaigns under ``reports/``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any

import typer

from cutlab.cli._state import emit, fail, state
from cutlab.errors import CutlabError
from cutlab.paths import Home

if TYPE_CHECKING:
    from cutlab.eval.stored import RateCell

app = typer.Typer(no_args_is_help=True)


def _rate(cell: RateCell | None) -> str:
    if cell is None:
        return "-"
    std = f" ± {cell.rate_std:.3f}" if cell.rate_std is not None else " (1 trial)"
    return f"{cell.rate_mean:.3f}{std} [{cell.completed}/{cell.trials}]"


@app.command("list")
def campaigns_list(ctx: typer.Context) -> None:
    """Evaluation campaigns: id, trials done of planned, objects, controllers, runs, last update."""
    from cutlab.eval.stored import list_campaigns

    try:
        infos = list_campaigns(Home(state(ctx).home))
    except CutlabError as exc:
        fail(ctx, exc)
    lines = [f"{'campaign':<28} {'trials':<9} {'updated':<20} objects; controllers; runs"] if infos else []
    for i in infos:
        if i.problem:
            lines.append(f"{i.id:<28} unreadable: {i.problem}")
            continue
        lines.append(f"{i.id:<28} {i.trials_done:>4}/{i.trials_planned:<4} {i.updated or 'no results':<20} "
                     f"{','.join(i.objects)}; {','.join(i.controllers)}; runs {', '.join(i.runs)}")
    emit(ctx, {"campaigns": infos}, "\n".join(lines) or "no campaigns (run `cutlab eval` or `cutlab demo`)")


@app.command("show")
def campaigns_show(ctx: typer.Context, campaign: Annotated[str, typer.Argument(
        help="Campaign id (or a unique prefix of one); see `cutlab campaigns list`.")]) -> None:
    """A campaign's protocol, tuned controllers, rate table, who was faster, and its files."""
    from cutlab.cli.evaluate import rate_table_lines
    from cutlab.config import flatten
    from cutlab.eval.stored import show_campaign

    try:
        view = show_campaign(Home(state(ctx).home), campaign)
    except CutlabError as exc:
        fail(ctx, exc)
    d, info = view.doc, view.info
    proto = d.protocol
    lines = [f"{d.id}: {info.trials_done}/{info.trials_planned} trials, updated {info.updated}",
             f"runs: {', '.join(d.runs)}",
             f"objects: {', '.join(d.objects)} (seen in training: {', '.join(d.seen) or 'none'})",
             f"seeds: {compact_seeds(d.seeds)} ({len(d.seeds)} per class)",
             f"tuning: {proto.tuning.method}, {proto.tuning.candidates} candidates on {proto.tuning.seeds} "
             f"seed{'s' if proto.tuning.seeds != 1 else ''} "
             f"(baseline {'tuned' if proto.tune_baseline else 'default'}, "
             f"MPC {'tuned' if proto.tune_mpc else 'as given'})"]
    for key, per_object in d.controller_params.items():
        first = next(iter(per_object.values()), {})
        same = all(v == first for v in per_object.values())
        shown = {"all classes": first} if same else per_object
        for where, params in shown.items():
            lines.append(f"{key} ({where}): " + ", ".join(f"{k}={v}" for k, v in flatten(params).items()))
    lines += rate_table_lines(view.summary, view.faster)
    lines += claim_lines(view.primary, view.claims)
    for label, path in (("report", view.report_html), ("", view.report_md), ("rerun", view.recording)):
        if path is not None:
            lines.append(f"{(label + ':').ljust(8) if label else ' ' * 8}{path}")
    emit(ctx, view, "\n".join(lines))


def claim_lines(primary: str | None, claims: Any) -> list[str]:
    """The claim table as text: per class the primary's rate (counted trials) and its paired
    difference to each control, mean [95% CI] (* where the CI excludes zero)."""
    if not claims:
        return []
    controls = list(dict.fromkeys(c for r in claims for c in r.differences))
    lines = [f"claims ({primary} minus each control, mm/s, paired by seed; counted: trials the MPC did "
             ">= 80 % of the cut of):",
             f"{'object':<12} {primary + ' (counted)':<18} " + " ".join(f"{'- ' + c:<24}" for c in controls)]
    for r in claims:
        cells = []
        for c in controls:
            d = r.differences.get(c)
            if d is None or not d.n:
                cells.append(f"{'-':<24}")
                continue
            ci = f"[{d.ci_low:+.2f}, {d.ci_high:+.2f}]" if d.n > 1 else "[-]"
            star = "*" if d.n > 1 and d.ci_excludes_zero else " "
            cells.append(f"{d.mean_diff:+7.2f} {ci}{star}".ljust(24))
        lines.append(f"{r.object:<12} {r.primary.rate_mean:7.2f} ({r.counted}/{r.trials})".ljust(31) + " "
                     + " ".join(cells))
    return lines


def compact_seeds(seeds: tuple[int, ...]) -> str:
    """``10000..10004`` for consecutive seeds, else the list."""
    if len(seeds) > 1 and list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


@app.command("compare")
def campaigns_compare(ctx: typer.Context, campaigns: Annotated[list[str], typer.Argument(
        help="Two or more campaign ids (or unique prefixes).")]) -> None:
    """Campaigns side by side: each controller's cutting rate per class (mm/s, mean ± std
    [completed/trials]), the paired difference to the first campaign on the shared seeds, and the
    protocol keys whose values differ."""
    from cutlab.eval.stored import compare_campaigns

    try:
        cmp = compare_campaigns(Home(state(ctx).home), campaigns)
    except CutlabError as exc:
        fail(ctx, exc)
    width = max(28, *(len(c) + 2 for c in cmp.campaigns))
    lines = [f"{'object':<12} {'controller':<10} " + "".join(c.ljust(width) for c in cmp.campaigns)]
    for r in cmp.rows:
        lines.append(f"{r.object:<12} {r.controller:<10} " + "".join(_rate(c).ljust(width) for c in r.cells))
        for cid, vs in zip(cmp.campaigns[1:], r.vs_first, strict=True):
            if vs is not None and vs.n:
                ci = (f", 95% CI [{vs.ci_low:+.3f}, {vs.ci_high:+.3f}]" if vs.n > 1 else "")
                lines.append(f"{'':<24}{cid} - {cmp.campaigns[0]}: {vs.mean_diff:+.3f} mm/s over "
                             f"{vs.n} seed{'s' if vs.n > 1 else ''}{ci}")
    if cmp.protocol_differences:
        lines.append("protocol differences:")
        lines += [f"  {k}: " + " | ".join(str(v) for v in vals)
                  for k, vals in cmp.protocol_differences.items()]
    else:
        lines.append("(same protocol)")
    emit(ctx, cmp, "\n".join(lines))
