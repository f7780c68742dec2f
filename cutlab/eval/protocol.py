"""A campaign's protocol and documents: objects x seeds x controllers (docs/architecture.md).

:class:`CampaignConfig` is what a campaign evaluates and how; :class:`Protocol`, everything that
decides its trials, which the campaign id hashes; :class:`CampaignDoc`, its ``campaign.json``;
:func:`summary_table`, the per-class table of its results. The driver that runs one is
:func:`cutlab.workflows.campaign.run_campaign`.

``reports/<campaign-id>/``: ``campaign.json``, ``results.parquet``, ``trials/*.mcap`` (+ the MPC's
``*.mpc.npz`` sidecars, and one ``*.json`` row per finished trial), ``report.md``, ``report.html``,
``figures/*.png`` and ``campaign.rrd``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from cutlab.config import ConfigError, digest
from cutlab.documents import Document
from cutlab.eval.specs import BASELINE, MPC_VARIANTS, check_mpc_base
from cutlab.eval.tuning import (
    TuningConfig,
    TuningSummary,
    optional_float,
)
from cutlab.model.runs import RunDoc, run_dir_of
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.paths import Home, check_name
from cutlab.preprocess.manifest import Manifest
from cutlab.rig.config import RigConfig

#: Evaluation instance seeds: 10 000, 10 001, ... (tuning seeds start at 20 000).
EVAL_SEED_BASE = 10_000
#: Layout of campaign.json and of the protocol its id hashes.
CAMPAIGN_FORMAT = 3
RESULT_COLUMNS = (
    "campaign_id", "object", "controller", "seed", "completed", "outcome", "cutting_rate_mm_s", "cut_time_s",
    "cut_depth_mm", "object_height_mm", "peak_force_n", "critical_time_s", "protective_stops",
    "contact_time_s", "mpc_latency_p50_ms", "mpc_latency_p99_ms", "mpc_steps", "mpc_fallbacks", "mpc_stalls",
    "mpc_escapes", "seen", "trial_file", "sim_time_s", "wall_time_s", "stopped_early_s", "depth_fraction",
    "time_to_90_s", "reference_force_p95_n", "run_id")
RESULTS = "results.parquet"
RECORDING = "campaign.rrd"
TRIALS = "trials"


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign evaluates and how.

    Attributes:
        runs: the training runs' ids (folders under ``runs/``); each MPC variant runs with each
            run's model (e.g. replicas of one configuration over training seeds), all trained on
            the same classes.
        objects: object classes to evaluate.
        trials: evaluation seeds per class (the same for every controller).
        controllers: "baseline" and the MPC variants (:data:`cutlab.eval.specs.MPC_VARIANTS`: "mpc",
            the paper's shooting, and ``mpc-<optimizer>`` per registered optimizer).
        name: campaign name (the id's prefix).
        backend: where the trials run (a local process pool by default; Ray).
        tuning: the tuning protocol of both the baseline and the MPC.
        mpc: the MPC's configuration before tuning (its optimizer is each variant's).
        tune_mpc: tune ``K_a`` and the cost weights (else use ``mpc`` as given).
        tune_baseline: tune the baseline per class (else the data-collection default).
        baseline_force_bound: N, hold the baseline's |F_r| on Y and Z to this bound, as the MPC's
            (0: unbounded, the default; the MPC's is ``mpc.force_bound``).
        rig: the rig every trial runs on.
        objects_files: extra object classes (TOML files).
    """

    runs: tuple[str, ...]
    objects: tuple[str, ...]
    trials: int = 5
    controllers: tuple[str, ...] = ("mpc", BASELINE)
    name: str = "eval"
    backend: Backend = field(default_factory=Backend)
    tuning: TuningConfig = field(default_factory=TuningConfig)
    mpc: MpcConfig = field(default_factory=MpcConfig)
    tune_mpc: bool = True
    tune_baseline: bool = True
    rig: RigConfig = field(default_factory=RigConfig)
    objects_files: tuple[str, ...] = ()
    baseline_force_bound: float = 0.0

    def seeds(self) -> list[int]:
        return [EVAL_SEED_BASE + i for i in range(self.trials)]

    def units(self) -> list[Unit]:
        """What runs on every seed: the baseline once, each MPC variant once per run."""
        out = []
        for c in self.controllers:
            if c not in MPC_VARIANTS:
                out.append(Unit(c, c, None))
            elif len(self.runs) == 1:
                out.append(Unit(c, c, 0))
            else:
                out += [Unit(f"{c}-r{i}", c, i) for i in range(len(self.runs))]
        return out


@dataclass(frozen=True)
class Unit:
    """A controller with its model: ``key`` names its trials (``<object>-<key>-s<seed>``; the
    variant's name alone with one run), ``run`` indexes :attr:`CampaignConfig.runs` (None: the
    baseline, which has no model)."""

    key: str
    controller: str
    run: int | None


@dataclass(frozen=True)
class Protocol:
    """Everything that decides a campaign's trials; the campaign id hashes its typed values."""

    runs: tuple[str, ...]
    model_manifests: tuple[str, ...]
    objects: tuple[str, ...]
    seeds: tuple[int, ...]
    controllers: tuple[str, ...]
    tuning: TuningConfig
    tune_baseline: bool
    tune_mpc: bool
    mpc: MpcConfig
    rig: RigConfig
    objects_files: tuple[str, ...]
    baseline_force_bound: float = 0.0
    format: int = CAMPAIGN_FORMAT


