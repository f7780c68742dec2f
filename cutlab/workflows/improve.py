"""The data flywheel (``cutlab improve``): the MPC collects the data its next model learns from.

Round 0 evaluates the starting run (a campaign: tuning, then every evaluation class). Each round
``r >= 1`` then

1. runs the previous round's tuned MPC on the run's training classes (``mpc_trials`` per class,
   seeds apart from tuning and evaluation) and ``explore_trials`` reference-force trials per class
   (:mod:`cutlab.rig.exploration`, at the MPC's tuned ``K_a``), into
   ``datasets/flywheel/<id>/round-<r>/``;
2. ingests them, and makes a new version of the flywheel's dataset: the previous version plus these
   trials (``--from``/``--add``), and a version of the round's MPC trials alone;
3. preprocesses it as the starting run's blocks were, and trains a run warm-started from the
   previous round's (its ``parent``);
4. evaluates the new run in a campaign, and both models' multi-step prediction error (``horizon``
   blocks) on the round's own MPC trials: the model that acted, and the one that learnt from them.

With a real robot in the loop (``real``: a dataset version of runs the real robot recorded with the
previous round's model, ingested with ``cutlab ingest``), a new round adds that version's trials to
its data beside (or, with no rig trials, instead of) the rig's, and its prediction error is measured
on them: the model that acted against the one that learnt from them. ``real`` names the runs of the
rounds made by one invocation; it is recorded per round, and is not part of the flywheel's id (the
next invocation extends the same flywheel with the next round's runs).

Every round is recorded in ``reports/<id>/flywheel.json`` (run, parent, dataset versions, campaign,
summary, prediction error) as it finishes; each step is idempotent (logs that exist are kept,
ingest skips what is stored, a version with the same trials is reused, preprocessing and training
find their earlier results, campaigns resume), so a killed flywheel resumes where it was and never
redoes a finished round. ``report.md`` and ``flywheel.png`` plot the rounds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cutlab.atomic import write_bytes_atomic, write_text_atomic
from cutlab.config import ConfigError, digest
from cutlab.documents import Document
from cutlab.eval.protocol import CampaignConfig, CampaignDoc, seen_objects
from cutlab.eval.tuning import TuningConfig
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.paths import Home, check_name
from cutlab.progress import Progress, prefixed, tell
from cutlab.rig.config import RigConfig
from cutlab.workflows.campaign import run_campaign
from cutlab.workflows.steps import (
    find_or_train,
    ingest_or_raise,
    preprocess_like,
    trial_ids,
    version_of,
    version_trials,
)

FORMAT = 1
#: Seeds of the flywheel's own MPC trials: 30 000 + 1 000 x round + i (tuning 20 000, evaluation 10 000).
FLYWHEEL_SEED_BASE = 30_000


@dataclass(frozen=True)
class FlywheelConfig:
    """A flywheel: the starting run, how many rounds, what each round collects and evaluates.

    Attributes:
        run: the starting run (round 0's model).
        rounds: rounds after round 0.
        name: the flywheel's name (its id's prefix and its dataset's name).
        mpc_trials / explore_trials: per training class and round, MPC and reference-force trials.
        eval_objects: the classes every round's campaign evaluates (training and unseen).
        eval_trials: evaluation seeds per class.
        tuning: the campaigns' tuning (the MPC is re-tuned for each round's model).
        mpc: the MPC before tuning.
        horizon: blocks of the prediction-error evaluation (H_b).
        backend: where trials run.
        rig: the rig of every trial.
        real: a dataset version ``NAME@vK`` whose trials join each round this invocation makes (the
            real robot's runs with the previous round's model); not part of the id.
    """

    run: str
    rounds: int = 2
    name: str = "flywheel"
    mpc_trials: int = 4
    explore_trials: int = 2
    eval_objects: tuple[str, ...] = ()
    eval_trials: int = 3
    tuning: TuningConfig = field(default_factory=TuningConfig)
    mpc: MpcConfig = field(default_factory=MpcConfig)
    horizon: int = 10
    backend: Backend = field(default_factory=Backend)
    rig: RigConfig = field(default_factory=RigConfig)
    real: str | None = None

    def check(self) -> FlywheelConfig:
        check_name(self.name, "flywheel name")
        for key in ("rounds", "eval_trials", "horizon"):
            if getattr(self, key) < 1:
                raise ConfigError(f"flywheel.{key}", f" = {getattr(self, key)}: must be at least 1")
        for key in ("mpc_trials", "explore_trials"):
            if getattr(self, key) < 0:
                raise ConfigError(f"flywheel.{key}", f" = {getattr(self, key)}: must not be negative")
        if self.mpc_trials + self.explore_trials < 1 and self.real is None:
            raise ConfigError("flywheel.mpc_trials", ": a round must collect at least one trial "
                              "(or take real runs, --real)")
        self.mpc.validate()
        return self

    def protocol(self) -> dict[str, Any]:
        """What decides the flywheel's results (its id hashes it; the number of rounds and the
        backend do not: more rounds extend the same flywheel)."""
        return {"run": self.run, "name": self.name, "mpc_trials": self.mpc_trials,
                "explore_trials": self.explore_trials, "eval_objects": self.eval_objects,
                "eval_trials": self.eval_trials, "tuning": self.tuning, "mpc": self.mpc,
                "horizon": self.horizon, "rig": self.rig, "format": FORMAT}


@dataclass(frozen=True)
class ClassRate:
    """A class's result in a round's campaign, per controller."""

    object: str
    controller: str
    trials: int
    completed: int
    rate_mean_mm_s: float
    rate_std_mm_s: float | None = None  # None: one trial


@dataclass(frozen=True)
class RoundRecord:
    """One finished round.

    Attributes:
        round: 0 for the starting run's evaluation.
        run / parent: the round's model and the one it was warm-started from.
        dataset: the version it trained on; own_dataset: the version of the round's MPC trials.
        mpc_trials / explore_trials: trials the round added.
        campaign: the evaluation campaign's id (``reports/<id>/``).
        rates: the campaign's summary.
        acting_rmse_mm / learnt_rmse_mm: multi-step position RMSE (mm per block 1..horizon) on the
            round's own MPC trials of the model that ran them (the parent) and of the round's model.
    """

    round: int
    run: str
    dataset: str
    mpc_trials: int
    explore_trials: int
    campaign: str
    rates: tuple[ClassRate, ...]
    parent: str | None = None
    own_dataset: str | None = None
    acting_rmse_mm: dict[str, tuple[float, ...]] | None = None
    learnt_rmse_mm: dict[str, tuple[float, ...]] | None = None
    real_dataset: str | None = None  # the real runs the round added (``FlywheelConfig.real``)
    real_trials: int = 0
    real_acting_rmse_mm: dict[str, tuple[float, ...]] | None = None
    real_learnt_rmse_mm: dict[str, tuple[float, ...]] | None = None


@dataclass(frozen=True)
class FlywheelDoc(Document):
    """``reports/<id>/flywheel.json``."""

    FILE = "flywheel.json"
    FORMAT = FORMAT

    id: str
    config: FlywheelConfig
    training_classes: tuple[str, ...]
    rounds: tuple[RoundRecord, ...] = ()
    format: int = FORMAT


def flywheel_id(cfg: FlywheelConfig) -> str:
    """``flywheel-<name>-<digest>``, or ``flywheel-<digest>`` under the default name (never
    ``flywheel-flywheel-...``)."""
    key = digest(cfg.protocol())[:10]
    return f"flywheel-{key}" if cfg.name == "flywheel" else f"flywheel-{cfg.name}-{key}"


def _folder(home: Home, fid: str, cfg: FlywheelConfig) -> Path:
    """The flywheel's folder: where its id says, or where a flywheel of the same protocol made
    before the id lost its doubled word already is (it resumes there)."""
    legacy = home.reports / f"flywheel-{cfg.name}-{digest(cfg.protocol())[:10]}"
    return legacy if FlywheelDoc.exists_in(legacy) and not FlywheelDoc.exists_in(home.reports / fid) \
        else home.reports / fid


def _campaign(cfg: FlywheelConfig, home: Home, run: str, r: int, progress: Progress | None
              ) -> tuple[str, tuple[ClassRate, ...], MpcConfig]:
    camp = run_campaign(CampaignConfig(
        runs=(run,), objects=cfg.eval_objects, trials=cfg.eval_trials, name=f"{cfg.name}-r{r}",
        backend=cfg.backend, tuning=cfg.tuning, mpc=cfg.mpc, rig=cfg.rig),
        home, prefixed(progress, f"round {r} "))
    doc = CampaignDoc.load(camp.folder)
    tuned = doc.tuning.mpc.get("mpc")
    mpc = tuned.params if tuned is not None else cfg.mpc
    rates = tuple(ClassRate(s.object, s.controller, s.trials, s.completed, s.rate_mean, s.rate_std)
                  for s in camp.summary)
    return camp.campaign, rates, mpc  # type: ignore[return-value]


def _collect_round(cfg: FlywheelConfig, home: Home, fid: str, r: int, training: tuple[str, ...],
                   mpc: MpcConfig, model_dir: Path, progress: Progress | None
                   ) -> tuple[list[Path], list[Path]]:
    """The round's MPC and exploration logs (those already written are kept)."""
    from cutlab.eval.jobs import JobRow, TrialJob, run_jobs
    from cutlab.eval.specs import ControllerSpec
    from cutlab.workflows.collect import CollectConfig, ParameterRanges, collect

    raw = home.datasets / "flywheel" / fid / f"round-{r}"
    (raw / "mpc").mkdir(parents=True, exist_ok=True)
    spec = ControllerSpec.mpc("mpc", mpc, str(model_dir))
    mpc_logs, jobs = [], []
    for obj in training:
        for i in range(cfg.mpc_trials):
            path = raw / "mpc" / f"{obj}-{i:03d}.mcap"
            mpc_logs.append(path)
            if not path.exists():  # logs are written atomically: one that exists is whole
                seed = FLYWHEEL_SEED_BASE + 1000 * r + i
                jobs.append(TrialJob(obj, seed, spec, str(path), cfg.rig, (), path.stem))
    done = len(mpc_logs) - len(jobs)
    tell(progress, f"round {r} MPC trials", done, len(mpc_logs))

    def finished(_: JobRow) -> None:
        nonlocal done
        done += 1
        tell(progress, f"round {r} MPC trials", done, len(mpc_logs))

    run_jobs(jobs, cfg.backend, finished)
    explore: list[Path] = []
    if cfg.explore_trials:
        res = collect(CollectConfig(
            objects=training, trials_per_object=cfg.explore_trials, seed=1000 + r, out=raw / "explore",
            backend=cfg.backend, ranges=ParameterRanges().with_overrides({"k_a": mpc.k_a}),
            rig=cfg.rig, policy="reference"), prefixed(progress, f"round {r} exploration: "))
        explore = sorted(res.out.glob("*.mcap"))
    return mpc_logs, explore


