"""``cutlab demo``: the whole loop on a small default, each step reusing what is already there.

collect (eight training classes) -> ingest -> dataset version -> preprocess -> train (three stages)
-> tune the baseline and the MPC -> evaluation campaign (the training classes plus unseen potato
and carrot) -> report, recording and run paths.

Reuse is by content: the collection resumes by file, ingest skips stored hashes, the dataset
version is reused when it holds exactly the collected trials, preprocessing by its config hash, a
training run when one on the same blocks manifest and config has finished (an interrupted one is
resumed), tuning by its cache, and the campaign by its protocol hash.

The demo's model takes the logged reference force as its input (the default of ``cutlab
preprocess``), not the measured force the paper trains on, and its collection runs at one
admittance gain, the MPC's ``K_a`` (``cutlab collect --range k_a=0.005``), not a gain drawn per
trial that the model cannot see: both are measured in docs/mpc.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from cutlab.errors import InputError
from cutlab.eval.protocol import CampaignResult, SummaryRow
from cutlab.eval.tuning import TuningConfig
from cutlab.model.stages import TrainConfig
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.paths import Home
from cutlab.progress import Progress, tell
from cutlab.rig.config import RigConfig

if TYPE_CHECKING:
    from cutlab.store.trials import TrialStore

TRAINING_CLASSES = ("cake", "cucumber", "zucchini", "cheese", "bell_pepper", "red_pepper", "lemon", "banana")
UNSEEN_CLASSES = ("potato", "carrot")


@dataclass(frozen=True)
class DemoConfig:
    """The demo's size (``full()``: under 15 minutes on 2 cores; ``quick()``: under 3)."""

    name: str
    trials_per_class: int
    train: TrainConfig
    eval_objects: tuple[str, ...]
    eval_trials: int
    tuning: TuningConfig
    mpc: MpcConfig = field(default_factory=MpcConfig)
    backend: Backend = field(default_factory=Backend)
    seed: int = 0
    rig: RigConfig = field(default_factory=RigConfig)

    @classmethod
    def full(cls) -> DemoConfig:
        return cls(name="demo", trials_per_class=12,
                   train=TrainConfig(ae_epochs=60, single_epochs=60, full_epochs=40),
                   eval_objects=TRAINING_CLASSES + UNSEEN_CLASSES, eval_trials=5,
                   tuning=TuningConfig(candidates=16, seeds=2))

    @classmethod
    def quick(cls) -> DemoConfig:
        return cls(name="demo-quick", trials_per_class=3,
                   train=TrainConfig(ae_epochs=15, single_epochs=15, full_epochs=8),
                   eval_objects=("cake", "cucumber", *UNSEEN_CLASSES), eval_trials=1,
                   tuning=TuningConfig(candidates=3, seeds=1), mpc=MpcConfig(samples=500),
                   rig=RigConfig(time_limit=30.0))


@dataclass(frozen=True)
class DemoSteps:
    """What each step did (``reused``/``skipped`` counts say what was already there)."""

    collected: int
    collect_skipped: int
    ingested: int
    ingest_duplicates: int
    dataset: str
    preprocess: str  # created | exists
    blocks: Path
    run: str
    run_reused: bool
    eval_ran: int
    eval_skipped: int


@dataclass(frozen=True)
class DemoResult:
    home: Path
    run: Path
    campaign: str
    report_html: Path
    report_md: Path
    recording: Path
    results: Path
    faster: dict[str, str]
    summary: tuple[SummaryRow, ...]
    steps: DemoSteps


def _dataset(store: TrialStore, name: str, trial_ids: list[str]) -> str:
    """The latest version of ``name`` if it holds exactly ``trial_ids``, else a new version."""
    from cutlab.store.datasets import Selection, create_version

    latest = store.catalog.latest_version(name)
    if latest and sorted(store.catalog.version_trials(name, latest)) == sorted(trial_ids):
        return f"{name}@v{latest}"
    return create_version(store, name, Selection(trial_refs=tuple(trial_ids))).ref


def run_demo(cfg: DemoConfig, home: Home, progress: Progress | None = None) -> DemoResult:
    """Run (or finish) the demo under ``home``; returns what it made."""
    from cutlab.eval.protocol import CampaignConfig, run_campaign
    from cutlab.ingest.run import IngestOptions, ingest
    from cutlab.model.network import DynamicsConfig
    from cutlab.model.runs import DONE, RunDoc, create_run, find_run
    from cutlab.model.stages import RunConfig
    from cutlab.model.train import train_run
    from cutlab.preprocess import PreprocessConfig, preprocess
    from cutlab.preprocess.manifest import Manifest
    from cutlab.store.trials import TrialStore
    from cutlab.workflows.collect import CollectConfig, ParameterRanges, collect

    # The raw collection stays under datasets/ (user data, git-ignored) for a later run to resume;
    # its folder names the gain (a collection folder holds one collection: gains drawn per trial
    # were an earlier demo's).
    ranges = ParameterRanges().with_overrides({"k_a": cfg.mpc.k_a})
    out = home.datasets / "demo-collect" / f"{cfg.name}-ka{cfg.mpc.k_a:g}-trials"
    col = collect(CollectConfig(objects=TRAINING_CLASSES, trials_per_object=cfg.trials_per_class,
                                seed=cfg.seed, out=out, backend=cfg.backend, rig=cfg.rig, ranges=ranges),
                  progress)
    with TrialStore(home) as store:
        files = sorted(out.glob("*.mcap"))
        summary = ingest(store, files, IngestOptions(), progress)
        if summary.rejected:
            bad = summary.rejected[0]
            raise InputError(f"{bad.path}: rejected by ingest ({bad.reason})")
        ids = [r.trial_id for r in summary.results]
        counts = summary.counts()
        ref = _dataset(store, cfg.name, ids)
        tell(progress, "preprocess", 0, 1)
        pre = preprocess(store, ref, PreprocessConfig(input_kind="reference_force", seed=cfg.seed))
        tell(progress, "preprocess", 1, 1)

    config = RunConfig(DynamicsConfig(block_size=Manifest.load(pre.folder).block_size), cfg.train)
    run_dir = find_run(home, Manifest.file_sha256(pre.folder), config)
    reused = run_dir is not None and RunDoc.load(run_dir).status == DONE
    if run_dir is None:
        run_dir = create_run(home, pre.folder, config, ("ae", "single", "full"), cfg.name)
    if not reused:
        train_run(home, run_dir, progress=lambda stage, epoch, total: tell(progress, f"train {stage}",
                                                                             epoch, total))

    camp: CampaignResult = run_campaign(CampaignConfig(
        runs=(run_dir.name,), objects=cfg.eval_objects, trials=cfg.eval_trials,
        controllers=("mpc", "baseline"), name=cfg.name, backend=cfg.backend, tuning=cfg.tuning,
        mpc=cfg.mpc, rig=cfg.rig), home, progress)
    steps = DemoSteps(collected=col.ran, collect_skipped=col.skipped, ingested=counts["added"],
                      ingest_duplicates=counts["duplicate"], dataset=ref, preprocess=pre.status,
                      blocks=pre.folder, run=run_dir.name, run_reused=reused, eval_ran=camp.ran,
                      eval_skipped=camp.skipped)
    return DemoResult(home=home.root, run=run_dir, campaign=camp.campaign, report_html=camp.report_html,
                      report_md=camp.report_md, recording=camp.recording, results=camp.results,
                      faster=camp.faster, summary=camp.summary, steps=steps)
