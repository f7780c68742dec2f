"""``cutlab ingest``: find what the user gave us, read and validate it, store it canonically.

Inputs, detected per path:

* a canonical cutlab MCAP file (it has the ``cutlab.trial`` metadata record): stored as it is;
* a foreign ROS 2 recording: a bare ``.mcap`` with ROS 2 messages, or a rosbag2 folder
  (``metadata.yaml`` + ``.mcap`` storage), its topics mapped to the canonical roles;
* a ROS 1 bag (``.bag``), read through ``rosbags`` with the same roles and checks;
* a ``rostopic echo -p`` CSV run folder (``positions.txt``, ``forces.txt``, ...), object and gains
  from a descriptions file when given;
* a folder holding any of these, searched recursively.

Each input is validated and ingested on its own: a bad file is rejected with a one-line reason and
does not stop the others. Nothing is passed over in silence: in a folder, a file that looks like part
of a recording but cannot be read on its own (a ``.db3`` without its ``metadata.yaml``, an unfinished
``.bag.active``) is rejected with why, and any other file is listed as ignored (not a recording).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cutlab.errors import InputError
from cutlab.progress import Progress, tell
from cutlab.store.trials import TrialStore, sha256_file
from cutlab.trial import TrialLog

KIND_MCAP = "mcap"
KIND_ROSBAG2 = "rosbag2"
KIND_ROSBAG1 = "rosbag1"
KIND_CSV = "rostopic-csv"
KIND_UNKNOWN = "unknown"
KIND_IGNORED = "ignored"  # a file in a searched folder that is no recording (a README, a CSV table)
KIND_LINK = "link"  # a symbolic link met in a searched folder: refused, as inside bags and CSV runs
KIND_SPECIAL = "special"  # a pipe, socket or device: never opened (a FIFO would block the ingest)
KIND_CSV_PART = "rostopic-csv-part"  # a folder with some of a CSV run's required files: refused by name

#: Files that belong to recordings but cannot be read alone: why, and what to do.
PARTIAL_RECORDINGS = {
    ".db3": "a rosbag2 sqlite3 file without its metadata.yaml beside it: ingest the bag's folder, or "
            "recreate metadata.yaml with `ros2 bag reindex`",
    ".active": "an unfinished recording (the recorder was still writing, or was killed): reindex it "
               "(`rosbag reindex` for a ROS 1 bag) and ingest the result",
    ".zst": "a compressed file: decompress it (`zstd -d`) and ingest the result",
    ".bz2": "a compressed file: decompress it (`bunzip2`) and ingest the result",
}


@dataclass
class IngestOptions:
    """How to read foreign inputs.

    Attributes:
        topic_map: canonical role -> topic name, for ROS 2 recordings (other roles auto-detected).
        descriptions: run id ("06_05/12") -> description, for rostopic CSV runs.
        object_name: object class of inputs that do not say (CSV runs without a description,
            ROS 2 bags).
        tf_frames: for ROS 2 recordings whose pose is only in /tf: the child frame's pose in the
            parent frame (:mod:`cutlab.ingest.tf`).
    """

    topic_map: dict[str, str] | None = None
    descriptions: dict[str, Any] | None = None
    object_name: str | None = None
    tf_frames: tuple[str, str] | None = None  # (parent, child): the pose from /tf
    aux_topics: dict[str, str] | None = None  # aux name -> topic of any type (cutlab.ingest.generic)
    force_only: bool = False  # ROS recordings: store the wrench alone, no pose (cutlab.trial.POSE_KEY)


@dataclass
class IngestResult:
    """What happened to one input."""

    path: str
    kind: str
    status: str  # added | duplicate | rejected | ignored
    trial_id: str | None = None
    object: str | None = None
    reason: str | None = None
    samples: int | None = None
    duration_s: float | None = None
    warning: str | None = None  # stored, but something in it contradicts itself (e.g. its gain)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if v is not None}


@dataclass
class IngestSummary:
    results: list[IngestResult] = field(default_factory=list)

    @property
    def rejected(self) -> list[IngestResult]:
        return [r for r in self.results if r.status == "rejected"]

    @property
    def ignored(self) -> list[IngestResult]:
        return [r for r in self.results if r.status == "ignored"]

    def counts(self) -> dict[str, int]:
        out = {"added": 0, "duplicate": 0, "rejected": 0, "ignored": 0}
        for r in self.results:
            out[r.status] += 1
        return out

    @property
    def stored_nothing(self) -> bool:
        """Nothing was added or found already stored: an ingest that read nothing is a failure."""
        return not any(r.status in ("added", "duplicate") for r in self.results)


def _is_csv_run(path: Path) -> bool:
    from cutlab.ingest.rostopic_csv import is_run_folder

    return is_run_folder(path)


def _csv_run_missing(path: Path) -> list[str]:
    """The required files a folder holding some (not all) of a CSV run's lacks, else []."""
    from cutlab.ingest.rostopic_csv import REQUIRED_FILES

    missing = [name for name in REQUIRED_FILES if not (path / name).exists()]
    return missing if len(missing) < len(REQUIRED_FILES) else []


