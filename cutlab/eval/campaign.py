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

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from cutlab import __version__
from cutlab.atomic import write_bytes_atomic, write_text_atomic
from cutlab.errors import InputError
from cutlab.eval.controllers import BASELINE, MPC_VARIANTS, ControllerSpec, model_folder
from cutlab.eval.jobs import TrialJob, run_jobs
from cutlab.eval.tuning import TuningConfig, tune_baseline, tune_mpc
from cutlab.paths import Home, check_name

#: Evaluation instance seeds: 10 000, 10 001, ... (tuning seeds start at 20 000).
EVAL_SEED_BASE = 10_000
RESULT_COLUMNS = ("object", "controller", "seed", "completed", "outcome", "cutting_rate_mm_s", "cut_time_s",
                  "cut_depth_mm", "object_height_mm", "peak_force_n", "critical_time_s", "protective_stops",
                  "contact_time_s", "mpc_latency_p50_ms", "mpc_latency_p99_ms", "mpc_steps", "mpc_fallbacks",
                  "mpc_stalls", "seen", "trial_file", "sim_time_s", "wall_time_s")

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign evaluates and how.

    Attributes:
        run: the training run's id (a folder under ``runs/``).
        objects: object classes to evaluate.
        trials: evaluation seeds per class (the same for every controller).
        controllers: "mpc" (the paper's shooting), "mpc-cem", "mpc-mppi", "baseline".
        name: campaign name (the id's prefix).
        workers: worker processes (0: all cores).
        tuning: the tuning protocol of both the baseline and the MPC.
        mpc: the MPC's configuration table before tuning (``cutlab.mpc.controller.MpcConfig`` keys).
        tune_mpc: tune ``K_a`` and the cost weights (else use ``mpc`` as given).
        tune_baseline: tune the baseline per class (else the data-collection default).
    """

    run: str
    objects: tuple[str, ...]
    trials: int = 5
    controllers: tuple[str, ...] = ("mpc", BASELINE)
    name: str = "eval"
    workers: int = 0
    tuning: TuningConfig = field(default_factory=TuningConfig)
    mpc: dict[str, Any] = field(default_factory=dict)
    tune_mpc: bool = True
    tune_baseline: bool = True
    rig_overrides: tuple[tuple[str, str], ...] = ()
    objects_files: tuple[str, ...] = ()

    def seeds(self) -> list[int]:
        return [EVAL_SEED_BASE + i for i in range(self.trials)]


def _check(cfg: CampaignConfig, home: Home) -> Path:
    from cutlab.mpc.controller import MpcConfig
    from cutlab.rig.config import RigConfig, apply_overrides
    from cutlab.rig.objects import get_object

    check_name(cfg.name, "campaign name")
    if cfg.trials < 1:
        raise InputError("--trials: must be at least 1")
    if not cfg.objects:
        raise InputError("--objects: name at least one object class")
    if not cfg.controllers:
        raise InputError("--controllers: name at least one controller")
    if cfg.tuning.candidates < 1 or cfg.tuning.seeds < 1:
        raise InputError("tuning: candidates and seeds must be at least 1")
    for name in cfg.objects:
        get_object(name, cfg.objects_files)
    apply_overrides(RigConfig(), dict(cfg.rig_overrides))
    MpcConfig.from_dict(cfg.mpc)
    run_dir = home.runs / check_name(cfg.run, "run id")
    if not (run_dir / "run.json").exists():
        raise InputError(f"{run_dir}: no such run (see `cutlab runs list`)")
    return run_dir


def seen_objects(home: Home, run_dir: Path) -> set[str]:
    """Classes in the run's training split (from the preprocessed manifest)."""
    doc = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    folder = home.root / doc["dataset"]["folder"]
    try:
        manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{folder}: the run's blocks are unreadable ({exc})") from None
    return {t["object"] for t in manifest["trials"].values() if t.get("split") in ("train", None)}


def protocol(cfg: CampaignConfig, run_doc: dict[str, Any]) -> dict[str, Any]:
    """Everything that decides a campaign's trials (its id is this document's hash)."""
    return {"run": cfg.run, "model_manifest": run_doc["dataset"]["manifest_sha256"],
            "objects": list(cfg.objects), "seeds": cfg.seeds(), "controllers": list(cfg.controllers),
            "tuning": {"candidates": cfg.tuning.candidates, "seeds": cfg.tuning.seed_list(),
                       "seed": cfg.tuning.seed, "baseline": cfg.tune_baseline, "mpc": cfg.tune_mpc},
            "mpc": cfg.mpc, "rig_overrides": [list(p) for p in cfg.rig_overrides],
            "objects_files": list(cfg.objects_files)}


def campaign_id(cfg: CampaignConfig, proto: dict[str, Any]) -> str:
    digest = hashlib.sha256(json.dumps(proto, sort_keys=True).encode()).hexdigest()
    return f"{cfg.name}-{digest[:10]}"


def trial_stem(obj: str, controller: str, seed: int) -> str:
    return f"{obj}-{controller}-s{seed}"


def spec_sha(spec: ControllerSpec) -> str:
    """Hash of what a controller is (name and parameters; not where its model lies)."""
    return hashlib.sha256(json.dumps([spec.name, spec.params], sort_keys=True).encode()).hexdigest()[:16]


def _row_done(row_path: Path, mcap: Path, sha: str) -> bool:
    """A trial is done when its log and row exist and the row is of this controller (a campaign
    resumed after its tuning changed redoes the trials of the controllers that changed)."""
    if not (row_path.exists() and mcap.exists()):
        return False
    try:
        return json.loads(row_path.read_text(encoding="utf-8")).get("controller_sha") == sha
    except ValueError:
        return False


def run_campaign(cfg: CampaignConfig, home: Home, progress: Progress | None = None) -> dict[str, Any]:
    """Tune, run the missing evaluation trials, then write results, report and recording.

    ``progress(phase, done, total)`` reports each phase (tuning, trials, report).
    """
    from cutlab.eval.report import write_report

    run_dir = _check(cfg, home)
    run_doc = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    mpc_names = [c for c in cfg.controllers if c in MPC_VARIANTS]
    model_dir = model_folder(run_dir) if mpc_names else None
    proto = protocol(cfg, run_doc)
    cid = campaign_id(cfg, proto)
    out = home.reports / cid
    trials_dir = out / "trials"
    trials_dir.mkdir(parents=True, exist_ok=True)
    seen = seen_objects(home, run_dir)
    tuning_cache = home.reports / "tuning"

    # -- tuning (cached across campaigns) --------------------------------------------------------
    tuned: dict[str, Any] = {}
    specs: dict[str, dict[str, ControllerSpec]] = {o: {} for o in cfg.objects}
    if BASELINE in cfg.controllers:
        if cfg.tune_baseline:
            table = tune_baseline(list(cfg.objects), cfg.tuning, tuning_cache, cfg.workers,
                                  cfg.rig_overrides, cfg.objects_files, progress)
            tuned["baseline"] = {o: _summary(d) for o, d in table.items()}
            for o in cfg.objects:
                specs[o][BASELINE] = ControllerSpec(BASELINE, table[o]["best"]["params"])
        else:
            for o in cfg.objects:
                specs[o][BASELINE] = ControllerSpec(BASELINE, {})
    for name in mpc_names:
        params = dict(cfg.mpc)
        if cfg.tune_mpc:
            tuning_objects = [o for o in cfg.objects if o in seen] or list(cfg.objects)
            model_id = f"{cfg.run}:{run_doc['dataset']['manifest_sha256']}"
            doc = tune_mpc(name, tuning_objects, model_dir, model_id, params, cfg.tuning, tuning_cache,
                           cfg.workers, cfg.rig_overrides, cfg.objects_files, progress)
            tuned[name] = _summary(doc)
            params = doc["best"]["params"]
        for o in cfg.objects:
            specs[o][name] = ControllerSpec(name, params, str(model_dir))

    chosen = {c: {o: specs[o][c].params for o in cfg.objects} for c in cfg.controllers}
    campaign = {"id": cid, "name": cfg.name, "run": cfg.run, "objects": list(cfg.objects),
                "seeds": cfg.seeds(), "controllers": list(cfg.controllers), "protocol": proto,
                "tuning": tuned, "controller_params": chosen,
                "seen": sorted(seen), "rig": _rig_doc(cfg), "versions": _versions()}
    write_text_atomic(out / "campaign.json", json.dumps(campaign, indent=2, default=float) + "\n")

    # -- evaluation trials (resumable) -----------------------------------------------------------
    jobs, total, sha_of = [], 0, {}
    for o in cfg.objects:
        for seed in cfg.seeds():
            for c in cfg.controllers:
                total += 1
                stem = trial_stem(o, c, seed)
                sha_of[stem] = spec_sha(specs[o][c])
                if _row_done(trials_dir / f"{stem}.json", trials_dir / f"{stem}.mcap", sha_of[stem]):
                    continue
                jobs.append(TrialJob(o, seed, specs[o][c], str(trials_dir / f"{stem}.mcap"),
                                     cfg.rig_overrides, cfg.objects_files, stem))
    done = total - len(jobs)
    if progress:
        progress("trials", done, total)

    def finished(row: dict[str, Any]) -> None:
        nonlocal done
        row["seen"] = row["object"] in seen
        row["trial_file"] = f"trials/{row['key']}.mcap"
        row["controller_sha"] = sha_of[row["key"]]
        write_text_atomic(trials_dir / f"{row['key']}.json", json.dumps(row, default=float) + "\n")
        done += 1
        if progress:
            progress("trials", done, total)

    run_jobs(jobs, cfg.workers, finished)

    # -- results, report, recording ------------------------------------------------------------
    rows = []
    for o in cfg.objects:
        for seed in cfg.seeds():
            for c in cfg.controllers:
                row = json.loads((trials_dir / f"{trial_stem(o, c, seed)}.json").read_text(encoding="utf-8"))
                rows.append(row)
    results = pd.DataFrame(rows)
    for col in RESULT_COLUMNS:
        if col not in results:
            results[col] = math.nan
    results = results[list(RESULT_COLUMNS)]
    results["cut_time_s"] = results["cut_time_s"].astype(float)
    buf = results.to_parquet(index=False)
    write_bytes_atomic(out / "results.parquet", buf)
    if progress:
        progress("report", 0, 2)
    report = write_report(out, results, campaign, baseline=BASELINE,
                          primary=next(iter(mpc_names), cfg.controllers[0]))
    if progress:
        progress("report", 1, 2)
    rrd = write_campaign_recording(out, results)
    if progress:
        progress("report", 2, 2)
    return {"campaign": cid, "folder": str(out), "trials": total, "ran": len(jobs),
            "skipped": total - len(jobs), "results": str(out / "results.parquet"),
            "report_md": report["markdown"], "report_html": report["html"], "recording": str(rrd),
            "faster": report["faster"], "summary": _table(results)}


def write_campaign_recording(out: Path, results: pd.DataFrame) -> Path:
    """``campaign.rrd``: every trial of the results, with its MPC plans where it has them."""
    from cutlab.eval.jobs import sidecar_path
    from cutlab.viz.recording import TrialEntry, write_recording

    entries = []
    for r in results.itertuples():
        mcap = out / r.trial_file
        side = sidecar_path(mcap)
        entries.append(TrialEntry(label=f"{r.object}/{r.controller}/s{r.seed}", mcap=mcap,
                                  sidecar=side if side.exists() else None))
    return write_recording(out / "campaign.rrd", entries, recording_name=out.name)


def _summary(doc: dict[str, Any]) -> dict[str, Any]:
    best, default = doc["best"], doc["default"]
    return {"params": best["params"], "candidate": best["candidate"], "completed": best["completed"],
            "trials": best["trials"], "depth_fraction": best["depth_fraction"],
            "mean_rate_mm_s": best["mean_rate_mm_s"], "default_completed": default["completed"],
            "default_mean_rate_mm_s": default["mean_rate_mm_s"], "objects": doc["objects"],
            "seeds": doc["seeds"], "candidates": len(doc["candidates"])}


def _rig_doc(cfg: CampaignConfig) -> dict[str, Any]:
    from cutlab.rig.config import RigConfig, apply_overrides

    return apply_overrides(RigConfig(), dict(cfg.rig_overrides)).to_dict()


def _versions() -> dict[str, str]:
    import mujoco
    import torch

    return {"cutlab": __version__, "torch": torch.__version__, "mujoco": mujoco.__version__}


def _table(results: pd.DataFrame) -> list[dict[str, Any]]:
    g = results.groupby(["object", "controller"], sort=False)
    t = g.agg(trials=("seed", "size"), completed=("completed", "sum"),
              rate_mean=("cutting_rate_mm_s", "mean"), rate_std=("cutting_rate_mm_s", "std"),
              latency_p99_ms=("mpc_latency_p99_ms", "median")).reset_index()
    return json.loads(t.to_json(orient="records"))
