"""Evaluation campaigns (DESIGN.md, "Evaluation campaigns"): objects x seeds x controllers.

Every controller sees the same instance seeds (paired); the baseline is tuned per class and the MPC
once for all classes, on tuning seeds kept apart from the evaluation seeds (:mod:`cutlab.eval.tuning`).
The campaign id is a hash of the protocol, so running the same command again resumes it: a trial
whose results row exists is not redone (its log is written before its row, each atomically).

``reports/<campaign-id>/``: ``campaign.json``, ``results.parquet``, ``trials/*.mcap`` (+ the MPC's
``*.mpc.npz`` sidecars, and one ``*.json`` row per finished trial), ``report.md``, ``report.html``,
``figures/*.png`` and ``campaign.rrd``.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from cutlab.atomic import remove_dead_temporaries, write_bytes_atomic, write_text_atomic
from cutlab.config import ConfigError, digest
from cutlab.documents import Document
from cutlab.eval.jobs import JobRow, TrialJob, run_jobs
from cutlab.eval.specs import BASELINE, MPC_VARIANTS, ControllerSpec, check_mpc_base
from cutlab.eval.tuning import (
    TuningConfig,
    TuningRun,
    TuningSummary,
    optional_float,
    tune_baseline,
    tune_mpc,
)
from cutlab.model.package import package_folder
from cutlab.model.runs import RunDoc, run_dir_of
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.paths import Home, check_name, sidecar_path
from cutlab.preprocess.manifest import Manifest
from cutlab.progress import Progress, tell
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryConfig
from cutlab.versions import library_versions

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
        controllers: "mpc" (the paper's shooting), "mpc-cem", "mpc-mppi", "baseline".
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


def _check(cfg: CampaignConfig, home: Home) -> list[Path]:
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
    check_mpc_base(cfg.mpc.validate())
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


def _row_done(row_path: Path, mcap: Path, sha: str) -> bool:
    """A trial is done when its log and row exist and the row is of this controller (a campaign
    resumed after its tuning changed redoes the trials of the controllers that changed)."""
    if not (row_path.exists() and mcap.exists()):
        return False
    try:
        return json.loads(row_path.read_text(encoding="utf-8")).get("controller_sha") == sha
    except ValueError:
        return False


Specs = dict[str, dict[str, ControllerSpec]]  # object -> unit key -> spec


def _tune(cfg: CampaignConfig, home: Home, run_dirs: list[Path], runs: list[RunDoc], seen: set[str],
          progress: Progress | None) -> tuple[Specs, dict[str, TuningSummary], dict[str, TuningSummary]]:
    """Per object and unit the spec to evaluate, and the tuning summaries (baseline per class, MPC
    per unit: each run's model is tuned on its own); tuning is cached under ``reports/tuning/``
    across campaigns."""
    trun = TuningRun(home.reports / "tuning", cfg.backend, cfg.rig, cfg.objects_files)
    specs: Specs = {o: {} for o in cfg.objects}
    tuned_baseline: dict[str, TuningSummary] = {}
    tuned_mpc: dict[str, TuningSummary] = {}
    if BASELINE in cfg.controllers:
        base = FixedTrajectoryConfig(force_bound=cfg.baseline_force_bound)
        if cfg.tune_baseline:
            docs = tune_baseline(list(cfg.objects), cfg.tuning, trun, progress, base)
            tuned_baseline = {o: d.summary() for o, d in docs.items()}
        for o in cfg.objects:
            best = tuned_baseline[o].params if o in tuned_baseline else base
            specs[o][BASELINE] = ControllerSpec.baseline(best)  # type: ignore[arg-type]
    for unit in cfg.units():
        if unit.run is None:
            continue
        name, run_dir, run = unit.controller, run_dirs[unit.run], runs[unit.run]
        model_dir = package_folder(run_dir)
        spec = ControllerSpec.mpc(name, cfg.mpc, str(model_dir))
        if cfg.tune_mpc:
            tuning_objects = [o for o in cfg.objects if o in seen] or list(cfg.objects)
            doc = tune_mpc(name, tuning_objects, model_dir, f"{run.run_id}:{run.dataset.manifest_sha256}",
                           spec.config, cfg.tuning, trun, progress)  # type: ignore[arg-type]
            tuned_mpc[unit.key] = doc.summary()
            spec = ControllerSpec.mpc(name, doc.best.params, str(model_dir))  # type: ignore[arg-type]
        for o in cfg.objects:
            specs[o][unit.key] = spec
    return specs, tuned_baseline, tuned_mpc


def _run_trials(cfg: CampaignConfig, specs: Specs, trials_dir: Path,
                seen: set[str], progress: Progress | None) -> tuple[int, int]:
    """The evaluation trials not yet done (resumable per trial); returns (total, ran)."""
    jobs, total, sha_of, run_of = [], 0, {}, {}
    for o in cfg.objects:
        for seed in cfg.seeds():
            for unit in cfg.units():
                total += 1
                stem = trial_stem(o, unit.key, seed)
                sha_of[stem] = specs[o][unit.key].sha()
                run_of[stem] = None if unit.run is None else cfg.runs[unit.run]
                if _row_done(trials_dir / f"{stem}.json", trials_dir / f"{stem}.mcap", sha_of[stem]):
                    continue
                jobs.append(TrialJob(o, seed, specs[o][unit.key], str(trials_dir / f"{stem}.mcap"), cfg.rig,
                                     cfg.objects_files, stem))
    done = total - len(jobs)
    tell(progress, "trials", done, total)

    def finished(job_row: JobRow) -> None:
        nonlocal done
        row = job_row.record()
        row["seen"] = row["object"] in seen
        row["trial_file"] = f"{TRIALS}/{row['key']}.mcap"
        row["controller_sha"] = sha_of[row["key"]]
        row["run_id"] = run_of[row["key"]]
        write_text_atomic(trials_dir / f"{row['key']}.json", json.dumps(row, default=float) + "\n")
        done += 1
        tell(progress, "trials", done, total)

    run_jobs(jobs, cfg.backend, finished)
    return total, len(jobs)


def _results(cfg: CampaignConfig, trials_dir: Path, cid: str) -> pd.DataFrame:
    """One row per trial of the campaign (:data:`RESULT_COLUMNS`), in object, seed, unit order;
    ``campaign_id`` and ``run_id`` (the MPC's training run; None for the baseline) tie each row to
    ``campaigns show`` and ``runs show`` when results of several campaigns are concatenated."""
    rows = []
    for o in cfg.objects:
        for seed in cfg.seeds():
            for u in cfg.units():
                path = trials_dir / f"{trial_stem(o, u.key, seed)}.json"
                row = json.loads(path.read_text(encoding="utf-8"))
                if "run" in row:  # a row written before the column was named run_id
                    row["run_id"] = row.pop("run")
                rows.append({**row, "campaign_id": cid})
    results = pd.DataFrame(rows)
    for col in RESULT_COLUMNS:
        if col not in results:
            results[col] = math.nan
    results = results[list(RESULT_COLUMNS)]
    for col in ("cut_time_s", "time_to_90_s", "stopped_early_s"):  # None (not reached) -> NaN
        results[col] = results[col].astype(float)
    return results


def run_campaign(cfg: CampaignConfig, home: Home, progress: Progress | None = None) -> CampaignResult:
    """Tune, run the missing evaluation trials, then write results, report and recording.

    ``progress(phase, done, total)`` reports each phase (tuning, trials, report).
    """
    run_dirs = _check(cfg, home)
    runs = [RunDoc.load(d) for d in run_dirs]
    proto = protocol(cfg, runs)
    cid = campaign_id(cfg, proto)
    out = home.reports / cid
    seen = seen_objects(home, runs[0])
    for other in runs[1:]:
        if seen_objects(home, other) != seen:
            raise ConfigError("campaign.runs", f": {other.run_id} was trained on other classes than "
                              f"{runs[0].run_id}; a campaign's runs share their seen classes")
    specs, tuned_baseline, tuned_mpc = _tune(cfg, home, run_dirs, runs, seen, progress)
    with _no_empty_folder_on_failure(out):
        return _run_trials_and_report(cfg, out, cid, proto, run_dirs, runs, specs, seen, tuned_baseline,
                                      tuned_mpc, progress)


@contextlib.contextmanager
def _no_empty_folder_on_failure(out: Path) -> Iterator[None]:
    """The campaign folder for the block: made here if new, cleared of what a killed run of the
    campaign left half-written; removed again if the block fails before any trial is stored (an
    empty campaign folder resumes nothing)."""
    fresh = not out.exists()
    (out / TRIALS).mkdir(parents=True, exist_ok=True)
    remove_dead_temporaries(out, recursive=True)
    try:
        yield
    except BaseException:
        if fresh and not any((out / TRIALS).glob("*.mcap")):
            shutil.rmtree(out, ignore_errors=True)
        raise


def _run_trials_and_report(cfg: CampaignConfig, out: Path, cid: str, proto: Protocol, run_dirs: list[Path],
                           runs: list[RunDoc], specs: Specs, seen: set[str],
                           tuned_baseline: dict[str, TuningSummary], tuned_mpc: dict[str, TuningSummary],
                           progress: Progress | None) -> CampaignResult:
    """The campaign after tuning: its document, the missing trials, results, report, recording."""
    from cutlab.eval.report import ReportCampaign, write_report
    from cutlab.eval.report.model_section import model_quality

    trials_dir = out / TRIALS
    campaign = CampaignDoc(
        id=cid, name=cfg.name, runs=cfg.runs, objects=cfg.objects, seeds=tuple(cfg.seeds()),
        controllers=cfg.controllers, protocol=proto, tuning=CampaignTuning(tuned_baseline, tuned_mpc),
        controller_params={u.key: {o: specs[o][u.key].params() for o in cfg.objects} for u in cfg.units()},
        seen=tuple(sorted(seen)), rig=cfg.rig, versions=library_versions("torch", "mujoco"))
    campaign.save(out)
    total, ran = _run_trials(cfg, specs, trials_dir, seen, progress)
    results = _results(cfg, trials_dir, cid)
    write_bytes_atomic(out / RESULTS, results.to_parquet(index=False))
    tell(progress, "report", 0, 2)
    mpc_names = [c for c in cfg.controllers if c in MPC_VARIANTS]
    report = write_report(out, results, ReportCampaign.of(campaign), baseline=BASELINE,
                          primary=next(iter(mpc_names), cfg.controllers[0]),
                          models=[model_quality(d) for d in run_dirs] if mpc_names else [])
    tell(progress, "report", 1, 2)
    rrd = write_campaign_recording(out, results)
    tell(progress, "report", 2, 2)
    return CampaignResult(campaign=cid, folder=out, trials=total, ran=ran, skipped=total - ran,
                          results=out / RESULTS, report_md=report.markdown,
                          report_html=report.html, recording=rrd, faster=report.faster,
                          summary=summary_table(results), warnings=input_warnings(cfg, runs))


def input_warnings(cfg: CampaignConfig, runs: list[RunDoc]) -> tuple[str, ...]:
    """Runs whose input the MPC cannot use well: a model of measured forces, which the MPC feeds
    with reference forces (docs/mpc.md, "Which input the model is trained on")."""
    if not any(c in MPC_VARIANTS for c in cfg.controllers):
        return ()
    return tuple(f"run {r.run_id} was trained on the measured-force input; the MPC feeds it reference "
                 "forces, and on the rig such a model's MPC pushes without cutting (docs/mpc.md); "
                 "preprocess with the default --input reference_force"
                 for r in runs if r.dataset.input == "measured_force")


def write_campaign_recording(out: Path, results: pd.DataFrame) -> Path:
    """``campaign.rrd``: every trial of the results, with its MPC plans where it has them."""
    from cutlab.viz.recording import TrialEntry, write_recording

    entries = []
    several = results["run_id"].nunique() > 1 if "run_id" in results.columns else False
    for r in results.itertuples():
        mcap = out / r.trial_file
        side = sidecar_path(mcap)
        # Several model runs: each MPC trial's entity path names its run.
        model = r.run_id if several and isinstance(r.run_id, str) and r.run_id else None
        entries.append(TrialEntry(label=f"{r.object}/{r.controller}{f'/{model}' if model else ''}/s{r.seed}",
                                  mcap=mcap, sidecar=side if side.exists() else None, model=model,
                                  controller=r.controller))  # the results' name (baseline), not "fixed"
    return write_recording(out / RECORDING, entries, recording_name=out.name)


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
