"""Multi-step position prediction error on a split: the model vs zero-motion, constant-velocity and a
linear ARX baseline (scikit-learn, fitted on the run's training split), RMSE in mm per horizon block.

Blocks are read in physical units and normalised with the model package's own statistics, so a run
evaluated on another dataset meets its blocks as a deployed model would (that dataset's own
normalisation is not the model's).

Predicted relative positions are denormalised and rebuilt into positions relative to the end of block 0
(cumulative sums of each block's last sample), so errors accumulate as they do for the MPC.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from cutlab.atomic import write_bytes_atomic
from cutlab.data.windows import BlockDataset, raw_windows
from cutlab.documents import Document
from cutlab.errors import InputError
from cutlab.model.network import DynamicsNet
from cutlab.model.package import ModelPackage, load_model, package_path
from cutlab.model.runs import EvaluationRef, RunDoc
from cutlab.paths import parse_ref
from cutlab.preprocess.manifest import Manifest
from cutlab.progress import Progress, tell

PLOT = "error_vs_horizon.png"
#: method -> RMSE (mm) at horizon blocks 1..H
RmseTable = dict[str, tuple[float, ...]]


@dataclass(frozen=True)
class Evaluation:
    """Position RMSE (mm) per horizon block of the model and the baselines on ``windows`` windows."""

    split: str
    horizon: int
    windows: int
    horizon_rmse_mm: RmseTable
    fold: int | None = None


@dataclass(frozen=True)
class EvaluationDoc(Document):
    """``evaluation.json`` of a run; ``runs evaluate --save`` writes :meth:`file_for` another dataset."""

    FILE = "evaluation.json"

    run_id: str
    dataset: str
    pre: str
    split: str
    horizon: int
    windows: int
    horizon_rmse_mm: RmseTable
    fold: int | None = None

    @staticmethod
    def file_for(dataset: str, split: str) -> str:
        """``evaluation-<name>-v<k>-<split>.json``: a run's evaluation on another dataset version."""
        ref = parse_ref(dataset)
        return f"evaluation-{ref.name}-v{ref.version}-{split}.json"

    @classmethod
    def of(cls, run_id: str, dataset: str, pre: str, ev: Evaluation) -> EvaluationDoc:
        return cls(run_id=run_id, dataset=dataset, pre=pre, split=ev.split, horizon=ev.horizon,
                   windows=ev.windows, horizon_rmse_mm=ev.horizon_rmse_mm, fold=ev.fold)


def _absolute(rel: np.ndarray) -> np.ndarray:
    """(N, H, M, 3) relative positions (m) -> positions relative to the end of block 0."""
    offsets = np.cumsum(rel[:, :, -1:, :], axis=1) - rel[:, :, -1:, :]
    return rel + offsets


def _rmse_mm(pred: np.ndarray, true: np.ndarray) -> tuple[float, ...]:
    err = _absolute(pred) - _absolute(true)
    return tuple(float(v) * 1000.0 for v in np.sqrt(np.mean(err ** 2, axis=(0, 2, 3))))


def _check_blocks(package: ModelPackage, folder: Path) -> None:
    """The blocks must be what the model reads: block size, rate and input kind."""
    cfg = Manifest.load(folder).config
    for what, theirs, ours in (("block size", cfg.block_size, package.block_size),
                               ("rate (Hz)", cfg.rate_hz, package.rate_hz),
                               ("input", cfg.input, package.input)):
        if theirs != ours:
            raise InputError(f"{folder}: blocks with {what} {theirs}, but the model reads {ours} "
                             "(preprocess the dataset with the model's settings)")


def evaluate(model_dir: Path, folder: Path, split: str = "test", horizon: int | None = None,
             fold: int | None = None, train_folder: Path | None = None, train_fold: int | None = None,
             progress: Progress | None = None) -> Evaluation:
    """RMSE tables on ``split`` of ``folder`` (``all``: every block). The blocks are read in
    physical units and normalised with the model package's statistics, so a model meets another
    dataset's blocks as it would meet them deployed; the linear ARX is fitted on the single-step
    pairs of the train split of ``train_folder`` (the run's own training data: default ``folder``)
    with ``train_fold`` (default ``fold``). With ``fold`` (a k-fold folder) the split is that
    held-out test fold."""
    net, package = load_model(model_dir)
    _check_blocks(package, folder)
    h = int(horizon or package.horizon)
    if fold is not None:
        split = "test"
    if train_folder is None:
        train_folder = folder
        train_fold = fold if train_fold is None else train_fold
    tell(progress, "evaluating", 0, EVALUATION_STEPS + 1)
    states, inputs = raw_windows(folder, split, h, fold)
    return evaluate_windows(net, package, states, inputs, train_folder, train_fold, split, fold,
                            progress=progress, first_step=1)


#: The stages :func:`evaluate_windows` reports as progress ("evaluating", done, total): the model's
#: rollout, the ARX's fit, its rollout (coarse, but each can take seconds on a large split; the
#: rollout is one batched call, so that its numbers do not depend on how it is reported).
EVALUATION_STEPS = 3


