"""A dataset version as a LeRobot dataset (format v3.0): one episode per trial, the class as its task.

The layout is LeRobot's v3.0 (``lerobot.datasets``: ``CODEBASE_VERSION = "v3.0"``,
``DEFAULT_DATA_PATH``, ``DEFAULT_EPISODES_PATH``, ``DEFAULT_TASKS_PATH``, ``DatasetInfo``)::

    OUT/meta/info.json                                   codebase_version, fps, features, totals, paths
    OUT/meta/stats.json                                  per feature min/max/mean/std/count/q01..q99
    OUT/meta/tasks.parquet                               index "task" (the class), column task_index
    OUT/meta/episodes/chunk-000/file-000.parquet         one row per episode (length, tasks, indices,
                                                         stats/<feature>/<stat>, cutlab/trial_id, ...)
    OUT/data/chunk-CCC/file-FFF.parquet                  one row per frame, an episode never split
    OUT/meta/cutlab.json                                 where it came from (not read by LeRobot)

Frames are the trial on the preprocessing's uniform grid (:func:`cutlab.preprocess.resample.resample`
at ``fps`` Hz): ``observation.state`` = knife position x, y, z (m, world frame) and wrist force
F_s x, y, z (N), float32 (6,); ``action`` = the reference force F_r x, y, z (N) the admittance law
turned into the velocity command, float32 (3,). LeRobot's own columns follow its defaults
(``timestamp`` s since the episode's first frame, ``frame_index``, ``episode_index``, ``index``,
``task_index``). There are no videos (the rig and the real runs have no cameras).

LeRobot does not install beside the pinned torch on Python 3.11, so the layout is checked against
its source (v3.0, 2026) and read back with pyarrow in the tests; docs/lerobot.md says how.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from cutlab.atomic import json_bytes
from cutlab.config import ConfigError, digest
from cutlab.errors import InputError
from cutlab.preprocess.resample import resample
from cutlab.progress import Progress, tell
from cutlab.versions import library_versions

CODEBASE_VERSION = "v3.0"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
TASKS_PATH = "meta/tasks.parquet"
PROVENANCE = "meta/cutlab.json"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
STATE_NAMES = ("x", "y", "z", "f_x", "f_y", "f_z")
ACTION_NAMES = ("f_r_x", "f_r_y", "f_r_z")
#: LeRobot's per-frame bookkeeping columns (``DEFAULT_FEATURES``).
DEFAULT_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


@dataclass(frozen=True)
class LeRobotExportConfig:
    """What to export and how.

    Attributes:
        dataset: ``NAME@vK`` (or ``NAME``: the latest version).
        out: the dataset folder to write (must not exist, or hold this same export).
        fps: frames per second (Hz), an integer as LeRobot's ``info.json`` needs; every trial
            must be sampled at least this fast.
        data_file_mb: start a new data file once one holds about this many MB (LeRobot's
            ``data_files_size_in_mb``, 100).
        chunks_size: data files per chunk folder (LeRobot's ``chunks_size``, 1000).
        skip_no_action: leave out the trials without a logged reference force (the episodes'
            action), naming them in the result and in ``meta/cutlab.json``; else such a trial
            is an error.
    """

    dataset: str
    out: Path
    fps: int = 100
    data_file_mb: float = 100.0
    chunks_size: int = 1000
    skip_no_action: bool = False

    def validate(self) -> LeRobotExportConfig:
        if isinstance(self.fps, bool) or not isinstance(self.fps, int) or self.fps < 1:
            raise ConfigError("export.fps", f" = {self.fps!r}: must be a whole number of frames per "
                              "second >= 1")
        if not self.data_file_mb > 0:
            raise ConfigError("export.data_file_mb", f" = {self.data_file_mb}: must be > 0")
        if self.chunks_size < 1:
            raise ConfigError("export.chunks_size", f" = {self.chunks_size}: must be >= 1")
        return self


@dataclass(frozen=True)
class LeRobotExport:
    """What the export wrote (or found already written): ``status`` is "written" or "exists";
    ``skipped``: the trials left out for want of a reference force (``skip_no_action``)."""

    folder: Path
    dataset: str
    episodes: int
    frames: int
    tasks: tuple[str, ...]
    fps: int
    data_files: int
    status: str
    skipped: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Episode:
    trial_id: str
    task: str
    source: str
    state: np.ndarray  # (n, 6) float32
    action: np.ndarray  # (n, 3) float32


def _fixed(values: np.ndarray) -> pa.FixedSizeListArray:
    """(n, k) float32 as an Arrow fixed-size list column (LeRobot's shape-(k,) feature)."""
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).ravel(), pa.float32())
    return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])


def feature_stats(values: np.ndarray) -> dict[str, list[float]]:
    """LeRobot's per-feature statistics of ``values`` (n, k): min, max, mean, std (population),
    count and the quantiles q01, q10, q50, q90, q99, each a list of k (count: [n])."""
    v = np.asarray(values, dtype=np.float64)
    out = {"min": v.min(axis=0), "max": v.max(axis=0), "mean": v.mean(axis=0), "std": v.std(axis=0)}
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(v, q, axis=0)
    stats = {k: [float(x) for x in np.atleast_1d(a)] for k, a in out.items()}
    stats["count"] = [int(v.shape[0])]
    return stats