def _prediction(home: Home, run: str, own: Path, horizon: int) -> dict[str, tuple[float, ...]]:
    from cutlab.model.evaluate import evaluate
    from cutlab.model.package import package_path
    from cutlab.model.runs import RunDoc, run_dir_of

    run_dir = run_dir_of(home, run)
    doc = RunDoc.load(run_dir)
    return evaluate(package_path(run_dir), own, "all", horizon, train_folder=doc.blocks_folder(home),
                    train_fold=doc.dataset.fold).horizon_rmse_mm


def _resolved(store: Any, ref: str) -> str:
    """``NAME@vK`` of a dataset reference (the latest version for a bare name)."""
    from cutlab.store.datasets import resolve_version

    name, version = resolve_version(store, ref)
    return f"{name}@v{version}"


def improve(cfg: FlywheelConfig, home: Home, progress: Progress | None = None) -> tuple[FlywheelDoc, Path]:
    """Run the flywheel's missing rounds (module docstring); returns its document and folder."""
    from cutlab.model.package import package_folder
    from cutlab.model.runs import RunDoc, run_dir_of
    from cutlab.preprocess.manifest import Manifest
    from cutlab.rig.objects import builtin_objects
    from cutlab.store.trials import TrialStore

    if not cfg.eval_objects:
        cfg = dataclasses.replace(cfg, eval_objects=tuple(builtin_objects()))
    cfg.check()
    cfg = dataclasses.replace(cfg, run=run_dir_of(home, cfg.run).name)  # the whole id
    fid = flywheel_id(cfg)
    out = _folder(home, fid, cfg)
    start = RunDoc.load(run_dir_of(home, cfg.run))
    training = tuple(sorted(seen_objects(home, start)))
    start_blocks = Manifest.load(start.blocks_folder(home)).config
    if FlywheelDoc.exists_in(out):
        doc = FlywheelDoc.load(out)
    else:
        doc = FlywheelDoc(id=fid, config=cfg, training_classes=training)
    doc = doc.replace(config=cfg)
    if not doc.rounds:
        campaign, rates, _ = _campaign(cfg, home, cfg.run, 0, progress)
        doc = doc.replace(rounds=(RoundRecord(0, cfg.run, start.dataset.ref, 0, 0, campaign, rates),))
        doc.save(out)
    for r in range(len(doc.rounds), cfg.rounds + 1):
        prev = doc.rounds[-1]
        prev_run_dir = run_dir_of(home, prev.run)
        mpc = CampaignDoc.load(home.reports / prev.campaign).tuning.mpc.get("mpc")
        mpc_cfg = mpc.params if mpc is not None else cfg.mpc
        mpc_logs, explore = _collect_round(cfg, home, fid, r, training, mpc_cfg,  # type: ignore[arg-type]
                                           package_folder(prev_run_dir), progress)
        tell(progress, f"round {r} data", 0, 3)
        with TrialStore(home) as store:
            mpc_ids = trial_ids(ingest_or_raise(store, mpc_logs))
            new_ids = mpc_ids + trial_ids(ingest_or_raise(store, explore))
            real_ref = real_ids = None
            if cfg.real is not None:
                real_ref = _resolved(store, cfg.real)
                real_ids = version_trials(store, real_ref)
                new_ids += real_ids
            prev_ids = version_trials(store, prev.dataset)
            dataset = version_of(store, cfg.name, sorted(set(prev_ids) | set(new_ids)), prev.dataset)
            own = version_of(store, f"{cfg.name}-own-r{r}", mpc_ids) if mpc_ids else None
            tell(progress, f"round {r} data", 1, 3)
            folder = preprocess_like(store, dataset, start_blocks)
            own_folder = preprocess_like(store, own, start_blocks) if own else None
            real_folder = preprocess_like(store, real_ref, start_blocks) if real_ref else None
        tell(progress, f"round {r} data", 2, 3)
        trained = find_or_train(home, folder, start.config, start.stages_requested, f"{cfg.name}-r{r}",
                                parent=prev.run, progress=prefixed(progress, f"round {r} "))
        tell(progress, f"round {r} data", 3, 3)
        run = trained.folder.name
        campaign, rates, _ = _campaign(cfg, home, run, r, progress)
        acting = _prediction(home, prev.run, own_folder, cfg.horizon) if own_folder else None
        learnt = _prediction(home, run, own_folder, cfg.horizon) if own_folder else None
        real_acting = _prediction(home, prev.run, real_folder, cfg.horizon) if real_folder else None
        real_learnt = _prediction(home, run, real_folder, cfg.horizon) if real_folder else None
        doc = doc.replace(rounds=(*doc.rounds, RoundRecord(
            r, run, dataset, len(mpc_logs), len(explore), campaign, rates, parent=prev.run,
            own_dataset=own, acting_rmse_mm=acting, learnt_rmse_mm=learnt, real_dataset=real_ref,
            real_trials=len(real_ids or ()), real_acting_rmse_mm=real_acting,
            real_learnt_rmse_mm=real_learnt)))
        doc.save(out)
    write_flywheel_report(out, doc)
    return doc, out


