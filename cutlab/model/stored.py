"""Training runs stored under ``runs/``: list them, show one, compare several, evaluate one on blocks.

The read-only side of :mod:`cutlab.model.runs` (``cutlab runs list|show|compare|evaluate``): each
function returns typed documents, so the CLI only prints them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cutlab.config import differing, flatten
from cutlab.errors import InputError
from cutlab.model.cv import CvDoc
from cutlab.model.evaluate import EvaluationDoc, evaluate
from cutlab.model.package import package_path
from cutlab.model.runs import RunDoc, run_dir_of, run_dirs
from cutlab.model.train import CURVES
from cutlab.paths import Home
from cutlab.preprocess.manifest import Manifest
from cutlab.preprocess.stored import find_blocks
from cutlab.progress import Progress


@dataclass(frozen=True)
class RunSummary:
    """One line of ``runs list``: a run's status, dataset and best validation loss per stage."""

    run_id: str
    status: str
    dataset: str
    created: str
    best_val: dict[str, float | None]


def list_runs(home: Home) -> list[RunSummary]:
    """Every run under ``runs/``, in id order."""
    out = []
    for d in run_dirs(home):
        doc = RunDoc.load(d)
        out.append(RunSummary(doc.run_id, doc.status, doc.dataset.ref, doc.created, doc.best_val()))
    return out


@dataclass(frozen=True)
class RunView:
    """``runs show``: a run's document, folder, evaluation, cross-validation and training curves."""

    run: RunDoc
    folder: Path
    evaluation: EvaluationDoc | None
    cv: CvDoc | None
    training_curves: Path | None


def show_run(home: Home, run: str) -> RunView:
    """The run ``run`` (an id or unique prefix) and what its training wrote."""
    run_dir = run_dir_of(home, run)
    curves = run_dir / CURVES
    return RunView(run=RunDoc.load(run_dir), folder=run_dir,
                   evaluation=EvaluationDoc.load(run_dir) if EvaluationDoc.exists_in(run_dir) else None,
                   cv=CvDoc.load(run_dir) if CvDoc.exists_in(run_dir) else None,
                   training_curves=curves if curves.exists() else None)


@dataclass(frozen=True)
class RunComparison:
    """``runs compare``: per run its status, dataset and best validation losses, and the
    configuration keys (data included: preprocessing and input kind) whose values differ."""

    runs: list[dict[str, Any]]
    config_differences: dict[str, list[Any]]


def compare_runs(home: Home, runs: list[str]) -> RunComparison:
    """Two or more runs side by side."""
    if len(runs) < 2:
        raise InputError("runs compare: name at least two runs")
    docs = [RunDoc.load(run_dir_of(home, r)).to_dict() for r in runs]
    # The data a run learned from is part of what differs: the preprocessing and its input kind.
    data = [{"pre": d["dataset"].get("pre"), "input": d["dataset"].get("input")} for d in docs]
    differ = differing([{**flatten(dd, "dataset"), **flatten(d["config"])}
                        for dd, d in zip(data, docs, strict=True)])
    rows = [{"run": d["run_id"], "status": d["status"], "dataset": d["dataset"]["ref"],
             "best_val": {s: v.get("best_val") for s, v in d["stages"].items()}} for d in docs]
    return RunComparison(rows, differ)


@dataclass(frozen=True)
class RunEvaluation:
    """``runs evaluate``: the evaluation document and where it was saved (None: not saved)."""

    evaluation: EvaluationDoc
    saved: Path | None


def evaluate_run(home: Home, run: str, dataset: str, pre: str | None = None, split: str = "test",
                 horizon: int | None = None, save: bool = False, progress: Progress | None = None
                 ) -> RunEvaluation:
    """Multi-step position RMSE of ``run``'s model on a dataset version's blocks against the
    zero-motion, constant-velocity and linear ARX baselines (the ARX fitted on the run's own training
    split); with ``save``, written to ``runs/<id>/evaluation-<name>-v<k>-<split>.json``."""
    run_dir = run_dir_of(home, run)
    folder = find_blocks(home, dataset, pre)
    ref = Manifest.load(folder).dataset
    own = RunDoc.load(run_dir)
    out = evaluate(package_path(run_dir), folder, split, horizon, train_folder=own.blocks_folder(home),
                   train_fold=own.dataset.fold, progress=progress)
    doc = EvaluationDoc.of(own.run_id, ref, folder.name, out)
    if not save:
        return RunEvaluation(doc, None)
    name = EvaluationDoc.file_for(ref, split)
    doc.save(run_dir, name)
    return RunEvaluation(doc, run_dir / name)
