"""Training runs ``runs/<run-id>/``: ``run.json`` (:class:`RunDoc`) and the run's lifecycle
(created -> running -> done, or interrupted and resumed).

``run.json`` holds the configuration, the blocks it trains on (dataset version, preprocessing folder
and manifest hash), the seed, per-stage results, the code and library versions, host and command.
"""

from __future__ import annotations

import os
import platform
import sys
from dataclasses import dataclass
from pathlib import Path

from cutlab.config import ConfigError
from cutlab.documents import Document
from cutlab.errors import InputError
from cutlab.model.stages import RunConfig
from cutlab.paths import Home, check_name, parse_ref
from cutlab.preprocess.manifest import Manifest
from cutlab.timestamps import id_stamp, utc_now
from cutlab.versions import library_versions

FORMAT = 1
#: Status of a run and of each stage.
CREATED, PENDING, RUNNING, DONE, INTERRUPTED = "created", "pending", "running", "done", "interrupted"


@dataclass(frozen=True)
class RunDataset:
    """The blocks a run trains on: version, preprocessing folder (relative to the home), its manifest's
    sha256 (the run refuses a changed folder), and the block layout; ``fold`` for a fold run."""

    ref: str
    pre: str
    folder: str
    manifest_sha256: str
    block_size: int
    rate_hz: float
    input: str
    fold: int | None = None


@dataclass(frozen=True)
class StageRecord:
    """A stage's status and, once done, its result (``run``: a fold's folder in a cross-validation)."""

    status: str
    epochs: int | None = None
    best_epoch: int | None = None
    best_val: float | None = None  # best validation MSE (normalised units)
    seconds: float | None = None
    train_windows: int | None = None
    val_windows: int | None = None
    run: str | None = None


@dataclass(frozen=True)
class EvaluationRef:
    """Where a run's evaluation lies (``evaluation.json``, its plot) and what it covered."""

    file: str
    plot: str
    split: str
    horizon: int
    windows: int
    fold: int | None = None


@dataclass(frozen=True)
class CvRef:
    file: str
    folds_evaluated: int


@dataclass(frozen=True)
class RunDoc(Document):
    """``run.json``."""

    FILE = "run.json"
    FORMAT = FORMAT

    run_id: str
    status: str
    created: str
    updated: str
    dataset: RunDataset
    config: RunConfig
    seed: int
    stages_requested: tuple[str, ...]
    stages: dict[str, StageRecord]
    code_version: str
    versions: dict[str, str]
    host: str
    command: tuple[str, ...] = ()
    kind: str | None = None  # "cv" for a cross-validation run
    folds: int | None = None
    holdout: str | None = None
    fold_runs: tuple[str, ...] | None = None
    cv_parent: str | None = None
    cv: CvRef | None = None
    evaluation: EvaluationRef | None = None
    parent: str | None = None  # the run whose model the weights start from (a warm start)
    format: int = FORMAT

    def with_status(self, status: str, **changes: object) -> RunDoc:
        return self.replace(status=status, updated=utc_now(), **changes)

    def with_stage(self, stage: str, record: StageRecord) -> RunDoc:
        return self.replace(stages={**self.stages, stage: record}, updated=utc_now())

    def ordered_stages(self) -> list[tuple[str, StageRecord]]:
        """The stages in training order (ae, single, full): run.json's keys are sorted."""
        order = ("ae", "single", "full")
        return sorted(self.stages.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else 99)

    def best_val(self) -> dict[str, float | None]:
        return {s: d.best_val for s, d in self.ordered_stages()}

    def blocks_folder(self, home: Home) -> Path:
        return home.root / self.dataset.folder


def _rel(home: Home, path: Path) -> str:
    try:
        return Path(os.path.relpath(path.resolve(), home.root.resolve())).as_posix()
    except ValueError:
        raise InputError(f"{path}: not under the home folder") from None


def run_dir_of(home: Home, run: str) -> Path:
    """The folder of run ``run``: its id or a prefix of exactly one (resolve_prefix); an unknown or
    ambiguous one is an InputError listing the candidates."""
    from cutlab.paths import resolve_prefix

    d = home.runs / check_name(run, "run id")
    if RunDoc.exists_in(d):
        return d
    return home.runs / resolve_prefix("run", run, [p.name for p in run_dirs(home)], f"under {home.runs}")