@dataclass(frozen=True)
class CampaignTuning:
    """The tuning outcomes of a campaign: the baseline per class, the MPC per variant (per variant
    and run, keyed by the unit's key, with several runs)."""

    baseline: dict[str, TuningSummary] = field(default_factory=dict)
    mpc: dict[str, TuningSummary] = field(default_factory=dict)


@dataclass(frozen=True)
class CampaignDoc(Document):
    """``campaign.json``: protocol, tuning outcomes, the controllers' parameters, seen classes, versions."""

    FILE = "campaign.json"
    FORMAT = CAMPAIGN_FORMAT

    id: str
    name: str
    runs: tuple[str, ...]
    objects: tuple[str, ...]
    seeds: tuple[int, ...]
    controllers: tuple[str, ...]
    protocol: Protocol
    tuning: CampaignTuning
    controller_params: dict[str, dict[str, dict[str, Any]]]  # unit key -> object -> config table
    seen: tuple[str, ...]
    rig: RigConfig
    versions: dict[str, str]
    format: int = CAMPAIGN_FORMAT


@dataclass(frozen=True)
class CampaignResult:
    """What ``run_campaign`` made: where, how many trials ran, who was faster, the summary table."""

    campaign: str
    folder: Path
    trials: int
    ran: int
    skipped: int
    results: Path
    report_md: Path
    report_html: Path
    recording: Path
    faster: dict[str, str]
    summary: tuple[SummaryRow, ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class SummaryRow:
    object: str
    controller: str
    trials: int
    completed: int
    rate_mean: float
    rate_std: float | None
    latency_p99_ms: float | None


def check_campaign(cfg: CampaignConfig, home: Home) -> list[Path]:
    from cutlab.rig.objects import get_object

    check_name(cfg.name, "campaign name")
    if not cfg.runs:
        raise ConfigError("campaign.runs", ": name at least one training run")
    if len(set(cfg.runs)) != len(cfg.runs):
        raise ConfigError("campaign.runs", f": a run is named twice ({', '.join(cfg.runs)})")
    if cfg.trials < 1:
        raise ConfigError("campaign.trials", f" = {cfg.trials}: must be at least 1")
    if not cfg.objects:
        raise ConfigError("campaign.objects", ": name at least one object class")
    if not cfg.controllers:
        raise ConfigError("campaign.controllers", ": name at least one controller")
    for name in cfg.objects:
        get_object(name, cfg.objects_files)
    check_mpc_base(cfg.mpc.validate(), cfg.controllers)
    return [run_dir_of(home, r) for r in cfg.runs]


def seen_objects(home: Home, run: RunDoc) -> set[str]:
    """Classes in the run's training split (from its preprocessing's manifest)."""
    return Manifest.load(run.blocks_folder(home)).training_objects()


def protocol(cfg: CampaignConfig, runs: list[RunDoc]) -> Protocol:
    return Protocol(runs=cfg.runs, model_manifests=tuple(r.dataset.manifest_sha256 for r in runs),
                    objects=cfg.objects,
                    seeds=tuple(cfg.seeds()), controllers=cfg.controllers, tuning=cfg.tuning,
                    tune_baseline=cfg.tune_baseline, tune_mpc=cfg.tune_mpc, mpc=cfg.mpc, rig=cfg.rig,
                    objects_files=cfg.objects_files, baseline_force_bound=cfg.baseline_force_bound)


def campaign_id(cfg: CampaignConfig, proto: Protocol) -> str:
    return f"{cfg.name}-{digest(proto)[:10]}"


def trial_stem(obj: str, controller: str, seed: int) -> str:
    return f"{obj}-{controller}-s{seed}"


def input_warnings(cfg: CampaignConfig, runs: list[RunDoc]) -> tuple[str, ...]:
    """Runs whose input the MPC cannot use well: a model of measured forces, which the MPC feeds
    with reference forces (docs/mpc.md, "Which input the model is trained on")."""
    if not any(c in MPC_VARIANTS for c in cfg.controllers):
        return ()
    return tuple(f"run {r.run_id} was trained on the measured-force input; the MPC feeds it reference "
                 "forces, and on the rig such a model's MPC pushes without cutting (docs/mpc.md); "
                 "preprocess with the default --input reference_force"
                 for r in runs if r.dataset.input == "measured_force")


def summary_table(results: pd.DataFrame) -> tuple[SummaryRow, ...]:
    """Per object and controller: trials, completions, mean and std of the cutting rate (mm/s) and
    the median per-trial p99 MPC latency (ms)."""
    g = results.groupby(["object", "controller"], sort=False)
    t = g.agg(trials=("seed", "size"), completed=("completed", "sum"),
              rate_mean=("cutting_rate_mm_s", "mean"), rate_std=("cutting_rate_mm_s", "std"),
              latency_p99_ms=("mpc_latency_p99_ms", "median")).reset_index()
    return tuple(SummaryRow(object=r.object, controller=r.controller, trials=int(r.trials),
                            completed=int(r.completed), rate_mean=float(r.rate_mean),
                            rate_std=optional_float(r.rate_std),
                            latency_p99_ms=optional_float(r.latency_p99_ms))
                 for r in t.itertuples())
