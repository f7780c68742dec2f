"""``cutlab calibrate``: replay a dataset version's real runs, fit, report, write TOML.

One class: its own factors are fitted (the rig-wide ones stay at ``RigConfig``'s values unless
``fit_rig``). Several classes: the rig-wide factors and each class's factors are fitted jointly
(:mod:`cutlab.calibrate.fit`), and with ``transfer`` each class alone is fitted too and the
rig-wide factors it teaches are checked on the other classes' held-out runs
(leave-one-class-out).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cutlab import __version__
from cutlab.atomic import remove_dead_temporaries
from cutlab.calibrate.document import CalibrationDoc, ClassResult, Medians, RunGain, RunRatios, Transfer
from cutlab.calibrate.fit import (
    RIG_BOUND,
    RIG_FACTORS,
    ClassRuns,
    FitResult,
    Problem,
    evaluate,
    fit,
    split_runs,
)
from cutlab.calibrate.rig_replay import METRICS, STARTS, RealRun, real_run
from cutlab.calibrate.spread import bootstrap
from cutlab.calibrate.toml import object_toml, rig_toml
from cutlab.config import LATER, ConfigError, digest
from cutlab.errors import InputError
from cutlab.gains import GainSource, gain_conflict
from cutlab.parallel import Backend
from cutlab.rig.config import RigConfig
from cutlab.rig.objects import Calibration, ObjectClass, get_object
from cutlab.store.datasets import resolve_version
from cutlab.store.trials import TrialStore


@dataclass(frozen=True)
class CalibrateConfig:
    """What to calibrate.

    Attributes:
        dataset: dataset version ``NAME@vK`` holding the real runs.
        objects: classes to fit (their priors from ``objects_files`` or the built-ins).
        runs: only these runs (by source name, e.g. ``12_05/25``), taken as the one class of
            ``objects`` whatever the catalog says (for runs without a description).
        gain: the K_a of the replays: identified from the logs (default) or described.
        fit_rig: fit the rig-wide factors too (None: when there are several classes).
        rig_factors: which of :data:`RIG_FACTORS` that fit frees (the others keep ``rig``'s).
        transfer: also fit each class alone and check its rig-wide factors on the others.
        rig_bound: bound of each rig-wide factor, a multiplier either way of ``rig``'s value
            (default x6; a wider one shows where an optimum that sits at the bound lands).
        rig: the rig the replays run on; rig-wide factors multiply its values.
    """

    dataset: str
    objects: tuple[str, ...]
    fit_fraction: float = 0.6
    seed: int = 0
    budget: int = 60
    check_only: bool = False
    out: Path | None = None  # folder of the fitted TOMLs; default the report folder
    report_dir: Path | None = None  # default <home>/reports/calibrate-<objects>-<name>-v<k>-s<seed>-<hash>
    backend: Backend = field(default_factory=Backend)  # where the fit's replays run
    objects_files: tuple[str, ...] = ()
    runs: tuple[str, ...] = ()
    gain: GainSource = "identified"
    # How each replay starts (cutlab.calibrate.rig_replay.STARTS): just in contact (the fits of
    # docs/calibration.md) or pressed to the log's starting force.
    start: str = field(default="contact", metadata=LATER)
    fit_rig: bool | None = None
    transfer: bool = False
    rig_factors: tuple[str, ...] = RIG_FACTORS  # which rig-wide factors a rig fit frees
    rig_bound: float = field(default=RIG_BOUND, metadata=LATER)
    rig: RigConfig = field(default_factory=RigConfig)  # the rig the fit starts from


def load_runs(store: TrialStore, ref: str, object_name: str, runs: tuple[str, ...] = (),
              gain: GainSource = "identified", start: str = "contact"
              ) -> tuple[str, list[RealRun], list[str]]:
    """The version's real runs of the class (or the named runs) that can be replayed, and the
    skipped ones with their reasons."""
    from cutlab.logs.trial_mcap import read_log

    name, version = resolve_version(store, ref)
    ids = store.catalog.version_trials(name, version)
    rows = [r for r in (store.catalog.trial(t) for t in ids) if r is not None and r.source == "real"]
    if runs:
        missing = sorted(set(runs) - {r.source_name for r in rows})
        if missing:
            raise InputError(f"{name}@v{version} has no real run {', '.join(missing)}")
        rows = [r for r in rows if r.source_name in runs]
    else:
        rows = [r for r in rows if r.object == object_name]
    if not rows:
        raise InputError(f"{name}@v{version} has no real runs of '{object_name}'")
    out, skipped = [], []
    for r in sorted(rows, key=lambda r: r.source_name):
        try:
            out.append(real_run(read_log(store.path_of(r.id)), r.source_name, gain, start))
        except InputError as exc:
            skipped.append(f"{r.source_name}: {exc}")
    if not out:
        raise InputError(f"{name}@v{version}: no replayable '{object_name}' runs ({'; '.join(skipped)})")
    return f"{name}@v{version}", out, skipped


def _medians(rows: list[RunRatios], split: str | None = None) -> Medians:
    sel = [r for r in rows if split is None or r.split == split]
    return {k: float(np.median([getattr(r, f"{k}_ratio") for r in sel])) if sel else float("nan")
            for k in METRICS}


def _rows(cls: ObjectClass, runs: list[RealRun], split: dict[str, str], seed: int,
          config: RigConfig) -> list[RunRatios]:
    _, comps = evaluate(cls, runs, seed, config)
    return [RunRatios(
        run=run.run, object=cls.name, split=split[run.run],
        **{f"{k}_ratio": c[f"{k}_ratio"] for k in METRICS},
        rms_fz_n=c["rms_fz"], rms_fy_n=c["rms_fy"],
        real_fy_asymmetry=c["real_fy_asymmetry"], sim_fy_asymmetry=c["sim_fy_asymmetry"],
        real={k: c[f"real_{k}"] for k in METRICS}, sim={k: c[f"sim_{k}"] for k in METRICS},
    ) for run, c in zip(runs, comps, strict=True)]


def _gain(run: RealRun, object_name: str) -> RunGain:
    c = run.controller
    conflict = gain_conflict(c)
    return RunGain(run.run, object_name, c.gain_source, c.k_a, c.k_a_identified, c.k_a_described, c.r2_y,
                   c.tracking, f"run {run.run}: {conflict}" if conflict else None)


def _check(cfg: CalibrateConfig) -> None:
    if cfg.gain not in ("identified", "described"):
        raise ConfigError("calibrate.gain", f" = {cfg.gain!r}: expected identified or described")
    if cfg.start not in STARTS:
        raise ConfigError("calibrate.start", f" = {cfg.start!r}: expected one of {', '.join(STARTS)}")
    if not (math.isfinite(cfg.rig_bound) and cfg.rig_bound > 1.0):
        raise ConfigError("calibrate.rig_bound", f" = {cfg.rig_bound!r}: expected a factor above 1")
    if not cfg.objects:
        raise InputError("calibrate: name at least one object class")
    if len(set(cfg.objects)) != len(cfg.objects):
        raise InputError(f"calibrate: an object class is named twice ({', '.join(cfg.objects)})")
    if cfg.runs and len(cfg.objects) != 1:
        raise InputError("calibrate: selected runs are calibrated as one class (name one object)")
    if not 0.0 < cfg.fit_fraction < 1.0:
        raise InputError(f"fit fraction {cfg.fit_fraction:g}: must lie strictly between 0 and 1")
    if cfg.out is not None and (cfg.out.suffix == ".toml" or cfg.out.is_file()):
        raise InputError(f"{cfg.out}: the output is a folder (one fitted <object>.toml per class), "
                         "not a file")
    if cfg.budget < 1:
        raise InputError(f"budget {cfg.budget}: must be at least 1")
    unknown = sorted(set(cfg.rig_factors) - set(RIG_FACTORS))
    if unknown or not cfg.rig_factors:
        raise InputError(f"rig factors {', '.join(unknown) or '(none)'}: "
                         f"expected some of {', '.join(RIG_FACTORS)}")
    if cfg.transfer and len(cfg.objects) < 2:
        raise InputError("calibrate: leave-one-class-out transfer needs at least two classes")


def settings_hash(cfg: CalibrateConfig, ref: str, priors: dict[str, ObjectClass]) -> str:
    """8 hex digits of what decides a calibration's result: its settings (the dataset version
    resolved; where it writes and runs left out) and its priors' values (not their files' paths).
    The default report folder carries it, so that a calibration with other settings (a check-only
    after a fit, other priors, another bound) gets a folder of its own instead of replacing the
    last one's report and fitted files; the same settings again land in the same folder."""
    settings = dataclasses.replace(cfg, dataset=ref, out=None, report_dir=None, backend=Backend(),
                                   objects_files=())
    values = {name: {k: v for k, v in prior.to_dict(origins=False).items() if k != "source_file"}
              for name, prior in priors.items()}
    return digest({"settings": settings, "priors": values})[:8]


