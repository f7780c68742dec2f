"""Cross-validation runs: one ordinary run per fold of a k-fold preprocessing, in ``folds/<k>/`` of
a parent run (``kind: cv``), and ``cv.json``, the per-fold and mean error tables."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cutlab.config import ConfigError
from cutlab.documents import Document
from cutlab.errors import say_how_to_resume
from cutlab.model.evaluate import EvaluationDoc, RmseTable, mean_table
from cutlab.model.runs import (
    DONE,
    INTERRUPTED,
    RUNNING,
    CvRef,
    RunDoc,
    StageRecord,
    check_parent,
    new_run_dir,
    new_run_doc,
)
from cutlab.model.stages import RunConfig
from cutlab.model.train import run_lock, train_run
from cutlab.paths import Home, parse_ref
from cutlab.preprocess.manifest import Manifest
from cutlab.progress import Progress

CV_HOLDOUT = ("fold k is held out as the test data of the evaluation; fold k+1 (mod K) is the validation "
              "data of early stopping in every stage; the model trains on the other K-2 folds")


@dataclass(frozen=True)
class FoldResult:
    fold: int
    windows: int
    horizon_rmse_mm: RmseTable


@dataclass(frozen=True)
class CvDoc(Document):
    """``cv.json``."""

    FILE = "cv.json"

    run_id: str
    dataset: str
    pre: str
    folds: int
    holdout: str
    per_fold: tuple[FoldResult, ...]
    mean_horizon_rmse_mm: RmseTable


def fold_dir(run_dir: Path, k: int) -> Path:
    return run_dir / "folds" / str(k)


def create_cv(home: Home, folder: Path, config: RunConfig, stages: tuple[str, ...],
              name: str | None = None, parent: str | None = None) -> Path:
    """A cross-validation run of a k-fold preprocessing: its run.json (``kind: cv``) and one ordinary
    run per fold in ``folds/<k>/`` (nothing trained yet); returns the folder. With ``parent`` (a
    finished run of the same architecture) every fold starts from its weights: a warm start judged
    on every fold."""
    manifest = Manifest.load(folder)
    k = manifest.k_folds
    if k is None:
        raise ConfigError("train.cv", f" is on and {manifest.dataset} {folder.name} is not a k-fold "
                          "preprocessing (cross-validation needs `cutlab preprocess NAME --folds K`)")
    if parent is not None:
        check_parent(home, parent, config)
    run_dir = new_run_dir(home, name or parse_ref(manifest.dataset).name)
    for i in range(k):
        fdoc = new_run_doc(home, f"{run_dir.name}-fold{i}", folder, manifest, config, stages, fold=i)
        fdir = fold_dir(run_dir, i)
        fdir.mkdir(parents=True)
        fdoc.replace(holdout=CV_HOLDOUT.replace("fold k", f"fold {i}"), cv_parent=run_dir.name,
                     parent=parent).save(fdir)
    doc = new_run_doc(home, run_dir.name, folder, manifest, config, stages).replace(parent=parent)
    doc.replace(kind="cv", folds=k, holdout=CV_HOLDOUT, stages={},
                fold_runs=tuple(f"folds/{i}" for i in range(k))).save(run_dir)
    return run_dir


def train_cv(home: Home, run_dir: Path, progress: Progress | None = None,
             threads: int | None = None) -> RunDoc:
    """Train (or continue) every fold of a cross-validation run; writes ``cv.json`` at the end.

    Raises:
        InputError: another process is training the run now.
    """
    with run_lock(run_dir):
        return _train_cv(home, run_dir, progress, threads)


def _train_cv(home: Home, run_dir: Path, progress: Progress | None, threads: int | None) -> RunDoc:
    doc = RunDoc.load(run_dir).with_status(RUNNING)
    doc.save(run_dir)
    per_fold = []
    try:
        for i in range(int(doc.folds or 0)):
            fdir = fold_dir(run_dir, i)

            def tick(stage: str, epoch: int, total: int, _i: int = i) -> None:
                if progress:
                    progress(f"fold {_i} {stage}", epoch, total)
            fdoc = train_run(home, fdir, progress=tick, threads=threads, locked=False)
            last = fdoc.stages[list(fdoc.stages)[-1]]
            doc = doc.with_stage(f"fold{i}", StageRecord(
                fdoc.status, best_val=last.best_val, best_epoch=last.best_epoch, epochs=last.epochs,
                seconds=round(sum(d.seconds or 0.0 for d in fdoc.stages.values()), 3), run=f"folds/{i}"))
            if EvaluationDoc.exists_in(fdir):
                e = EvaluationDoc.load(fdir)
                per_fold.append(FoldResult(fold=i, windows=e.windows, horizon_rmse_mm=e.horizon_rmse_mm))
            doc.save(run_dir)
    except BaseException as exc:
        say_how_to_resume(exc, f"run {doc.run_id} is saved as interrupted after its last finished epoch: "
                               f"cutlab train --resume {doc.run_id} continues it")
        doc.with_status(INTERRUPTED).save(run_dir)
        raise
    if per_fold:
        CvDoc(run_id=doc.run_id, dataset=doc.dataset.ref, pre=doc.dataset.pre, folds=int(doc.folds or 0),
              holdout=CV_HOLDOUT, per_fold=tuple(per_fold),
              mean_horizon_rmse_mm=mean_table([f.horizon_rmse_mm for f in per_fold])).save(run_dir)
        doc = doc.replace(cv=CvRef(file=CvDoc.FILE, folds_evaluated=len(per_fold)))
    doc = doc.with_status(DONE)
    doc.save(run_dir)
    return doc