def discover(paths: Iterable[Path]) -> list[tuple[Path, str]]:
    """Expand the user's paths into (input, kind) pairs, in a stable order."""
    found: list[tuple[Path, str]] = []
    for path in paths:
        if not path.exists():
            found.append((path, KIND_UNKNOWN))
        elif path.is_file():
            found.append((path, _file_kind(path)))
        elif not path.is_dir():
            found.append((path, KIND_SPECIAL))
        elif (path / "metadata.yaml").exists():
            found.append((path, KIND_ROSBAG2))
        elif _is_csv_run(path):
            found.append((path, KIND_CSV))
        else:
            inside = _discover_tree(path)
            found.extend(inside or [(path, KIND_UNKNOWN)])  # an empty folder is rejected, not passed over
    return found


def _file_kind(path: Path) -> str:
    return {".mcap": KIND_MCAP, ".bag": KIND_ROSBAG1}.get(path.suffix, KIND_UNKNOWN)


#: cutlab's own companions of the trial logs in a folder it wrote: a collection's collect.json and an
#: MPC trial's sidecar (``*.mpc.npz``). Not recordings, not the user's: passed over, not listed.
COMPANIONS = ("collect.json",)
COMPANION_SUFFIXES = (".mpc.npz",)


def _found_file_kind(path: Path) -> str | None:
    """The kind of a file met in a searched folder: a recording, a part of one (unknown: rejected
    with why) or anything else (ignored, and listed as such); a link or a file that is not a regular
    one is refused without being opened; None for cutlab's own companions (:data:`COMPANIONS`)."""
    if path.name in COMPANIONS or path.name.endswith(COMPANION_SUFFIXES):
        return None
    if path.is_symlink():
        return KIND_LINK
    if not path.is_file():
        return KIND_SPECIAL
    kind = _file_kind(path)
    if kind != KIND_UNKNOWN or path.name.startswith("."):
        return kind
    return KIND_UNKNOWN if path.suffix in PARTIAL_RECORDINGS else KIND_IGNORED


def _discover_tree(root: Path) -> list[tuple[Path, str]]:
    """Bags and run folders are taken whole (not searched inside); elsewhere every file, by its kind
    (:func:`_found_file_kind`; hidden files and folders are passed over)."""
    out: list[tuple[Path, str]] = []
    for folder, subdirs, files in os.walk(root):
        here = Path(folder)
        if here != root and (here / "metadata.yaml").exists():
            out.append((here, KIND_ROSBAG2))
            subdirs.clear()
        elif here != root and _is_csv_run(here):
            out.append((here, KIND_CSV))
            subdirs.clear()
        elif _csv_run_missing(here):  # a run with a file lost: said so, not its other files ignored
            out.append((here, KIND_CSV_PART))
            subdirs.clear()
        else:
            kinds = ((here / f, _found_file_kind(here / f)) for f in files if not f.startswith("."))
            out.extend((p, kind) for p, kind in kinds if kind is not None)
            subdirs[:] = sorted(d for d in subdirs if not d.startswith("."))
    return sorted(out)


def _has_cutlab_metadata(path: Path) -> bool:
    """True if an MCAP file carries the ``cutlab.trial`` metadata record (a canonical log)."""
    from cutlab.logs.trial_mcap import read_metadata

    try:
        read_metadata(path)
    except InputError as exc:
        # Only a file without the record is foreign; a damaged record is a damaged cutlab log.
        if "metadata record, found 0" in str(exc):
            return False
        raise
    return True