def _frame_columns(ep: _Episode, episode_index: int, first_index: int, task_index: int, fps: int
                   ) -> dict[str, np.ndarray]:
    n = ep.state.shape[0]
    frame = np.arange(n, dtype=np.int64)
    return {"observation.state": ep.state, "action": ep.action,
            "timestamp": (frame / fps).astype(np.float32), "frame_index": frame,
            "episode_index": np.full(n, episode_index, np.int64), "index": first_index + frame,
            "task_index": np.full(n, task_index, np.int64)}


def _table(cols: dict[str, np.ndarray]) -> pa.Table:
    return pa.table({k: _fixed(v) if v.ndim == 2 else pa.array(v) for k, v in cols.items()})


def _read_episodes(store: Any, ids: Sequence[str], objects: dict[str, str], cfg: LeRobotExportConfig,
                   progress: Progress | None) -> tuple[list[_Episode], list[str]]:
    """The episodes of the trials ``ids``, and the trials left out for want of an action."""
    from cutlab.logs.trial_mcap import read_log

    fps = cfg.fps
    episodes, skipped = [], []
    for i, tid in enumerate(ids):
        path = store.path_of(tid)
        log = read_log(path)
        log.require_pose(f"trial {tid} ({path})", "a LeRobot episode (observation.state)")
        slowest = min(log.series[r].rate_hz for r in ("ee_pose", "wrench"))
        if fps > slowest * 1.01:
            raise ConfigError("export.fps", f" = {fps}: above what trial {tid} ({path}) supports (its "
                              f"slowest of ee_pose and wrench is sampled at {slowest:.1f} Hz)")
        if len(log.series.get("reference_force") or ()) < 2:
            if cfg.skip_no_action:
                skipped.append(tid)
                tell(progress, "reading trials", i + 1, len(ids))
                continue
            raise ConfigError("export.skip_no_action", f" is off and trial {tid} ({path}) has no logged "
                              "reference force, the episodes' action: turn it on to leave such trials "
                              "out, or export a version without them (`cutlab dataset create --from ... "
                              "--exclude`)")
        r = resample(log, fps)
        if len(r) < 1:
            raise InputError(f"trial {tid} ({path}): ee_pose and wrench do not overlap in time")
        assert r.reference_force is not None
        row = store.catalog.trial(tid)
        episodes.append(_Episode(tid, objects[tid], row.source if row else "unknown",
                                 np.concatenate([r.position, r.force], axis=1).astype(np.float32),
                                 r.reference_force.astype(np.float32)))
        tell(progress, "reading trials", i + 1, len(ids))
    if not episodes:
        raise InputError(f"no trial of the version has a logged reference force ({len(skipped)} left out)")
    return episodes, skipped


def _write(tmp: Path, episodes: list[_Episode], cfg: LeRobotExportConfig, ref: str, source: dict[str, Any],
           progress: Progress | None) -> int:
    """The dataset into ``tmp``; returns the number of data files."""
    tasks = list(dict.fromkeys(ep.task for ep in episodes))
    task_of = {t: i for i, t in enumerate(tasks)}
    first = episodes[0]
    frame_bytes = _table(_frame_columns(first, 0, 0, 0, cfg.fps)).nbytes / max(1, len(first.state))
    per_file = max(1, int(cfg.data_file_mb * 1e6 / frame_bytes))  # frames (uncompressed, as LeRobot sizes)
    chunk, file, in_file, index, files = 0, 0, 0, 0, 1
    writer: pq.ParquetWriter | None = None
    rows: list[dict[str, Any]] = []
    all_cols: list[dict[str, np.ndarray]] = []
    try:
        for e, ep in enumerate(episodes):
            n = ep.state.shape[0]
            if writer is not None and in_file + n > per_file:  # an episode is never split over files
                writer.close()
                writer = None
                file += 1
                if file >= cfg.chunks_size:
                    chunk, file = chunk + 1, 0
                in_file, files = 0, files + 1
            cols = _frame_columns(ep, e, index, task_of[ep.task], cfg.fps)
            table = _table(cols)
            if writer is None:
                path = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, table.schema, compression="snappy")
            writer.write_table(table)  # one row group per episode, as LeRobot writes
            row: dict[str, Any] = {
                "episode_index": e, "tasks": [ep.task], "length": n, "data/chunk_index": chunk,
                "data/file_index": file, "dataset_from_index": index, "dataset_to_index": index + n,
                "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                "cutlab/trial_id": ep.trial_id, "cutlab/object": ep.task, "cutlab/source": ep.source}
            for feature, values in cols.items():
                for stat, v in feature_stats(values if values.ndim == 2 else values[:, None]).items():
                    row[f"stats/{feature}/{stat}"] = v
            rows.append(row)
            all_cols.append(cols)
            index += n
            in_file += n
            tell(progress, "writing episodes", e + 1, len(episodes))
    finally:
        if writer is not None:
            writer.close()
    episodes_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), episodes_path)
    pd.DataFrame({"task_index": range(len(tasks))}, index=pd.Index(tasks, name="task")).to_parquet(
        tmp / TASKS_PATH)
    stats = {}
    for feature in all_cols[0]:
        values = np.concatenate([c[feature] for c in all_cols])
        stats[feature] = feature_stats(values if values.ndim == 2 else values[:, None])
    (tmp / "meta" / "stats.json").write_bytes(json_bytes(stats))
    features = {"observation.state": {"dtype": "float32", "shape": [6], "names": list(STATE_NAMES)},
                "action": {"dtype": "float32", "shape": [3], "names": list(ACTION_NAMES)}, **DEFAULT_FEATURES}
    sources = {ep.source for ep in episodes}
    info = {"codebase_version": CODEBASE_VERSION, "fps": cfg.fps, "features": features,
            "total_episodes": len(episodes), "total_frames": index, "total_tasks": len(tasks),
            "chunks_size": cfg.chunks_size, "data_files_size_in_mb": max(1, round(cfg.data_file_mb)),
            "video_files_size_in_mb": 200, "data_path": DATA_PATH, "video_path": None,
            "robot_type": "cutlab_rig" if sources == {"sim"} else "yumi" if sources == {"real"} else "mixed",
            "splits": {"train": f"0:{len(episodes)}"}}
    (tmp / "meta" / "info.json").write_bytes(json_bytes(info))
    prov = {**source, "dataset": ref, "cutlab": library_versions()["cutlab"], "data_files": files}
    (tmp / PROVENANCE).write_bytes(json_bytes(prov))
    return files


