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
from cutlab.eval.specs import BASELINE, BASELINE_BOUNDED, LEARNED, MPC_VARIANTS, check_mpc_base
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

#: Evaluation instance seeds by default: 10 000, 10 001, ... (tuning seeds start at 20 000; seeds from
#: 70 000 were never used for a design choice, docs/evaluation.md).
EVAL_SEED_BASE = 10_000
#: The controllers of a campaign by default: the paper's MPC and every control of it.
DEFAULT_CONTROLLERS = ("mpc", "mpc-cv", "mpc-zero", "mpc-arx", "push", BASELINE, BASELINE_BOUNDED)
#: Layout of campaign.json and of the protocol its id hashes.
CAMPAIGN_FORMAT = 3
RESULT_COLUMNS = (
    "campaign_id", "object", "controller", "seed", "completed", "outcome", "cutting_rate_mm_s", "cut_time_s",
    "cut_depth_mm", "object_height_mm", "peak_force_n", "critical_time_s", "protective_stops",
    "contact_time_s", "mpc_latency_p50_ms", "mpc_latency_p99_ms", "mpc_steps", "mpc_fallbacks", "mpc_stalls",
    "mpc_escapes", "seen", "trial_file", "sim_time_s", "wall_time_s", "stopped_early_s", "depth_fraction",
    "time_to_90_s", "reference_force_p95_n", "run_id", "controlled_depth_fraction")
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
        controllers: of :data:`cutlab.eval.specs.KNOWN` (the MPC variants, the push, the baseline and
            the bounded baseline).
        name: campaign name (the id's prefix).
        backend: where the trials run (a local process pool by default; Ray).
        tuning: the tuning protocol of every controller.
        mpc: the MPC's configuration before tuning (its optimizer and predictor are each variant's;
            its force bound is the push's and the bounded baseline's too).
        tune_mpc: tune the MPC variants' ``K_a`` and cost weights, and the push (else as given).
        tune_baseline: tune the baselines per class (else the data-collection default).
        rig: the rig every trial runs on.
        objects_files: extra object classes (TOML files).
        seed_base: the first evaluation seed (part of the protocol: the campaign id hashes the seeds).
    """

    runs: tuple[str, ...]
    objects: tuple[str, ...]
    trials: int = 5
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    name: str = "eval"
    backend: Backend = field(default_factory=Backend)
    tuning: TuningConfig = field(default_factory=TuningConfig)
    mpc: MpcConfig = field(default_factory=MpcConfig)
    tune_mpc: bool = True
    tune_baseline: bool = True
    rig: RigConfig = field(default_factory=RigConfig)
    objects_files: tuple[str, ...] = ()
    seed_base: int = EVAL_SEED_BASE

    def seeds(self) -> list[int]:
        return [self.seed_base + i for i in range(self.trials)]

    def units(self) -> list[Unit]:
        """What runs on every seed: each MPC variant with the learned model once per run, every other
        controller once (a model-free MPC variant with the first run's package: its block size and
        rate, not its weights)."""
        out = []
        for c in self.controllers:
            if c in LEARNED and len(self.runs) > 1:
                out += [Unit(f"{c}-r{i}", c, i, i) for i in range(len(self.runs))]
            elif c in LEARNED:
                out.append(Unit(c, c, 0, 0))
            else:
                out.append(Unit(c, c, None, 0 if c in MPC_VARIANTS else None))
        return out


@dataclass(frozen=True)
class Unit:
    """A controller with its model: ``key`` names its trials (``<object>-<key>-s<seed>``; the
    variant's name alone with one run), ``run`` indexes :attr:`CampaignConfig.runs` the trials belong
    to (None: a controller without a learned model), ``model`` the run whose package it reads (a
    model-free MPC variant reads the first run's block size and rate)."""

    key: str
    controller: str
    run: int | None
    model: int | None = None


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
    format: int = CAMPAIGN_FORMAT

    @classmethod
    def upgrade_table(cls, doc: dict[str, Any]) -> dict[str, Any]:
        """A protocol of the layout before the bounded baseline was a controller of its own: its
        ``baseline_force_bound`` (the baseline's bound then) dropped."""
        return {k: v for k, v in doc.items() if k != "baseline_force_bound"}


@dataclass(frozen=True)
class CampaignTuning:
    """The tuning outcomes of a campaign: the baseline and the bounded baseline per class, the MPC
    per variant (per variant and run, keyed by the unit's key, with several runs), the push."""

    baseline: dict[str, TuningSummary] = field(default_factory=dict)
    mpc: dict[str, TuningSummary] = field(default_factory=dict)
    bounded: dict[str, TuningSummary] = field(default_factory=dict)
    push: dict[str, TuningSummary] = field(default_factory=dict)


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
    if cfg.seed_base < 0:
        raise ConfigError("campaign.seed_base", f" = {cfg.seed_base}: must not be negative")
    clash = sorted(set(cfg.seeds()) & set(cfg.tuning.seed_list()))
    if clash:
        raise ConfigError("campaign.seed_base", f" = {cfg.seed_base}: the evaluation seeds "
                          f"{cfg.seeds()[0]}..{cfg.seeds()[-1]} overlap the tuning seeds ({clash[0]}, ...): "
                          "a controller would be evaluated on the instances it was tuned on")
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
                    objects_files=cfg.objects_files)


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
