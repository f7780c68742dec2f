"""``cutlab demo``: the whole loop on a small default, each step reusing what is already there.

collect (eight training classes) -> ingest -> dataset version -> preprocess -> train (three stages)
-> tune the baseline and the MPC -> evaluation campaign (the training classes plus unseen potato
and carrot) -> report, recording and run paths.

Reuse is by content: the collection resumes by file, ingest skips stored hashes, the dataset
version is reused when it holds exactly the collected trials, preprocessing by its config hash, a
training run when one on the same blocks manifest and config has finished (an interrupted one is
resumed), tuning by its cache, and the campaign by its protocol hash.

The demo's model takes the logged reference force as its input (``--input reference_force``), not
the measured force the paper trains on: on the rig, a model trained on measured forces predicts
that pulling up on Z cuts down (the data-collection controller descends at the trajectory's rate
whatever the force), and its MPC lifts the knife off the object; see docs/mpc.md.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cutlab.eval.tuning import TuningConfig
from cutlab.model.train import TrainConfig
from cutlab.paths import Home

TRAINING_CLASSES = ("cake", "cucumber", "zucchini", "cheese", "bell_pepper", "red_pepper", "lemon", "banana")
UNSEEN_CLASSES = ("potato", "carrot")

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class DemoConfig:
    """The demo's size (``full()``: under 15 minutes on 2 cores; ``quick()``: under 3)."""

    name: str
    trials_per_class: int
    train: TrainConfig
    eval_objects: tuple[str, ...]
    eval_trials: int
    tuning: TuningConfig
    mpc: dict[str, Any] = field(default_factory=dict)
    workers: int = 0
    seed: int = 0
    rig_overrides: tuple[tuple[str, str], ...] = ()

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
                   tuning=TuningConfig(candidates=3, seeds=1), mpc={"samples": 500},
                   rig_overrides=(("time_limit", "30.0"),))


def _dataset(store: Any, name: str, trial_ids: list[str]) -> str:
    """The latest version of ``name`` if it holds exactly ``trial_ids``, else a new version."""
    from cutlab.store.datasets import Selection, create_version

    latest = store.catalog.latest_version(name)
    if latest and sorted(store.catalog.version_trials(name, latest)) == sorted(trial_ids):
        return f"{name}@v{latest}"
    return create_version(store, name, Selection(trial_refs=tuple(trial_ids)))["ref"]


def _find_run(home: Home, manifest_sha: str, configs: dict[str, Any]) -> Path | None:
    """A run on these blocks with this config: finished ones first, then an interrupted one."""
    found = []
    for run_json in sorted(home.runs.glob("*/run.json")):
        try:
            doc = json.loads(run_json.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if doc.get("dataset", {}).get("manifest_sha256") == manifest_sha and doc.get("config") == configs:
            found.append((doc.get("status") != "done", run_json.parent))
    return min(found)[1] if found else None


def run_demo(cfg: DemoConfig, home: Home, progress: Progress | None = None) -> dict[str, Any]:
    """Run (or finish) the demo under ``home``; returns the paths of what it made."""
    from cutlab.collect import CollectConfig, collect
    from cutlab.data.blocks import load_manifest
    from cutlab.eval.campaign import CampaignConfig, run_campaign
    from cutlab.model.network import DynamicsConfig
    from cutlab.model.train import _configs, create_run, manifest_sha256, train_run
    from cutlab.preprocess import PreprocessConfig, preprocess
    from cutlab.store.ingest import IngestOptions, ingest
    from cutlab.store.trials import TrialStore

    def tell(phase: str, done: int, total: int) -> None:
        if progress:
            progress(phase, done, total)

    steps: dict[str, Any] = {}
    # The raw collection stays under datasets/ (user data, git-ignored) for a later run to resume.
    out = home.datasets / "demo-collect" / f"{cfg.name}-trials"
    col = collect(CollectConfig(objects=TRAINING_CLASSES, trials_per_object=cfg.trials_per_class,
                                seed=cfg.seed, out=out, workers=cfg.workers,
                                rig_overrides=cfg.rig_overrides),
                  lambda d, t, _o: tell("collect", d, t))
    steps["collect"] = {k: col[k] for k in ("out", "planned", "ran", "skipped")}
    with TrialStore(home) as store:
        files = sorted(out.glob("*.mcap"))
        summary = ingest(store, files, IngestOptions(),
                         lambda r, n=[0]: (n.__setitem__(0, n[0] + 1), tell("ingest", n[0], len(files))))
        if summary.rejected:
            from cutlab.errors import InputError

            bad = summary.rejected[0]
            raise InputError(f"{bad.path}: rejected by ingest ({bad.reason})")
        ids = [r.trial_id for r in summary.results]
        steps["ingest"] = summary.counts()
        ref = _dataset(store, cfg.name, ids)
        steps["dataset"] = ref
        tell("preprocess", 0, 1)
        pre = preprocess(store, ref, PreprocessConfig(input_kind="reference_force", seed=cfg.seed))
        tell("preprocess", 1, 1)
    folder = Path(pre["folder"])
    steps["preprocess"] = {"status": pre["status"], "folder": str(folder)}

    manifest = load_manifest(folder)
    mcfg = DynamicsConfig(block_size=int(manifest["config"]["block_size"]))
    run_dir = _find_run(home, manifest_sha256(folder), _configs(mcfg, cfg.train))
    reused = run_dir is not None and json.loads((run_dir / "run.json").read_text())["status"] == "done"
    if run_dir is None:
        run_dir = create_run(home, ref, folder, mcfg, cfg.train, ("ae", "single", "full"), cfg.name)
    if not reused:
        train_run(home, run_dir, progress=lambda stage, epoch, total: tell(f"train {stage}", epoch, total))
    steps["train"] = {"run": run_dir.name, "reused": reused}

    camp = run_campaign(CampaignConfig(
        run=run_dir.name, objects=cfg.eval_objects, trials=cfg.eval_trials, controllers=("mpc", "baseline"),
        name=cfg.name, workers=cfg.workers, tuning=cfg.tuning, mpc=cfg.mpc,
        rig_overrides=cfg.rig_overrides), home, tell)
    steps["eval"] = {k: camp[k] for k in ("campaign", "folder", "trials", "ran", "skipped")}
    return {"home": str(home.root), "run": str(run_dir), "campaign": camp["campaign"],
            "report_html": camp["report_html"], "report_md": camp["report_md"],
            "recording": camp["recording"], "results": camp["results"], "faster": camp["faster"],
            "summary": camp["summary"], "steps": steps}