def _existing(out: Path, source: dict[str, Any]) -> LeRobotExport | None:
    """This same export already at ``out`` (None: nothing there); anything else there is refused."""
    if not out.exists():
        return None
    if out.is_dir() and not any(out.iterdir()):  # an empty folder made for the export
        out.rmdir()
        return None
    try:
        prov = json.loads((out / PROVENANCE).read_text(encoding="utf-8"))
        info = json.loads((out / "meta" / "info.json").read_text(encoding="utf-8"))
        tasks = pd.read_parquet(out / TASKS_PATH)
    except (OSError, ValueError, pa.ArrowException):
        prov = None
    if not isinstance(prov, dict) or prov.get("source_digest") != source["source_digest"]:
        what = "another export" if isinstance(prov, dict) else "files cutlab did not write"
        raise InputError(f"{out}: exists and holds {what}; name a new folder (nothing there is touched)")
    return LeRobotExport(out, prov["dataset"], int(info["total_episodes"]), int(info["total_frames"]),
                         tuple(tasks.index), int(info["fps"]), int(prov.get("data_files", 1)), "exists",
                         tuple(prov.get("skipped", ())))


def export_lerobot(home: Any, cfg: LeRobotExportConfig, progress: Progress | None = None) -> LeRobotExport:
    """Write dataset version ``cfg.dataset`` as a LeRobot v3.0 dataset at ``cfg.out`` (atomically:
    built beside it, then renamed into place). Running it again on the same folder finds the export
    there and writes nothing."""
    from cutlab.store.datasets import resolve_version
    from cutlab.store.trials import TrialStore, require_store

    cfg = cfg.validate()
    out = Path(cfg.out)
    with TrialStore(require_store(home), read_only=True) as store:
        name, version = resolve_version(store, cfg.dataset)
        ref = f"{name}@v{version}"
        ids = sorted(store.catalog.version_trials(name, version))
        objects = store.catalog.version_objects(name, version)
        source = {"format": 1, "fps": cfg.fps, "trials": ids,
                  "source_digest": digest({"dataset": ref, "fps": cfg.fps, "trials": ids,
                                           "skip_no_action": cfg.skip_no_action,
                                           "objects": [objects[t] for t in ids],
                                           "data_file_mb": cfg.data_file_mb, "chunks_size": cfg.chunks_size})}
        found = _existing(out, source)
        if found is not None:
            return found
        tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
        try:  # where it cannot write, say so before reading every trial
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.rmtree(tmp, ignore_errors=True)
            (tmp / "meta").mkdir(parents=True)
        except OSError as exc:
            raise InputError(f"{out}: cannot write the export there ({exc.strerror or exc})") from None
        try:
            episodes, skipped = _read_episodes(store, ids, objects, cfg, progress)
            files = _write(tmp, episodes, cfg, ref, {**source, "skipped": skipped}, progress)
            os.replace(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return LeRobotExport(out, ref, len(episodes), sum(len(e.state) for e in episodes),
                         tuple(dict.fromkeys(e.task for e in episodes)), cfg.fps, files, "written",
                         tuple(skipped))


__all__ = ["CODEBASE_VERSION", "LeRobotExport", "LeRobotExportConfig", "export_lerobot", "feature_stats"]