def _run_id(folder: Path) -> str:
    return "/".join(folder.resolve().parts[-2:])


def ingest_one(store: TrialStore, path: Path, kind: str, options: IngestOptions) -> IngestResult:
    """Read, validate and store one input; a bad input becomes a ``rejected`` result."""
    from cutlab.ingest.validate import validate_log
    from cutlab.logs.trial_mcap import read_log

    shown = str(path)
    if kind == KIND_IGNORED:
        return IngestResult(shown, kind, "ignored", reason="not a recording (expected a .mcap file, a ROS 1 "
                            ".bag, a rosbag2 folder or a rostopic CSV run folder)")
    try:
        if kind == KIND_CSV_PART:
            from cutlab.ingest.rostopic_csv import REQUIRED_FILES

            missing = ", ".join(_csv_run_missing(path))
            raise InputError(f"{shown}: a rostopic CSV run folder without {missing} "
                             f"(a run needs {' and '.join(REQUIRED_FILES)})")
        if kind == KIND_SPECIAL:
            raise InputError(f"{shown}: not a regular file (a pipe, socket or device): cutlab reads only "
                             "files")
        if kind == KIND_LINK:
            raise InputError(f"{shown}: a symbolic link (to {os.path.realpath(path)}) inside the folder: "
                             "links are not followed there (as inside bags); ingest the file itself")
        if kind == KIND_UNKNOWN:
            if not path.exists():
                raise InputError(f"{shown}: no such file or folder")
            partial = PARTIAL_RECORDINGS.get(path.suffix)
            if partial is not None:
                raise InputError(f"{shown}: {partial}")
            if path.is_dir():
                raise InputError(f"{shown}: an empty folder (no recordings in it)")
            raise InputError(f"{shown}: unknown format (expected a .mcap file, a ROS 1 .bag, a rosbag2 "
                             "folder or a rostopic CSV run folder)")
        if kind == KIND_MCAP and _has_cutlab_metadata(path):
            log = read_log(path)
            validate_log(log, shown)
            stored = store.put_canonical(path, log, path.name)
            kind = "cutlab"
        elif kind in (KIND_MCAP, KIND_ROSBAG2, KIND_ROSBAG1):
            from cutlab.ingest.ros1 import read_ros1
            from cutlab.ingest.ros2 import read_ros2

            read = read_ros1 if kind == KIND_ROSBAG1 else read_ros2
            log = read(path, options.topic_map, object_name=options.object_name,
                       tf_frames=options.tf_frames, aux_topics=options.aux_topics,
                       force_only=options.force_only)
            validate_log(log, shown)
            prov = log.info.provenance
            src = prov.get("source_sha256") or (sha256_file(path) if path.is_file() else "")
            stored = store.put_log(log, prov.get("format", kind), src, path.name)
        else:
            from cutlab.ingest.rostopic_csv import read_run

            run_id = _run_id(path)
            desc = (options.descriptions or {}).get(run_id)
            if options.descriptions is not None and desc is None and options.object_name is None:
                raise InputError(f"{shown}: run {run_id} is not in the descriptions file "
                                 "(pass --object to name its object)")
            log = read_run(path, desc, object_name=options.object_name, run_id=run_id)
            validate_log(log, shown)
            prov = log.info.provenance
            stored = store.put_log(log, KIND_CSV, prov.get("source_sha256", ""), run_id)
    except InputError as exc:
        reason = str(exc)
        if reason.startswith(shown + ": "):
            reason = reason[len(shown) + 2:]
        return IngestResult(shown, kind, "rejected", reason=reason)
    warning = _gain_warning(log, stored.row.source_name)
    if stored.added:  # said once, when the trial is stored
        warning = "; ".join(filter(None, [warning, _frame_warning(log)])) or None
        if stored.row.object == "unknown":
            warning = "; ".join(filter(None, [warning, (
                f"stored as 'unknown': nothing named its object (pass --object, or `cutlab trials relabel "
                f"{stored.trial_id[:12]} --object NAME`); dataset versions leave it out unless "
                "--include-unknown")]))
    else:
        warning = _relabel_warning(store, stored.trial_id, log) or warning
        if stored.same_messages:
            warning = "; ".join(filter(None, [
                f"the same recording as trial {stored.trial_id[:12]}, stored from {stored.row.source_name} "
                f"({stored.row.format}): its messages are identical, so it is that trial", warning]))
    return IngestResult(shown, kind, "added" if stored.added else "duplicate",
                        trial_id=stored.trial_id, object=stored.row.object,
                        samples=stored.row.samples, duration_s=round(stored.row.duration_s, 3),
                        warning=warning)