def write_flywheel_report(out: Path, doc: FlywheelDoc) -> None:
    """``report.md`` (a table per round) and ``flywheel.png`` (the MPC's rate per class, its
    completions and its prediction error over the rounds)."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    lines = [f"# Flywheel `{doc.id}`", "",
             f"Starting run `{doc.config.run}`; training classes: {', '.join(doc.training_classes)}; "
             f"per round {doc.config.mpc_trials} MPC and {doc.config.explore_trials} reference-force "
             "trials per training class.", ""]
    for rec in doc.rounds:
        parent = f" (from `{rec.parent}`)" if rec.parent else ""
        lines += [f"## Round {rec.round}: run `{rec.run}`{parent}", "",
                  f"Dataset `{rec.dataset}`; campaign `{rec.campaign}`.", "",
                  "| class | controller | done | rate mm/s |", "|---|---|---|---|"]
        for c in rec.rates:
            lines.append(f"| {c.object} | {c.controller} | {c.completed}/{c.trials} | "
                         f"{c.rate_mean_mm_s:.2f} ± {c.rate_std_mm_s or 0.0:.2f} |")
        if rec.real_acting_rmse_mm:
            h = len(rec.real_acting_rmse_mm["model"])
            lines += ["", f"Real runs added: `{rec.real_dataset}` ({rec.real_trials} trials); position RMSE "
                      f"(mm) on them at H={h}: acting (parent) {rec.real_acting_rmse_mm['model'][-1]:.2f}, "
                      f"learnt (this round) {rec.real_learnt_rmse_mm['model'][-1]:.2f}, constant velocity "  # type: ignore[index]
                      f"{rec.real_acting_rmse_mm['constant_velocity'][-1]:.2f}."]
        if rec.acting_rmse_mm:
            h = len(rec.acting_rmse_mm["model"])
            marks = sorted({1, min(5, h), h})
            lines += ["", f"Position RMSE (mm) on the round's own MPC trials (`{rec.own_dataset}`), blocks "
                      + ", ".join(map(str, marks)) + ":", "",
                      "| model | " + " | ".join(f"H={b}" for b in marks) + " |",
                      "|---|" + "---|" * len(marks)]
            for label, table in (("acting (parent)", rec.acting_rmse_mm), ("learnt (this round)",
                                                                           rec.learnt_rmse_mm)):
                for method in ("model", "zero", "constant_velocity", "linear"):
                    if table and method in table:
                        name = label if method == "model" else f"{method} baseline"
                        lines.append(f"| {name} | " + " | ".join(f"{table[method][b - 1]:.2f}" for b in marks)
                                     + " |")
        lines.append("")
    write_text_atomic(out / "report.md", "\n".join(lines) + "\n")

    rounds = [r.round for r in doc.rounds]
    objects = list(dict.fromkeys(c.object for r in doc.rounds for c in r.rates if c.controller == "mpc"))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    def mpc_of(rec: RoundRecord, obj: str) -> ClassRate | None:
        return next((c for c in rec.rates if c.object == obj and c.controller == "mpc"), None)

    for obj in objects:
        got = [mpc_of(r, obj) for r in doc.rounds]
        axes[0].plot(rounds, [c.rate_mean_mm_s if c else math.nan for c in got], marker="o", label=obj)
        axes[1].plot(rounds, [c.completed / c.trials if c else math.nan for c in got], marker="o", label=obj)
    err = [(r.round, r.learnt_rmse_mm["model"][-1]) for r in doc.rounds if r.learnt_rmse_mm]
    act = [(r.round, r.acting_rmse_mm["model"][-1]) for r in doc.rounds if r.acting_rmse_mm]
    if err:
        axes[2].plot(*zip(*act, strict=True), marker="o", label="acting model")
        axes[2].plot(*zip(*err, strict=True), marker="s", label="learnt model")
        axes[2].legend(fontsize=7)
    axes[0].set(title="MPC cutting rate", xlabel="round", ylabel="mm/s")
    axes[1].set(title="MPC completions", xlabel="round", ylabel="share of trials")
    axes[2].set(title=f"RMSE at H={doc.config.horizon} on own trials", xlabel="round", ylabel="mm")
    axes[0].legend(fontsize=6, ncol=2)
    for ax in axes:
        ax.set_xticks(rounds)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes_atomic(out / "flywheel.png", buf.getvalue())
