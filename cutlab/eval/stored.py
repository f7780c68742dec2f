"""The evaluation campaigns under ``reports/``: list, show and compare them (``cutlab campaigns``).

A campaign folder is one holding a ``campaign.json`` (:class:`~cutlab.eval.protocol.CampaignDoc`);
``reports/tuning/`` (the tuning cache) and flywheel folders have none and are not campaigns.
Campaigns of one cutlab evaluate the same instance seeds (10 000, 10 001, ...), so two campaigns'
trials of a controller on a class pair up by seed: :func:`compare_campaigns` compares them as the
report compares two controllers (:func:`~cutlab.eval.stats.paired_difference`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from cutlab.config import differing, flatten, to_table
from cutlab.errors import InputError
from cutlab.eval.claims import CONTROLS, ClaimRow, claim_table
from cutlab.eval.protocol import RECORDING, RESULTS, TRIALS, CampaignDoc, SummaryRow, summary_table
from cutlab.eval.report.write import REPORT_HTML, REPORT_MD
from cutlab.eval.specs import BASELINE, LEARNED, MPC_VARIANTS
from cutlab.eval.stats import (
    PairedComparison,
    controller_comparisons,
    faster_among_completed,
    paired_difference,
)
from cutlab.paths import Home, check_name


@dataclass(frozen=True)
class CampaignInfo:
    """One line of ``campaigns list``.

    Attributes:
        id: the campaign id: its folder's name (what every ``campaigns`` command takes).
        folder: ``reports/<id>/``.
        name, runs, objects, controllers: from campaign.json (empty when it cannot be read).
        seeds: evaluation seeds per class.
        trials_done: trials with a stored result row (``trials/*.json``).
        trials_planned: objects x seeds x controller units (each MPC variant once per run).
        updated: UTC time (ISO 8601) results.parquet was last written; None before any results.
        problem: why campaign.json could not be read (an older format, a corrupt file); None if read.
    """

    id: str
    folder: Path
    name: str
    runs: tuple[str, ...]
    objects: tuple[str, ...]
    controllers: tuple[str, ...]
    seeds: int
    trials_done: int
    trials_planned: int
    updated: str | None
    problem: str | None = None


def campaign_dirs(home: Home) -> list[Path]:
    """Every campaign folder under ``reports/`` (those with a campaign.json), sorted by id."""
    if not home.reports.is_dir():
        return []
    return sorted(p for p in home.reports.iterdir() if CampaignDoc.exists_in(p))


def campaign_dir_of(home: Home, campaign: str) -> Path:
    """The folder of ``campaign``: its id, or a prefix of exactly one id (``eval`` when one campaign
    is named so). An unknown or ambiguous id is an InputError listing candidates."""
    check_name(campaign, "campaign id")
    exact = home.reports / campaign
    if CampaignDoc.exists_in(exact):
        return exact
    from cutlab.paths import resolve_prefix

    known = [p.name for p in campaign_dirs(home)]
    return home.reports / resolve_prefix("campaign", campaign, known, f"under {home.reports}")


def load_results(folder: Path) -> pd.DataFrame:
    """``results.parquet`` of a campaign folder, with ``campaign_id`` and ``run_id`` columns (results
    written before those columns had ``run`` and no campaign id; both are filled in here)."""
    path = Path(folder) / RESULTS
    try:
        results = pq.read_table(path).to_pandas()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (the campaign has no results yet; run its "
                         "`cutlab eval` command again to resume it)") from None
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{path}: corrupt results ({type(exc).__name__}: {exc})") from None
    if "run" in results.columns and "run_id" not in results.columns:
        results = results.rename(columns={"run": "run_id"})
    if "campaign_id" not in results.columns:
        results.insert(0, "campaign_id", Path(folder).name)
    for column in ("object", "controller", "seed", "completed", "cutting_rate_mm_s"):
        if column not in results.columns:
            raise InputError(f"{path}: no {column!r} column (not a campaign's results table)")
    return results


def _planned(doc: CampaignDoc) -> int:
    units = sum(len(doc.runs) if c in LEARNED else 1 for c in doc.controllers)
    return len(doc.objects) * len(doc.seeds) * units


def campaign_info(folder: Path, doc: CampaignDoc | None = None) -> CampaignInfo:
    """What ``campaigns list`` shows of one campaign folder (its campaign.json read here unless
    given; never raises on a bad one: the problem is reported in :attr:`CampaignInfo.problem`)."""
    folder = Path(folder)
    results = folder / RESULTS
    updated = (datetime.fromtimestamp(results.stat().st_mtime, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
               if results.is_file() else None)
    done = sum(1 for _ in (folder / TRIALS).glob("*.json")) if (folder / TRIALS).is_dir() else 0
    try:
        doc = doc or CampaignDoc.load(folder)
    except InputError as exc:
        return CampaignInfo(folder.name, folder, "", (), (), (), 0, done, 0, updated, problem=str(exc))
    return CampaignInfo(folder.name, folder, doc.name, doc.runs, doc.objects, doc.controllers, len(doc.seeds),
                        done, _planned(doc), updated)


def list_campaigns(home: Home) -> list[CampaignInfo]:
    """Every campaign, the most recently updated last (campaigns without results first, by id)."""
    infos = [campaign_info(d) for d in campaign_dirs(home)]
    return sorted(infos, key=lambda i: (i.updated or "", i.id))


@dataclass(frozen=True)
class CampaignView:
    """``campaigns show``: the campaign's document, its rate table and who was faster.

    Attributes:
        info: its :class:`CampaignInfo`.
        doc: campaign.json.
        summary: per object and controller, trials, completions and the cutting rate (mm/s).
        faster: per class with both, the faster of the primary MPC variant and the baseline
            among those that cut through (:func:`cutlab.eval.stats.faster_among_completed`, as
            the report); None for a tie.
        primary: the MPC variant compared with the baseline (None: the campaign has none).
        report_md, report_html, recording: the campaign's report and Rerun recording (None if absent).
        claims: the claim table (:func:`cutlab.eval.claims.claim_table`): per class the primary
            against every control the campaign ran.
    """

    info: CampaignInfo
    doc: CampaignDoc
    summary: tuple[SummaryRow, ...]
    faster: dict[str, str | None]
    primary: str | None
    report_md: Path | None
    report_html: Path | None
    recording: Path | None
    claims: tuple[ClaimRow, ...] = ()


def _primary(doc: CampaignDoc) -> str | None:
    return next((c for c in doc.controllers if c in LEARNED),
                next((c for c in doc.controllers if c in MPC_VARIANTS), None))


def _existing(path: Path) -> Path | None:
    return path if path.is_file() else None


def show_campaign(home: Home, campaign: str) -> CampaignView:
    """The campaign ``campaign`` (an id or a unique prefix of one)."""
    folder = campaign_dir_of(home, campaign)
    doc = CampaignDoc.load(folder)
    results = load_results(folder)
    primary = _primary(doc)
    faster: dict[str, str | None] = {}
    if primary is not None and BASELINE in doc.controllers:
        faster = {o: faster_among_completed(results, o, primary, BASELINE, c) for o, c in
                  controller_comparisons(results, doc.objects, primary, BASELINE).items()}
    controls = [c for c in CONTROLS if c in doc.controllers and c != primary]
    claims = tuple(claim_table(results, doc.objects, primary, controls)) if primary and controls else ()
    return CampaignView(campaign_info(folder, doc), doc, summary_table(results), faster, primary,
                        _existing(folder / REPORT_MD), _existing(folder / REPORT_HTML),
                        _existing(folder / RECORDING), claims)


@dataclass(frozen=True)
class RateCell:
    """A controller's cutting rate on a class in one campaign (mm/s; std None for one trial)."""

    trials: int
    completed: int
    rate_mean: float
    rate_std: float | None


@dataclass(frozen=True)
class ComparisonRow:
    """One (object, controller) across the compared campaigns.

    Attributes:
        cells: per campaign, in the order compared; None where the campaign has no such trials.
        vs_first: per campaign after the first, its rate minus the first campaign's, paired by seed
            (a campaign with several model runs counts each seed's mean over its runs); None where
            either has no trials.
    """

    object: str
    controller: str
    cells: tuple[RateCell | None, ...]
    vs_first: tuple[PairedComparison | None, ...]


@dataclass(frozen=True)
class CampaignComparison:
    """``campaigns compare``: the campaigns' rates side by side and what differs in their protocols.

    Attributes:
        campaigns: the ids, in the order given.
        rows: one per (object, controller) of any campaign, in first-seen order.
        protocol_differences: dotted protocol key (``protocol.mpc.samples``, ``versions.torch``, ...) ->
            its value per campaign, for the keys whose values differ.
    """

    campaigns: tuple[str, ...]
    rows: tuple[ComparisonRow, ...]
    protocol_differences: dict[str, list[Any]]


def _per_seed(results: pd.DataFrame, obj: str, controller: str) -> pd.Series:
    here = results[(results["object"] == obj) & (results["controller"] == controller)]
    return here.groupby("seed")["cutting_rate_mm_s"].mean()


def _cell(results: pd.DataFrame, obj: str, controller: str) -> RateCell | None:
    here = results[(results["object"] == obj) & (results["controller"] == controller)]
    if here.empty:
        return None
    std = float(here["cutting_rate_mm_s"].std()) if len(here) > 1 else math.nan
    return RateCell(len(here), int(here["completed"].astype(bool).sum()),
                    float(here["cutting_rate_mm_s"].mean()), std if math.isfinite(std) else None)


def compare_campaigns(home: Home, campaigns: list[str]) -> CampaignComparison:
    """Two or more campaigns side by side (ids or unique prefixes)."""
    if len(campaigns) < 2:
        raise InputError("campaigns compare: name at least two campaigns")
    folders = [campaign_dir_of(home, c) for c in campaigns]
    if len({f.name for f in folders}) < len(folders):
        raise InputError(f"campaigns compare: a campaign is named twice ({', '.join(campaigns)})")
    docs = [CampaignDoc.load(f) for f in folders]
    results = [load_results(f) for f in folders]
    keys: list[tuple[str, str]] = []
    for r in results:
        for pair in zip(r["object"].astype(str), r["controller"].astype(str), strict=True):
            if pair not in keys:
                keys.append(pair)
    rows = []
    for obj, controller in keys:
        cells = tuple(_cell(r, obj, controller) for r in results)
        first = _per_seed(results[0], obj, controller)
        vs = tuple(paired_difference(_per_seed(r, obj, controller), first, labels=(d.id, docs[0].id))
                   if cells[0] is not None and cells[i + 1] is not None else None
                   for i, (r, d) in enumerate(zip(results[1:], docs[1:], strict=True)))
        rows.append(ComparisonRow(obj, controller, cells, vs))
    differ = differing([flatten({"protocol": to_table(d.protocol), "versions": d.versions}) for d in docs])
    return CampaignComparison(tuple(d.id for d in docs), tuple(rows), differ)


__all__ = ["CampaignComparison", "CampaignInfo", "CampaignView", "ComparisonRow", "RateCell",
           "campaign_dir_of", "campaign_dirs", "campaign_info", "compare_campaigns", "list_campaigns",
           "load_results", "show_campaign"]