def _frame_warning(log: TrialLog) -> str | None:
    """Forces and positions recorded in different frames, or a role in several: cutlab uses the
    values as recorded, in one frame, so say so."""
    frame_ids = log.info.provenance.get("frame_ids")
    recorded = frame_ids if isinstance(frame_ids, dict) else {}

    def frame_of(role: str) -> str:
        # What the messages said, where they said one thing: an empty frame_id stays empty (the
        # stored log's default frame is not what was recorded).
        ids = recorded.get(role)
        return ids[0] if isinstance(ids, list) and len(ids) == 1 else log.frames.get(role, "world")

    def named(frame: str) -> str:
        return f"'{frame}'" if frame else "no frame (an empty frame_id)"

    frames = {r: frame_of(r) for r in ("ee_pose", "wrench") if r in log.series}
    several = [r for r, f in recorded.items() if isinstance(f, list) and len(f) > 1]
    notes = []
    if len(set(frames.values())) > 1:
        notes.append(f"forces are in {'frame ' if frames['wrench'] else ''}{named(frames['wrench'])}, "
                     f"positions in {named(frames['ee_pose'])}: cutlab uses them as recorded, as if in "
                     "one frame (no transform is applied)")
    if several:
        notes.append(f"{', '.join(several)} recorded in several frames (kept in the provenance)")
    return "; ".join(notes) or None


def _relabel_warning(store: TrialStore, trial_id: str, log: TrialLog) -> str | None:
    """A trial stored before from the same input, read differently this time (another object
    class, topic map or description): the stored trial is kept as it is (dataset versions select
    by it), and this says so, naming how to change what can be changed."""
    stored = store.catalog.trial(trial_id)
    if stored is None:
        return None
    notes, info = [], log.info
    wanted = info.object
    if wanted is not None and stored.object != wanted:
        notes.append(f"already stored as '{stored.object}' (trial {trial_id[:12]}); the label '{wanted}' of "
                     f"this ingest was not applied (`cutlab trials relabel {trial_id[:12]} --object "
                     f"{wanted}` corrects it; dataset versions keep the label they were made with)")
    topics = info.provenance.get("topics")
    if topics is not None and stored.provenance.get("topics") not in (None, topics):
        notes.append(f"trial {trial_id[:12]} was converted with the topics {stored.provenance['topics']}; "
                     f"this ingest's {topics} were not applied (a stored trial never changes)")
    params = info.controller_params
    if params and stored.params and params != stored.params:
        notes.append(f"trial {trial_id[:12]} is stored with the gains {stored.params}; this ingest's "
                     f"description {params} was not applied (a stored trial never changes)")
    return "; ".join(notes) or None


def _gain_warning(log: TrialLog, name: str) -> str | None:
    """A real run whose described K_a contradicts the gain its logs identify (cutlab.gains)."""
    from cutlab.gains import gain_conflict, identify

    params = log.info.controller_params
    if log.info.source != "real" or "k_a" not in params:
        return None
    try:
        # The conflict needs only the reference-force law, not the arm's velocity check.
        conflict = gain_conflict(identify(log, params["k_a"], check_velocity=False))
    except InputError:
        return None  # nothing to identify from: the description is all there is
    return f"run {name}: {conflict}; calibrate replays it with the identified gain" if conflict else None


def ingest(store: TrialStore, paths: Iterable[Path], options: IngestOptions,
           progress: Progress | None = None,
           on_result: Callable[[IngestResult], None] | None = None) -> IngestSummary:
    """Ingest every input found under ``paths``: ``progress("ingest", done, total)`` and
    ``on_result(result)`` after each."""
    summary = IngestSummary()
    found = discover(paths)
    tell(progress, "ingest", 0, len(found))
    for i, (path, kind) in enumerate(found):
        result = ingest_one(store, path, kind, options)
        summary.results.append(result)
        if on_result:
            on_result(result)
        tell(progress, "ingest", i + 1, len(found))
    return summary
