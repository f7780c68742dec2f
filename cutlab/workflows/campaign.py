"""The evaluation campaign (``cutlab eval``): tune, run the missing trials, write results, report
and recording to ``reports/<campaign-id>/``.

Every controller sees the same instance seeds (paired); the baseline is tuned per class and the MPC
once for all classes, on tuning seeds kept apart from the evaluation seeds (:mod:`cutlab.eval.tuning`).
The campaign id is a hash of the protocol (:mod:`cutlab.eval.protocol`), so running the same command
again resumes it: a trial whose results row exists is not redone (its log is written before its row,
each atomically).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from cutlab.atomic import one_writer, remove_dead_temporaries, write_bytes_atomic, write_text_atomic
from cutlab.config import ConfigError
from cutlab.eval.jobs import JobRow, TrialJob, run_jobs
from cutlab.eval.protocol import (
    RECORDING,
    RESULT_COLUMNS,
    RESULTS,
    TRIALS,
    CampaignConfig,
    CampaignDoc,
    CampaignResult,
    CampaignTuning,
    Protocol,
    campaign_id,
    check_campaign,
    input_warnings,
    protocol,
    seen_objects,
    summary_table,
    trial_stem,
)
from cutlab.eval.spaces import BASELINE_SPACE, MPC_SPACE, Space, push_space
from cutlab.eval.specs import (
    BASELINE,
    BASELINE_BOUNDED,
    FIXED,
    LEARNED,
    MPC_VARIANTS,
    PUSH,
    ControllerConfig,
    ControllerSpec,
)
from cutlab.eval.tuning import Search, TuningRun, tune
from cutlab.model.arx import LinearArx, fit_arx
from cutlab.model.package import ModelPackage, package_folder
from cutlab.model.runs import RunDoc
from cutlab.paths import Home, sidecar_path
from cutlab.progress import Progress, tell
from cutlab.rig.controllers import FixedTrajectoryConfig
from cutlab.rig.push import PushConfig
from cutlab.versions import library_versions
from cutlab.workflows.tracking import TrackedRun, TrackingConfig, track_campaign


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


def tuning_classes(cfg: CampaignConfig, seen: set[str]) -> tuple[str, ...]:
    """The classes the planned controllers (the MPC variants, the push) are tuned on: the evaluated
    classes the runs were trained on, or, with none of those, every class they were trained on; never
    a class evaluated as unseen."""
    picked = tuple(o for o in cfg.objects if o in seen) or tuple(sorted(seen))
    if not picked:
        raise ConfigError("campaign.runs", ": the runs' blocks name no training class to tune the MPC on")
    return picked


def _arx(home: Home, run: RunDoc, model_dir: str) -> LinearArx:
    """The linear ARX of ``mpc-arx``: fitted on the run's own training split, normalised with its
    model package's statistics (as ``cutlab runs evaluate``'s "linear" row)."""
    stats = ModelPackage.load(Path(model_dir)).stats
    return fit_arx(run.blocks_folder(home), run.dataset.fold, stats.mean(), stats.std())


def _held(searches: list[Search], hold: tuple[str, ...]) -> list[Search]:
    """The searches less their held parameters; a search with none left is not run (its controller
    keeps its configuration before tuning)."""
    out = [dataclasses.replace(s, space=s.space.without(hold)) for s in searches]
    return [s for s in out if s.space.params]


def check_hold(hold: tuple[str, ...], spaces: list[Space]) -> None:
    """Refuse a held parameter that no search of the campaign tunes (a typo would hold nothing)."""
    known = sorted({k for sp in spaces for k in sp.param_keys()})
    for key in hold:
        if key not in known:
            raise ConfigError("tuning.hold", f": {key!r} is tuned by none of the campaign's controllers "
                              f"(tuned: {', '.join(known)})")


def _tune(cfg: CampaignConfig, home: Home, run_dirs: list[Path], runs: list[RunDoc], seen: set[str],
          progress: Progress | None) -> tuple[Specs, CampaignTuning]:
    """Per object and unit the spec to evaluate, and the tuning summaries: the baselines per class,
    each MPC unit (each run's model on its own) and the push once, on the training classes; tuning is
    cached under ``reports/tuning/`` across campaigns."""
    trun = TuningRun(home.reports / "tuning", cfg.backend, cfg.rig, cfg.objects_files)
    training = tuning_classes(cfg, seen)
    fixed: list[Search] = []
    bases: dict[str, ControllerConfig] = {}
    for kind in (c for c in FIXED if c in cfg.controllers):
        base = FixedTrajectoryConfig(force_bound=cfg.mpc.force_bound if kind == BASELINE_BOUNDED else 0.0)
        bases[kind] = base
        fixed += [Search(kind, f"{kind}.{o}", BASELINE_SPACE, base, (o,), {"object": o}, stream=1)
                  for o in cfg.objects]
    planned: list[Search] = []
    model_dirs = [str(package_folder(d)) for d in run_dirs]
    arx = {u.model: _arx(home, runs[u.model], model_dirs[u.model]) for u in cfg.units()
           if MPC_VARIANTS.get(u.controller, ("", ""))[1] == "arx" and u.model is not None}
    for unit in cfg.units():
        if unit.controller in MPC_VARIANTS:
            spec = ControllerSpec.of(unit.controller, cfg.mpc, model_dirs[unit.model],  # type: ignore[index]
                                     arx.get(unit.model), tuple(model_dirs[1:]))
            bases[unit.key] = spec.config
            models = [runs[unit.model], *(runs[1:] if spec.ensemble else [])]  # type: ignore[index]
            model_id = ",".join(f"{r.run_id}:{r.dataset.manifest_sha256}" for r in models)
            planned.append(Search(unit.controller, unit.key, MPC_SPACE, spec.config, training,
                                  {"model": model_id}, spec.model_dir, stream=2, arx=spec.arx,
                                  ensemble=spec.ensemble))
        elif unit.controller == PUSH:
            base = PushConfig(force_bound=cfg.mpc.force_bound, block=runs[0].dataset.block_size,
                              contact_force=cfg.mpc.contact_force, touch_force=cfg.mpc.touch_force,
                              k_a=cfg.mpc.k_a, kp_x=cfg.mpc.kp_x)
            bases[PUSH] = base
            planned.append(Search(PUSH, PUSH, push_space(cfg.mpc.force_bound), base, training,
                                  {"control_rate": str(cfg.rig.control_rate)}, stream=3))
    check_hold(cfg.tuning.hold, [s.space for s in fixed + planned])
    fixed, planned = _held(fixed, cfg.tuning.hold), _held(planned, cfg.tuning.hold)
    docs = tune("tuning baseline", fixed, cfg.tuning, trun, progress) if cfg.tune_baseline and fixed else {}
    docs.update(tune("tuning mpc", planned, cfg.tuning, trun, progress) if cfg.tune_mpc and planned else {})
    best = {group: d.best.params for group, d in docs.items()}
    specs: Specs = {o: {} for o in cfg.objects}
    for o in cfg.objects:
        for unit in cfg.units():
            if unit.controller in FIXED:
                config = best.get(f"{unit.controller}.{o}", bases[unit.controller])
            else:
                config = best.get(unit.key, bases[unit.key])
            model = model_dirs[unit.model] if unit.model is not None else None
            specs[o][unit.key] = ControllerSpec.of(unit.controller, config, model, arx.get(unit.model),
                                                   tuple(model_dirs[1:]))
    summaries = {g: d.summary() for g, d in docs.items()}
    tuning = CampaignTuning(
        baseline={g.split(".", 1)[1]: v for g, v in summaries.items() if g.startswith(f"{BASELINE}.")},
        bounded={g.split(".", 1)[1]: v for g, v in summaries.items() if g.startswith(f"{BASELINE_BOUNDED}.")},
        mpc={g: v for g, v in summaries.items() if g in {u.key for u in cfg.units()
                                                          if u.controller in MPC_VARIANTS}},
        push={g: v for g, v in summaries.items() if g == PUSH})
    return specs, tuning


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

    ``progress(phase, done, total)`` reports each phase (tuning, trials, report). No ``objects``:
    every built-in class.

    Example (``home`` a home with the trained run ``run``)::

        >>> from cutlab.eval.protocol import CampaignConfig
        >>> from cutlab.parallel import Backend
        >>> from cutlab.rig.config import RigConfig
        >>> cfg = CampaignConfig(runs=(run,), objects=("cake",), trials=1, controllers=("baseline",),
        ...                      tune_baseline=False, backend=Backend(workers=1),
        ...                      rig=RigConfig(time_limit=2.0))
        >>> result = run_campaign(cfg, home)
        >>> result.ran, [(r.object, r.controller, r.trials) for r in result.summary]
        (1, [('cake', 'baseline', 1)])
        >>> result.report_html.name, result.recording.name
        ('report.html', 'campaign.rrd')
    """
    if not cfg.objects:
        from cutlab.rig.objects import builtin_objects

        cfg = dataclasses.replace(cfg, objects=tuple(builtin_objects()))
    run_dirs = check_campaign(cfg, home)
    # The runs by their whole ids (a prefix names one, resolve_prefix): the protocol and the campaign's
    # id must not depend on how the user spelt them.
    cfg = dataclasses.replace(cfg, runs=tuple(d.name for d in run_dirs))
    runs = [RunDoc.load(d) for d in run_dirs]
    proto = protocol(cfg, runs)
    cid = campaign_id(cfg, proto)
    out = home.reports / cid
    seen = seen_objects(home, runs[0])
    for other in runs[1:]:
        if seen_objects(home, other) != seen:
            raise ConfigError("campaign.runs", f": {other.run_id} was trained on other classes than "
                              f"{runs[0].run_id}; a campaign's runs share their seen classes")
    with _no_empty_folder_on_failure(out), one_writer(out, "this campaign"):  # one eval at a time
        specs, tuning = _tune(cfg, home, run_dirs, runs, seen, progress)
        return _run_trials_and_report(cfg, out, cid, proto, run_dirs, runs, specs, seen, tuning, progress)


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
                           tuning: CampaignTuning,
                           progress: Progress | None) -> CampaignResult:
    """The campaign after tuning: its document, the missing trials, results, report, recording."""
    from cutlab.eval.report import ReportCampaign, write_report
    from cutlab.eval.report.model_section import model_quality

    trials_dir = out / TRIALS
    campaign = CampaignDoc(
        id=cid, name=cfg.name, runs=cfg.runs, objects=cfg.objects, seeds=tuple(cfg.seeds()),
        controllers=cfg.controllers, protocol=proto, tuning=tuning,
        controller_params={u.key: {o: specs[o][u.key].params() for o in cfg.objects} for u in cfg.units()},
        seen=tuple(sorted(seen)), rig=cfg.rig, versions=library_versions("torch", "mujoco"))
    campaign.save(out)
    total, ran = _run_trials(cfg, specs, trials_dir, seen, progress)
    results = _results(cfg, trials_dir, cid)
    write_bytes_atomic(out / RESULTS, results.to_parquet(index=False))
    tell(progress, "report", 0, 2)
    mpc_names = [c for c in cfg.controllers if c in LEARNED] + [c for c in cfg.controllers
                                                                if c in MPC_VARIANTS and c not in LEARNED]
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


@dataclass(frozen=True)
class CampaignOutcome:
    """``cutlab eval``'s result: the campaign, and where tracking put it (None: tracking off)."""

    campaign: CampaignResult
    tracked: TrackedRun | None = None


def evaluate_campaign(cfg: CampaignConfig, home: Home, progress: Progress | None = None,
                      tracking: TrackingConfig | None = None) -> CampaignOutcome:
    """:func:`run_campaign`, then the campaign tracked (MLflow) as ``tracking`` says."""
    result = run_campaign(cfg, home, progress)
    return CampaignOutcome(result, track_campaign(home, result.folder, tracking or TrackingConfig()))
