"""The report's entry point: :func:`write_report` puts the sections together and writes the files."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cutlab.atomic import write_bytes_atomic, write_text_atomic
from cutlab.errors import InputError
from cutlab.eval.report.claim_section import CLAIM_FIGURES, claim_section
from cutlab.eval.report.context import Context, ReportCampaign
from cutlab.eval.report.document import Figure, render_html, render_markdown
from cutlab.eval.report.model_section import MODEL_FIGURES, ModelQuality, model_section
from cutlab.eval.report.sections import (
    details,
    faster_of,
    header,
    model_runs_section,
    paired_comparisons,
    rate_section,
    seen_section,
)
from cutlab.eval.report.trial_sections import critical_section, potato_section
from cutlab.eval.stats import PairedComparison, summarise

_COLUMNS = ("object", "controller", "seed", "completed", "cutting_rate_mm_s")
# Matplotlib's ten qualitative colours: a campaign's controllers (the MPC, its variants and controls)
# each get their own.
_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
            "tab:gray", "tab:olive", "tab:cyan")
#: The report's files in a campaign folder.
REPORT_MD, REPORT_HTML, FIGURES = "report.md", "report.html", "figures"
_OWN_FIGURES = ("cutting-rate.png", "force-critical-*.png", "potato-positions.png", *MODEL_FIGURES,
                *CLAIM_FIGURES)


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote: the two documents, the figure files, and per class with both
    controllers the paired comparison and the faster of the two (None: a tie)."""

    markdown: Path
    html: Path
    figures: tuple[Path, ...]
    faster: dict[str, str | None]
    comparisons: dict[str, PairedComparison]


def _ordered(preferred: list[str], present: Sequence[str]) -> list[str]:
    """``present`` in the campaign's order, then the rest in order of appearance."""
    seen = list(dict.fromkeys(present))
    return [p for p in preferred if p in seen] + [p for p in seen if p not in preferred]


def _check(results: pd.DataFrame) -> pd.DataFrame:
    missing = [c for c in _COLUMNS if c not in results.columns]
    if missing:
        raise InputError(f"results: missing columns {missing}")
    if "run" in results.columns and "run_id" not in results.columns:  # results of cutlab <= 0.1
        results = results.rename(columns={"run": "run_id"})
    # With several model runs a controller has one trial per run and seed.
    keys = ["object", "controller", "seed", *(["run_id"] if "run_id" in results.columns else [])]
    dup = results.duplicated(keys)
    if dup.any():
        first = results[dup].iloc[0]
        run = f", run {first['run_id']}" if "run_id" in keys else ""
        raise InputError(f"results: more than one trial of ({first['object']}, {first['controller']}, "
                         f"seed {first['seed']}{run})")
    out = results.copy()
    out["object"] = out["object"].astype(str)
    out["controller"] = out["controller"].astype(str)
    return out


def write_report(campaign_dir: Path, results: pd.DataFrame, campaign: ReportCampaign, *,
                 baseline: str = "baseline", primary: str = "mpc", models: Sequence[ModelQuality] = ()
                 ) -> Report:
    """Write ``report.md``, ``report.html`` and ``figures/*.png`` of a campaign, atomically.

    Args:
        campaign_dir: the campaign folder; ``results.trial_file`` paths are relative to it.
        results: one row per trial (the ``results.parquet`` columns; ``object``, ``controller``,
            ``seed``, ``completed`` and ``cutting_rate_mm_s`` are required, the rest optional).
        campaign: what the report says of the campaign (:meth:`ReportCampaign.of` a campaign
            document, :meth:`ReportCampaign.from_json` a campaign.json's content).
        baseline, primary: the two controllers of the paired comparison (cutting rate,
            ``primary - baseline``, paired by seed).
        models: the MPC's training runs, for the model-quality section (none: no section).

    Returns:
        The :class:`Report`; ``faster`` names, per class with both controllers, the faster among
        those that cut through (:func:`~cutlab.eval.report.sections.faster_of`: the higher mean
        cutting rate over the paired seeds, None for a tie, ``"neither completed"``).

    Raises:
        InputError: a required column is missing, or a (object, controller, seed) repeats.
    """
    campaign_dir = Path(campaign_dir)
    results = _check(results)
    objects = _ordered(list(campaign.objects), results["object"].tolist())
    controllers = _ordered(list(campaign.controllers), results["controller"].tolist())
    summary = summarise(results)
    order = summary["object"].map(objects.index) * len(controllers) + summary["controller"].map(
        controllers.index)
    summary = summary.iloc[np.argsort(order.to_numpy(), kind="stable")].reset_index(drop=True)
    seen = None
    if "seen" in results.columns:
        seen = {o: bool(results.loc[results["object"] == o, "seen"].astype(bool).any()) for o in objects}
    ctx = Context(
        campaign_dir=campaign_dir, results=results, summary=summary, objects=objects,
        controllers=controllers,
        colors={c: _PALETTE[i % len(_PALETTE)] for i, c in enumerate(controllers)}, seen=seen,
        primary=primary, baseline=baseline,
        critical_force=campaign.critical_force, stop_force=campaign.stop_force,
        table_height=campaign.table_height, control_rate=campaign.control_rate,
    )
    cid = campaign.id or campaign_dir.name
    title = f"Evaluation campaign `{cid}`" + (f": {campaign.name}" if campaign.name else "")
    figures: list[Figure] = []
    comparisons: dict[str, PairedComparison] = {}
    blocks = header(ctx, campaign)
    if results.empty:
        blocks.append(("p", "The campaign has no trials."))
    else:
        comparisons = paired_comparisons(ctx)
        rate_blocks, rate_fig = rate_section(ctx, comparisons)
        critical_blocks, critical_figs = critical_section(ctx)
        potato_blocks, potato_figs = potato_section(ctx)
        quality_blocks, quality_figs = model_section(models)
        claim_blocks, claim_figs = claim_section(ctx, campaign)
        blocks += (rate_blocks + claim_blocks + model_runs_section(ctx) + details(ctx) + seen_section(ctx)
                   + quality_blocks + critical_blocks + potato_blocks)
        figures = [rate_fig, *claim_figs, *quality_figs, *critical_figs, *potato_figs]

    folder = campaign_dir / FIGURES
    written = []
    for fig in figures:
        path = campaign_dir / fig.rel
        write_bytes_atomic(path, fig.png)
        written.append(path)
    if folder.is_dir():  # figures of an earlier report of this campaign that this one does not have
        for pattern in _OWN_FIGURES:
            for stale in folder.glob(pattern):
                if stale not in written:
                    stale.unlink()
    md_path, html_path = campaign_dir / REPORT_MD, campaign_dir / REPORT_HTML
    write_text_atomic(md_path, render_markdown(title, blocks))
    write_text_atomic(html_path, render_html(title, blocks))
    return Report(md_path, html_path, tuple(written),
                  {obj: faster_of(ctx, obj, c) for obj, c in comparisons.items()}, comparisons)