def run_dirs(home: Home) -> list[Path]:
    """Every run folder under ``runs/`` (those with a run.json), sorted by id."""
    return sorted(p for p in home.runs.glob("*") if RunDoc.exists_in(p)) if home.runs.exists() else []


def new_run_dir(home: Home, base: str) -> Path:
    """A new, empty ``runs/<base>-<UTC stamp>[-k]/``; the id must itself be a valid name (at most 64
    characters), so a name too long for its stamp is refused here, not by every later command."""
    base = check_name(base, "run name")
    stamp = id_stamp()
    room = 64 - len(stamp) - 1 - 3  # "-<stamp>", and "-k" for a second run in the same second
    if len(base) > room:
        raise InputError(f"run name {base!r}: at most {room} characters (the run id adds '-{stamp}')")
    run_id = f"{base}-{stamp}"
    k = 1
    while (home.runs / run_id).exists():
        k += 1
        run_id = f"{base}-{stamp}-{k}"
    run_dir = home.runs / run_id
    run_dir.mkdir(parents=True)
    return run_dir


def new_run_doc(home: Home, run_id: str, folder: Path, manifest: Manifest, config: RunConfig,
                stages: tuple[str, ...], fold: int | None = None) -> RunDoc:
    now = utc_now()
    return RunDoc(
        run_id=run_id, status=CREATED, created=now, updated=now,
        dataset=RunDataset(ref=manifest.dataset, pre=folder.name, folder=_rel(home, folder),
                           manifest_sha256=Manifest.file_sha256(folder), block_size=manifest.block_size,
                           rate_hz=manifest.config.rate_hz, input=manifest.config.input, fold=fold),
        config=config, seed=config.train.seed, stages_requested=tuple(stages),
        stages={s: StageRecord(PENDING) for s in stages}, code_version=library_versions()["cutlab"],
        versions=library_versions("python", "torch", "numpy", "pyarrow", "scikit-learn"),
        host=platform.node(), command=(Path(sys.argv[0]).name, *sys.argv[1:]) if sys.argv else ())


def check_parent(home: Home, parent: str, config: RunConfig) -> None:
    """Raise unless ``parent`` is a finished run whose model table is ``config``'s (a warm start)."""
    from cutlab.model.package import ModelPackage, package_path

    parent_doc = RunDoc.load(run_dir_of(home, parent))
    if parent_doc.config.model != config.model:
        raise InputError(f"run {parent}: another architecture; a warm start needs the same model table")
    if not ModelPackage.exists_in(package_path(run_dir_of(home, parent))):
        raise InputError(f"run {parent}: no model package to start from (is it finished?)")


def create_run(home: Home, folder: Path, config: RunConfig, stages: tuple[str, ...],
               name: str | None = None, parent: str | None = None) -> Path:
    """A new ``runs/<run-id>/`` on the blocks in ``folder``, with its run.json (nothing trained yet);
    with ``parent`` (a finished run of the same architecture) training starts from its model's
    weights instead of the seed's initialisation."""
    manifest = Manifest.load(folder)
    if manifest.k_folds is not None:
        raise ConfigError("train.cv", f" is off and {manifest.dataset} {folder.name} is a k-fold "
                          "preprocessing: turn it on (one model per fold), or preprocess with a "
                          "train/val split")
    for split in ("train", "val"):
        if split not in manifest.splits:
            raise InputError(f"{manifest.dataset} {folder.name}: no {split!r} split (preprocess with a "
                             "split that gives one)")
    if parent is not None:
        check_parent(home, parent, config)
    run_dir = new_run_dir(home, name or parse_ref(manifest.dataset).name)
    new_run_doc(home, run_dir.name, folder, manifest, config, stages).replace(parent=parent).save(run_dir)
    return run_dir


def find_run(home: Home, manifest_sha256: str, config: RunConfig, parent: str | None = None) -> Path | None:
    """A run on these blocks with this configuration (and warm start): a finished one first, else an
    interrupted one."""
    found = []
    for d in run_dirs(home):
        try:
            doc = RunDoc.load(d)
        except InputError:
            continue
        if (doc.kind is None and doc.dataset.manifest_sha256 == manifest_sha256 and doc.config == config
                and doc.parent == parent):
            found.append((doc.status != DONE, d))
    return min(found)[1] if found else None


__all__ = ["CvRef", "EvaluationRef", "RunDataset", "RunDoc", "StageRecord", "create_run", "find_run",
           "new_run_dir", "new_run_doc", "run_dir_of", "run_dirs"]
