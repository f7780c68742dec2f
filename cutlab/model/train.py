"""``train_run``: a run's requested stages in order, then its model package and evaluation.

A run killed between epochs continues from its checkpoints (``train_run`` on the same folder) to
the same final weights as an uninterrupted one (:mod:`cutlab.model.stages`).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import torch

from cutlab.atomic import one_writer, write_bytes_atomic
from cutlab.errors import InputError, say_how_to_resume
from cutlab.model.evaluate import write_run_evaluation
from cutlab.model.package import ModelPackage, TrainedOn, package_path, write_model
from cutlab.model.runs import DONE, INTERRUPTED, RUNNING, RunDoc, StageRecord, run_dir_of
from cutlab.model.stages import (
    EpochHook,
    build_net,
    run_stage,
    stage_horizon,
    stage_metrics,
    windows,
)
from cutlab.model.threads import torch_threads
from cutlab.paths import Home
from cutlab.preprocess.manifest import Manifest, Stats
from cutlab.progress import Progress
from cutlab.versions import library_versions


def _write_metrics(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    """``metrics.parquet``: stage, epoch, split, metric, value."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({"stage": pa.array([r["stage"] for r in rows], pa.string()),
                      "epoch": pa.array([r["epoch"] for r in rows], pa.int32()),
                      "split": pa.array([r["split"] for r in rows], pa.string()),
                      "metric": pa.array([r["metric"] for r in rows], pa.string()),
                      "value": pa.array([r["value"] for r in rows], pa.float64())})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_bytes_atomic(run_dir / METRICS, sink.getvalue().to_pybytes())
    if rows:
        write_bytes_atomic(run_dir / CURVES, training_curves_png(rows))


#: A run's per-epoch losses (stage, epoch, split, metric, value), and their figure beside them.
METRICS = "metrics.parquet"
CURVES = "training_curves.png"


def training_curves_png(rows: list[dict[str, Any]]) -> bytes:
    """PNG of the loss (normalised MSE, log scale) per epoch, train and val, one panel per stage."""
    import io

    from matplotlib.figure import Figure  # no pyplot: renders with Agg, no display needed

    stages = list(dict.fromkeys(r["stage"] for r in rows))
    fig = Figure(figsize=(3.2 * len(stages), 3.0), dpi=100)
    for i, stage in enumerate(stages):
        ax = fig.add_subplot(1, len(stages), i + 1)
        for split in ("train", "val"):
            pts = sorted((r["epoch"], r["value"]) for r in rows
                         if r["stage"] == stage and r["split"] == split and r["metric"] == "mse")
            if pts:
                ax.plot([e for e, _ in pts], [v for _, v in pts], marker=".", label=split)
        ax.set_title(stage, fontsize=9)
        ax.set_xlabel("epoch")
        if i == 0:
            ax.set_ylabel("loss (normalised MSE)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def run_lock(run_dir: Path) -> contextlib.AbstractContextManager[None]:
    """The lock of one run's training, in a file beside its folder (a run folder holds only the
    run): a second process training the same run is refused, naming the first."""
    busy = f"run {run_dir.name} is being trained by pid {{holder}} now; wait for it to finish"
    return one_writer(run_dir.parent, "the run", lock_name=f".{run_dir.name}.lock", busy=busy)


def train_run(home: Home, run_dir: Path, hook: EpochHook | None = None,
              progress: Progress | None = None, threads: int | None = None,
              locked: bool = True) -> RunDoc:
    """Train (or continue) every requested stage of a run; writes ``model/`` at the end.

    ``threads``: torch threads while training (None: :data:`cutlab.model.threads.TRAIN_THREADS`,
    0: torch's default); an execution setting, not part of the run's configuration. ``locked``:
    hold :func:`run_lock` (False for a fold, whose cross-validation run holds its own).

    Raises:
        InputError: another process is training the run now.
    """
    with run_lock(run_dir) if locked else contextlib.nullcontext(), torch_threads(threads):
        return _train_run(home, run_dir, hook, progress)


def _train_run(home: Home, run_dir: Path, hook: EpochHook | None, progress: Progress | None) -> RunDoc:
    doc = RunDoc.load(run_dir)
    folder = doc.blocks_folder(home)
    if Manifest.file_sha256(folder) != doc.dataset.manifest_sha256:
        raise InputError(f"{doc.dataset.folder}: manifest differs from the one the run started with")
    config = doc.config
    stages = doc.stages_requested
    fold = doc.dataset.fold
    net = build_net(config.model, config.train.seed)
    if doc.parent is not None:  # a warm start: the parent's weights (a stage checkpoint overrides)
        from cutlab.model.package import load_model

        parent, _ = load_model(package_path(run_dir_of(home, doc.parent)))
        net.load_state_dict(parent.state_dict())
    data: dict[int, dict[str, tuple[torch.Tensor, torch.Tensor]]] = {}
    doc = doc.with_status(RUNNING)
    current = None
    try:
        for stage in stages:
            current = stage
            h = stage_horizon(stage, config.train)
            if h not in data:
                data[h] = {s: windows(folder, s, h, fold) for s in ("train", "val")}
            doc = doc.with_stage(stage, StageRecord(RUNNING))
            doc.save(run_dir)
            ck = run_stage(net, stage, run_dir / "stages" / stage, config, data[h]["train"], data[h]["val"],
                           hook, progress)
            doc = doc.with_stage(stage, StageRecord(
                DONE, epochs=ck["epoch"], best_epoch=ck["best_epoch"], best_val=ck["best_loss"],
                seconds=round(ck["seconds"], 3), train_windows=int(data[h]["train"][0].shape[0]),
                val_windows=int(data[h]["val"][0].shape[0])))
            _write_metrics(run_dir, stage_metrics(run_dir, stages, config))
            doc.save(run_dir)
        # inside the try: an interrupt, or memory running out, while the package and the run's
        # evaluation are written (seconds: the ARX fit, the plots) leaves the run 'interrupted'
        # for --resume (its stages are done: a resume only writes these), never 'running'
        write_model(package_path(run_dir), net, ModelPackage(
            run_id=doc.run_id, stage=stages[-1], architecture=config.model,
            block_size=doc.dataset.block_size, rate_hz=doc.dataset.rate_hz, input=doc.dataset.input,
            horizon=config.train.horizon,
            dataset=TrainedOn(doc.dataset.ref, doc.dataset.pre, doc.dataset.manifest_sha256),
            stats=Stats.load(folder), code_version=library_versions()["cutlab"]))
        if "full" in stages:
            doc = doc.replace(evaluation=write_run_evaluation(run_dir, doc, folder))
    except BaseException as exc:
        say_how_to_resume(exc, f"run {doc.run_id} is saved as interrupted after its last finished epoch: "
                               f"cutlab train --resume {doc.run_id} continues it")
        if current is not None and doc.stages[current].status == RUNNING:
            doc = doc.with_stage(current, StageRecord(INTERRUPTED))
        doc = doc.with_status(INTERRUPTED)
        doc.save(run_dir)
        if (run_dir / "stages").exists():
            with contextlib.suppress(InputError):
                _write_metrics(run_dir, stage_metrics(run_dir, stages, config))
        raise
    doc = doc.with_status(DONE)
    doc.save(run_dir)
    return doc
