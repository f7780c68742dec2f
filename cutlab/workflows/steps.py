"""The re-runnable steps the workflows are built of.

Each step finds what an earlier run of it made and makes only what is missing, so a workflow killed
at any point resumes where it was (the stages below keep their own writes atomic):

* :func:`ingest_or_raise`: store a workflow's own trial logs (ingest skips what is stored);
* :func:`version_of`: a dataset version of exactly these trials (the latest one, if it is);
* :func:`preprocess_like`: a version's blocks made as another preprocessing's were;
* :func:`find_or_train`: a finished run on these blocks and this configuration, else the
  interrupted one resumed, else a new run trained.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cutlab.errors import InputError
from cutlab.ingest.run import IngestOptions, IngestSummary, ingest
from cutlab.model.runs import DONE, RunDoc, create_run, find_run
from cutlab.model.stages import RunConfig
from cutlab.paths import Home, parse_ref
from cutlab.preprocess import PreprocessConfig, preprocess
from cutlab.preprocess.manifest import BlocksConfig, Manifest
from cutlab.progress import Progress, prefixed
from cutlab.store.datasets import Selection, create_version, resolve_version
from cutlab.store.trials import TrialStore


def ingest_or_raise(store: TrialStore, paths: Sequence[Path], progress: Progress | None = None
                    ) -> IngestSummary:
    """Ingest logs the workflow wrote itself; a rejected one is an error naming it (a workflow's
    own logs always store: a rejection is a fault, not user input to skip)."""
    summary = ingest(store, list(paths), IngestOptions(), progress)
    if summary.rejected:
        bad = summary.rejected[0]
        raise InputError(f"{bad.path}: rejected by ingest ({bad.reason})")
    return summary


def trial_ids(summary: IngestSummary) -> list[str]:
    """The stored trial ids of an ingest, in the order of its inputs."""
    return [r.trial_id for r in summary.results if r.trial_id is not None]


def version_of(store: TrialStore, name: str, ids: Sequence[str], base: str | None = None) -> str:
    """``NAME@vK`` holding exactly ``ids``: the latest version of ``name`` if it does, else a new one
    (derived from ``base`` when given, so its lineage names it)."""
    latest = store.catalog.latest_version(name)
    if latest and sorted(store.catalog.version_trials(name, latest)) == sorted(ids):
        return f"{name}@v{latest}"
    if base is not None:
        return create_version(store, name, Selection(base=base, add=tuple(ids))).ref
    return create_version(store, name, Selection(trial_refs=tuple(ids))).ref


def version_trials(store: TrialStore, ref: str) -> list[str]:
    """The trial ids of a dataset version ``NAME@vK`` (or ``NAME``: the latest)."""
    return store.catalog.version_trials(*resolve_version(store, parse_ref(ref)))


def preprocess_like(store: TrialStore, ref: str, blocks: BlocksConfig, progress: Progress | None = None
                    ) -> Path:
    """``ref``'s blocks made as ``blocks`` (another preprocessing's config) made its version's."""
    return preprocess(store, ref, PreprocessConfig.like(blocks), progress).folder


@dataclass(frozen=True)
class TrainedRun:
    """A run :func:`find_or_train` found finished (``reused``) or trained to the end."""

    folder: Path
    doc: RunDoc
    reused: bool


def find_or_train(home: Home, blocks: Path, config: RunConfig, stages: tuple[str, ...], name: str | None,
                  parent: str | None = None, threads: int | None = None, progress: Progress | None = None
                  ) -> TrainedRun:
    """The run on ``blocks`` with ``config`` (and warm start ``parent``): a finished one as it is, an
    interrupted one resumed, else a new one (named ``name``) trained; ``progress("train <stage>",
    epoch, total)``."""
    from cutlab.model.train import train_run

    run_dir = find_run(home, Manifest.file_sha256(blocks), config, parent=parent)
    if run_dir is not None and RunDoc.load(run_dir).status == DONE:
        return TrainedRun(run_dir, RunDoc.load(run_dir), True)
    if run_dir is None:
        run_dir = create_run(home, blocks, config, stages, name, parent=parent)
    doc = train_run(home, run_dir, progress=prefixed(progress, "train "), threads=threads)
    return TrainedRun(run_dir, doc, False)