def evaluate_windows(net: DynamicsNet, package: ModelPackage, states: np.ndarray, inputs: np.ndarray,
                     train_folder: Path, train_fold: int | None = None, split: str = "all",
                     fold: int | None = None, progress: Progress | None = None,
                     first_step: int = 0) -> Evaluation:
    """RMSE tables on given windows (physical units: states (N, H+1, M, 6) in m and N, inputs
    (N, H+1, M, 3) in N; H is the horizon), the linear ARX fitted on ``train_folder``'s train split.
    What :func:`evaluate` computes on a folder's windows, and ``cutlab replay`` on one log's.
    ``progress("evaluating", done, total)`` after each stage (:data:`EVALUATION_STEPS`; ``first_step``
    stages already reported by the caller)."""
    from cutlab.model.arx import fit_arx

    total = first_step + EVALUATION_STEPS

    _check_blocks(package, train_folder)
    h = states.shape[1] - 1
    mean, std = package.stats.mean(), package.stats.std()

    def norm(states: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (states - mean[:6]) / std[:6], (inputs - mean[6:]) / std[6:]

    sn, vn = norm(states, inputs)
    s, v = torch.from_numpy(sn.astype(np.float32)), torch.from_numpy(vn.astype(np.float32))
    with torch.no_grad():
        pred = net.rollout(s[:, 0], v[:, 1:], s[:, 1:, :, 3:])[0].numpy().astype(np.float64)
    tell(progress, "evaluating", first_step + 1, total)
    # ARX: x_b (flattened) and v_{b+1} -> p_{b+1}, fitted on single-step pairs of the training data
    arx = fit_arx(train_folder, train_fold, mean, std)
    tell(progress, "evaluating", first_step + 2, total)
    x = sn[:, 0]
    arx_pred = []
    for k in range(h):
        p = arx.predict(x, vn[:, k + 1])
        arx_pred.append(p)
        x = np.concatenate([p, sn[:, k + 1, :, 3:]], axis=2)
    tell(progress, "evaluating", total, total)
    fixed = package.stats.constant()[:3]

    def to_m(a: np.ndarray) -> np.ndarray:
        """Normalised relative positions -> m; channels constant in the training data are that
        constant (the model cannot predict them)."""
        return np.where(fixed, mean[:3], a * std[:3] + mean[:3])

    true = sn[:, 1:, :, :3] * std[:3] + mean[:3]  # the data itself, in m
    last = sn[:, :1, :, :3] * std[:3] + mean[:3]
    results = {"model": _rmse_mm(to_m(pred), true),
               "zero": _rmse_mm(np.zeros_like(true), true),
               "constant_velocity": _rmse_mm(np.repeat(last, h, axis=1), true),
               "linear": _rmse_mm(to_m(np.stack(arx_pred, 1)), true)}
    return Evaluation(split=split, horizon=h, windows=int(s.shape[0]), horizon_rmse_mm=results, fold=fold)


def mean_table(tables: list[RmseTable]) -> RmseTable:
    """Per-method, per-horizon-block mean of several ``horizon_rmse_mm`` tables."""
    return {k: tuple(float(v) for v in np.mean([t[k] for t in tables], axis=0)) for k in tables[0]}


#: The table's rows in reading order (documents store them with sorted keys).
METHODS = ("model", "zero", "constant_velocity", "linear")


def format_table(table: RmseTable, indent: str = "  ") -> list[str]:
    h = len(next(iter(table.values())))
    head = f"{indent}{'block':<18} " + " ".join(f"{b:>8d}" for b in range(1, h + 1))
    rows = sorted(table.items(), key=lambda kv: METHODS.index(kv[0]) if kv[0] in METHODS else len(METHODS))
    return [head] + [f"{indent}{k:<18} " + " ".join(f"{v:8.3f}" for v in vals) for k, vals in rows]


def plot_png(table: RmseTable, title: str) -> bytes:
    """PNG of RMSE (mm) against horizon block 1..H, one line per method."""
    from matplotlib.figure import Figure  # no pyplot: renders with Agg, no display needed

    fig = Figure(figsize=(6, 4), dpi=100)
    ax = fig.add_subplot()
    for k, vals in table.items():
        ax.plot(range(1, len(vals) + 1), vals, marker="o", label=k)
    ax.set_xlabel("horizon block")
    ax.set_ylabel("position RMSE (mm)")
    ax.set_title(title, fontsize=9)
    ax.set_xticks(range(1, len(next(iter(table.values()))) + 1))
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _eval_split(folder: Path, fold: int | None) -> str | None:
    """The split a training run is evaluated on: ``test`` (for a fold run, its held-out fold), or None."""
    if fold is not None:
        return "test"
    return "test" if any(s.split == "test" for s in Manifest.load(folder).shards) else None


def write_run_evaluation(run_dir: Path, doc: RunDoc, folder: Path) -> EvaluationRef | None:
    """``evaluation.json`` and ``error_vs_horizon.png`` of a trained run on its test split (or its
    held-out fold) at the run's horizon; None (nothing written) when there is no window to evaluate."""
    fold = doc.dataset.fold
    split = _eval_split(folder, fold)
    h = doc.config.train.horizon
    if split is None or len(BlockDataset(folder, split, h, fold)) == 0:
        return None
    out = evaluate(package_path(run_dir), folder, split, h, fold)
    EvaluationDoc.of(doc.run_id, doc.dataset.ref, doc.dataset.pre, out).save(run_dir)
    where = f"fold {fold}" if fold is not None else split
    title = f"{doc.run_id}: {doc.dataset.ref} {where} ({out.windows} windows)"
    write_bytes_atomic(run_dir / PLOT, plot_png(out.horizon_rmse_mm, title))
    return EvaluationRef(file=EvaluationDoc.FILE, plot=PLOT, split=split, fold=fold, horizon=h,
                         windows=out.windows)