def calibrate(store: TrialStore, cfg: CalibrateConfig,
              progress: Callable[[int, int, float], None] | None = None) -> CalibrationDoc:
    """Replay, fit (unless check-only), compare on fit and held-out runs, write TOML and report."""
    from cutlab.calibrate.report import write_report

    _check(cfg)
    fit_rig = (len(cfg.objects) > 1) if cfg.fit_rig is None else cfg.fit_rig
    config = cfg.rig
    priors: dict[str, ObjectClass] = {}
    runs: dict[str, dict[str, RealRun]] = {}
    splits: dict[str, tuple[list[str], list[str]]] = {}
    skipped: dict[str, list[str]] = {}
    ref = cfg.dataset
    for name in cfg.objects:
        priors[name] = get_object(name, cfg.objects_files)
        ref, found, skipped[name] = load_runs(store, cfg.dataset, name, cfg.runs, cfg.gain, cfg.start)
        runs[name] = {r.run: r for r in found}
        ids = sorted(runs[name])
        if cfg.check_only:
            splits[name] = ([], ids)
        elif len(ids) < 2:
            raise InputError(f"{ref}: fitting needs at least 2 runs of '{name}' (has {len(ids)})")
        else:
            splits[name] = split_runs(ids, cfg.fit_fraction, cfg.seed)
    gains = [_gain(r, name) for name in cfg.objects for r in runs[name].values()]
    report_dir = cfg.report_dir or store.home.reports / (
        f"calibrate-{'-'.join(cfg.objects)}-{ref.replace('@', '-')}-s{cfg.seed}"
        f"-{settings_hash(cfg, ref, priors)}")
    report_dir.mkdir(parents=True, exist_ok=True)
    out_dir = cfg.out or report_dir
    for folder in {report_dir, Path(out_dir)}:  # what a killed calibration left half-written
        remove_dead_temporaries(folder, recursive=True)

    fitted, fitted_config = dict(priors), config
    result: FitResult | None = None
    problem: Problem | None = None
    if not cfg.check_only:
        fit_sets = {n: ClassRuns(priors[n], tuple(runs[n][r] for r in splits[n][0])) for n in cfg.objects}
        problem = Problem(fit_sets, cfg.rig_factors if fit_rig else (), config, cfg.seed, cfg.rig_bound)
        result = fit(problem, cfg.budget, cfg.backend, progress)
        fitted_config, fitted = problem.fitted(result.x)

    rows: list[RunRatios] = []
    classes: dict[str, ClassResult] = {}
    for name in cfg.objects:
        fit_ids, check_ids = splits[name]
        split = {**dict.fromkeys(fit_ids, "fit"), **dict.fromkeys(check_ids, "check")}
        every = [runs[name][r] for r in sorted(runs[name])]
        mine = _rows(fitted[name], every, split, cfg.seed, fitted_config)
        rows += mine
        if result is None:
            classes[name] = ClassResult(fit_ids, check_ids, skipped[name], _medians(mine, "check"))
            continue
        prior_rows = _rows(priors[name], [runs[name][r] for r in check_ids], split, cfg.seed, config)
        _, per = problem.split(result.x)  # type: ignore[union-attr]
        classes[name] = ClassResult(
            fit_ids, check_ids, skipped[name], _medians(mine, "check"), _medians(mine, "fit"),
            _medians(prior_rows, "check"),
            dict(zip(priors[name].material_parameters(), np.exp(per[name]).tolist(), strict=True)))

    doc = CalibrationDoc(
        mode="check-only" if cfg.check_only else "fit", dataset=ref, seed=cfg.seed, gain=cfg.gain,
        fit_rig=fit_rig and not cfg.check_only, classes=classes, runs=rows, gains=gains,
        cutlab_version=__version__)
    if result is not None and problem is not None:
        ensemble = bootstrap(result, problem, cfg.seed)
        rig, _ = problem.split(result.x)
        doc = doc.replace(loss=result.loss, prior_loss=result.prior_loss, evaluations=result.evaluations,
                          spread=ensemble.spread)
        if fit_rig:
            doc = doc.replace(rig_factors=rig, rig_values={k: getattr(fitted_config, k) for k in rig},
                              rig_bound=cfg.rig_bound)
        new_classes = {}
        for name in cfg.objects:
            params, samples = ensemble.class_samples(problem, result.x, name)
            source = f"bootstrap of `cutlab calibrate` on {ref}, seed {cfg.seed} ({len(samples)} members)"
            path = out_dir / f"{name}.toml"
            cal = Calibration(params, tuple(tuple(s) for s in samples), source)
            object_toml(path, dataclasses.replace(fitted[name], calibration=cal), doc)
            new_classes[name] = dataclasses.replace(classes[name], toml=str(path))
        doc = doc.replace(classes=new_classes)
        if fit_rig:
            doc = doc.replace(rig_toml=str(rig_toml(out_dir / "rig-factors.toml", fitted_config, doc)))
        if cfg.transfer:
            doc = doc.replace(transfer=_transfer(problem, priors, runs, splits, config, cfg))
    doc = doc.replace(report=str(write_report(report_dir, doc, fitted, priors, runs, fitted_config, config)))
    doc.save(report_dir)
    return doc


def _transfer(problem: Problem, priors: dict[str, ObjectClass], runs: dict[str, dict[str, RealRun]],
              splits: dict[str, tuple[list[str], list[str]]], config: RigConfig, cfg: CalibrateConfig
              ) -> list[Transfer]:
    """Leave-one-class-out: fit rig-wide and own factors on one class, check the others' held-out
    runs with only those rig-wide factors (their own values stay at the prior)."""
    out = []
    for name in cfg.objects:
        alone = Problem({name: problem.classes[name]}, cfg.rig_factors, config, cfg.seed, cfg.rig_bound)
        res = fit(alone, cfg.budget, cfg.backend)
        rig, _ = alone.split(res.x)
        rig_config, _ = alone.fitted(res.x)
        for other in cfg.objects:
            if other == name:
                continue
            check = splits[other][1]
            split = dict.fromkeys(check, "check")
            rows = _rows(priors[other], [runs[other][r] for r in check], split, cfg.seed, rig_config)
            out.append(Transfer(name, other, rig, _medians(rows, "check")))
    return out


__all__ = ["CalibrateConfig", "CalibrationDoc", "ClassResult", "RunGain", "RunRatios", "Transfer",
           "calibrate", "load_runs"]
