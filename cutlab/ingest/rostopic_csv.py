"""Read real cutting runs exported with ``rostopic echo -p`` (ROS 1 CSV) into :class:`TrialLog`.

A run folder (``<date>/<run>/``, as in ``shared/real-cutting``) holds one CSV file per topic, each
with a header line and one line per message, first column ``%time`` (receive time, ns):

========================  ================================  ===========================================
file                      ROS 1 type                        becomes
========================  ================================  ===========================================
``positions.txt``         ``geometry_msgs/Vector3Stamped``  role ``ee_pose`` (orientation: identity)
``forces.txt``            ``geometry_msgs/WrenchStamped``   role ``wrench``
``f_ref.txt``             ``geometry_msgs/Vector3Stamped``  role ``reference_force`` (optional file)
``trajectory.txt``        ``std_msgs/Float64``              aux series ``desired_y`` (optional file)
``velocities.txt``        ``std_msgs/Float64MultiArray``    attachment only (7 joint velocities)
========================  ================================  ===========================================

Sample times are ``field.header.stamp`` where the file has it (and it is not all zero), else
``%time``. Values are kept exactly as recorded (float64 parse of the text): no resampling, no sorting,
no taring or rotation; whether the times are strictly increasing is for the validator to judge.
Every ``.txt`` file of the folder is attached zstd-compressed as ``source/<name>.zst``, so the
original bytes can always be recovered, and its sha256 is kept in the provenance.

The same folder always gives an equal :class:`TrialLog` (no absolute paths, no clock reads), so the
store can content-address it. Every problem with the input raises :class:`InputError` naming the
file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import zstandard

from cutlab.errors import InputError
from cutlab.trial import Series, TrialLog

PathLike = str | os.PathLike[str]

#: Files that make a folder a run folder.
REQUIRED_FILES = ("forces.txt", "positions.txt")
#: The largest text file of a run read (bytes): checked before reading, so a huge (or sparse) file
#: is refused at once instead of read whole. The published runs' files are under 0.5 MB; 512 MiB
#: holds hours of a 1 kHz topic.
MAX_FILE_BYTES = 512 * 2**20
#: Robot and sensor of the published runs.
ROBOT = "ABB YuMi IRB 14000, OptoForce 6-axis F/T sensor"
#: Media type and compression level of the attached original files.
ATTACHMENT_MEDIA_TYPE = "application/zstd"
# Level 3: 5 % larger than level 10 at a fifth of the time (0.4 s vs 1.9 s for all 34 runs).
ZSTD_LEVEL = 3
ATTACHMENT_PREFIX = "source/"

_TIME = "%time"
_STAMP = "field.header.stamp"
_VEC3 = ("field.vector.x", "field.vector.y", "field.vector.z")
_WRENCH = (
    "field.wrench.force.x",
    "field.wrench.force.y",
    "field.wrench.force.z",
    "field.wrench.torque.x",
    "field.wrench.torque.y",
    "field.wrench.torque.z",
)

#: How each parsed file is read: value columns, and where it goes in the TrialLog.
_FILES: dict[str, tuple[tuple[str, ...], str, str]] = {
    # file name: (value columns, "series" | "aux", role or aux name)
    "positions.txt": (_VEC3, "series", "ee_pose"),
    "forces.txt": (_WRENCH, "series", "wrench"),
    "f_ref.txt": (_VEC3, "series", "reference_force"),
    "trajectory.txt": (("field.data",), "aux", "desired_y"),
}

_DESCRIPTION_HEADER = (
    "Folder name",
    "Ka",
    "Duration (s)",
    "Sawing range (m)",
    "Repetitions",
    "Z decrements (m)",
    "Object",
)
_DECIMAL_RE = re.compile(r"[+-]?(?:\d+(?:[.,]\d*)?|[.,]\d+)(?:[eE][+-]?\d+)?")
_INT_RE = re.compile(r"[+-]?\d+")
_NA_TEXT = ["nan", "NaN", "NAN", "-nan", "+nan"]


# --------------------------------------------------------------------------------------------------
# descriptions.csv


@dataclass(frozen=True)
class RunDescription:
    """One row of ``descriptions.csv``: the fixed-trajectory controller a run was recorded with.

    Attributes:
        run: folder name, ``<date>/<run>`` (e.g. ``"06_05/12"``).
        object: what was cut (``"carrot"``, ``"potato"``, ``"unknown"``).
        k_a: admittance gain ``K_a`` (m/(s N)).
        stroke_duration: duration of one sawing stroke (s).
        sawing_range: commanded sawing range along Y (m).
        repetitions: strokes per Z step.
        z_decrement: commanded Z step per stroke (m).

    The numbers are ``None`` for a run published without a description (12_05/25).
    """

    run: str
    object: str
    k_a: float | None
    stroke_duration: float | None
    sawing_range: float | None
    repetitions: int | None
    z_decrement: float | None

    @property
    def has_controller(self) -> bool:
        """Whether the controller parameters are known."""
        return self.k_a is not None

    def controller_params(self) -> dict[str, Any]:
        """The parameters as the ``controller.params`` metadata holds them ({} when unknown)."""
        if not self.has_controller:
            return {}
        return {
            "k_a": self.k_a,
            "stroke_duration": self.stroke_duration,
            "sawing_range": self.sawing_range,
            "repetitions": self.repetitions,
            "z_decrement": self.z_decrement,
        }


def _decimal(text: str, where: str, name: str, *, positive: bool) -> float:
    if not _DECIMAL_RE.fullmatch(text):
        raise InputError(f"{where}: {name} {text!r} is not a number")
    value = float(text.replace(",", "."))
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise InputError(f"{where}: {name} {text!r} must be {'> 0' if positive else '>= 0'}")
    return value


def read_descriptions(path: PathLike) -> dict[str, RunDescription]:
    """Read ``descriptions.csv``: semicolon-separated, decimal commas, one row per run.

    The header must be ``Folder name;Ka;Duration (s);Sawing range (m);Repetitions;Z decrements (m);Object``.
    A row has either all five numbers or none (a run without a description); ``Ka``, the duration
    and the range are > 0, the Z decrement >= 0, the repetitions an integer >= 1. Blank lines are
    skipped.

    Returns:
        run (``"06_05/12"``) -> :class:`RunDescription`, in file order.

    Raises:
        InputError: unreadable file, wrong header, a row with the wrong number of fields, a bad
            number, a duplicate run or no rows; the message names the file and the line.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read descriptions: {exc.strerror or exc}") from exc
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text (byte {exc.start})") from exc
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise InputError(f"{path}: empty file, expected the header {';'.join(_DESCRIPTION_HEADER)!r}")
    header = tuple(f.strip() for f in lines[0].split(";"))
    if header != _DESCRIPTION_HEADER:
        raise InputError(f"{path}: line 1: header {lines[0]!r} is not {';'.join(_DESCRIPTION_HEADER)!r}")
    out: dict[str, RunDescription] = {}
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        where = f"{path}: line {lineno}"
        fields = [f.strip() for f in line.split(";")]
        if len(fields) != len(_DESCRIPTION_HEADER):
            raise InputError(f"{where}: expected {len(_DESCRIPTION_HEADER)} fields, found {len(fields)}")
        run, ka, duration, sawing, reps, z_dec, obj = fields
        if not run or run.startswith("/") or ".." in run.split("/"):
            raise InputError(f"{where}: bad folder name {run!r}")
        if not obj:
            raise InputError(f"{where}: empty object for run {run}")
        if run in out:
            raise InputError(f"{where}: run {run} is described twice")
        numbers = (ka, duration, sawing, reps, z_dec)
        if not any(numbers):
            out[run] = RunDescription(run, obj, None, None, None, None, None)
            continue
        if not all(numbers):
            missing = [h for h, v in zip(_DESCRIPTION_HEADER[1:6], numbers, strict=True) if not v]
            raise InputError(f"{where}: run {run} lacks {', '.join(missing)} (give all numbers or none)")
        if not _INT_RE.fullmatch(reps) or int(reps) < 1:
            raise InputError(f"{where}: Repetitions {reps!r} is not an integer >= 1")
        out[run] = RunDescription(
            run=run,
            object=obj,
            k_a=_decimal(ka, where, "Ka", positive=True),
            stroke_duration=_decimal(duration, where, "Duration (s)", positive=True),
            sawing_range=_decimal(sawing, where, "Sawing range (m)", positive=True),
            repetitions=int(reps),
            z_decrement=_decimal(z_dec, where, "Z decrements (m)", positive=False),
        )
    if not out:
        raise InputError(f"{path}: no runs described (only a header)")
    return out


# --------------------------------------------------------------------------------------------------
# run folders


def is_run_folder(path: PathLike) -> bool:
    """Whether ``path`` is a folder holding at least ``forces.txt`` and ``positions.txt`` (a run folder,
    though maybe a broken one)."""
    p = Path(path)
    # exists(), not is_file(): a folder named forces.txt makes a broken run, refused by name, not a
    # folder searched (and silently found empty).
    return p.is_dir() and all((p / name).exists() for name in REQUIRED_FILES)


def find_run_folders(root: PathLike) -> list[Path]:
    """Every run folder under ``root`` (recursive, sorted); ``[root]`` if ``root`` is one itself.

    Raises:
        InputError: ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: not a folder")
    if is_run_folder(root):
        return [root]
    found: list[Path] = []
    for dirpath, dirnames, _ in os.walk(root):
        dirnames.sort()
        here = Path(dirpath)
        if here != root and is_run_folder(here):
            found.append(here)
            dirnames.clear()  # a run folder's subfolders are not runs of their own
    return sorted(found)


# --------------------------------------------------------------------------------------------------
# one CSV file


def _diagnose(
    path: Path, data: bytes, columns: list[str], times: tuple[str, ...], values: tuple[str, ...]
) -> str:
    """The first thing wrong with a CSV body pandas could not read (slow path, errors only)."""
    index = {c: i for i, c in enumerate(columns)}
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.decode("utf-8", errors="replace").rstrip("\r")
        if not line.strip():
            return f"line {lineno} is empty"
        fields = line.split(",")
        if len(fields) != len(columns):
            return (
                f"line {lineno} has {len(fields)} fields, the header has {len(columns)} "
                f"(truncated or ragged line)"
            )
        for col in times:
            text = fields[index[col]].strip()
            if not _INT_RE.fullmatch(text):
                return f"line {lineno}, column {col}: {text!r} is not an integer time in ns"
            if not -(2**63) <= int(text) < 2**63:
                return f"line {lineno}, column {col}: {text!r} does not fit in int64 ns"
        for col in values:
            text = fields[index[col]].strip()
            try:
                float(text)
            except ValueError:
                return f"line {lineno}, column {col}: {text!r} is not a number"
    return "cannot parse"


def _int_times(
    path: Path,
    data: bytes,
    columns: list[str],
    times: tuple[str, ...],
    values: tuple[str, ...],
    column: pd.Series,
) -> np.ndarray:
    """A time column's text as exact int64 ns (no float64 on the way)."""
    try:
        return np.asarray(column.to_numpy(dtype=str)).astype(np.int64)
    except (ValueError, OverflowError) as exc:
        raise InputError(f"{path}: {_diagnose(path, data, columns, times, values)}") from exc


def _read_csv(path: Path, data: bytes, values: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, str]:
    """Parse one ``rostopic echo -p`` file: ``(t_ns, values N x k, name of the time column)``."""
    if not data:
        raise InputError(f"{path}: empty file")
    if not data.endswith(b"\n"):
        nlines = data.count(b"\n") + 1
        raise InputError(
            f"{path}: truncated: the last line (line {nlines}) does not end with a newline "
            f"(file cut mid-line?)"
        )
    # Some published files end with one blank line after the last sample (e.g. 12_05/03
    # forces.txt): trailing blank lines are not samples. Blank lines elsewhere are an error.
    data = data.rstrip(b" \t\r\n") + b"\n"
    if data == b"\n":
        raise InputError(f"{path}: empty file (only blank lines)")
    head_end = data.index(b"\n")
    try:
        header = data[:head_end].decode("utf-8").rstrip("\r")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: line 1: header is not UTF-8 text") from exc
    columns = header.split(",")
    if columns[0] != _TIME:
        raise InputError(
            f"{path}: line 1: not a rostopic echo -p header (first column {columns[0]!r}, expected {_TIME!r})"
        )
    if len(set(columns)) != len(columns):
        raise InputError(f"{path}: line 1: repeated column names in the header")
    missing = [c for c in values if c not in columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (header: {header})")
    time_col = _STAMP if _STAMP in columns else _TIME
    times = tuple(dict.fromkeys([_TIME, time_col]))
    nrows = data.count(b"\n") - 1
    if nrows == 0:
        raise InputError(f"{path}: no samples (only a header)")
    # pandas ignores extra fields when usecols is given, and skips blank lines: count them here.
    if data.count(b",") != (len(columns) - 1) * (nrows + 1):
        raise InputError(f"{path}: {_diagnose(path, data, columns, times, values)}")
    usecols = [*times, *values]
    try:
        frame = pd.read_csv(
            io.BytesIO(data),
            engine="c",
            usecols=usecols,
            # Times as text, converted exactly below: pandas' int64 parse would accept "1.5e18"
            # or "1588857079993100000.0" through float64 and round them silently.
            dtype={**{c: str for c in times}, **{c: np.float64 for c in values}},
            keep_default_na=False,
            na_values={c: _NA_TEXT for c in values},
            skip_blank_lines=False,
        )
    except Exception as exc:  # pandas raises ValueError, ParserError, OverflowError, ...
        detail = _diagnose(path, data, columns, times, values)
        if detail == "cannot parse":
            detail = f"cannot parse: {exc}"
        raise InputError(f"{path}: {detail}") from exc
    if len(frame) != nrows:
        raise InputError(f"{path}: {_diagnose(path, data, columns, times, values)}")
    # Both clocks are checked (the file must be well formed); the header stamp is used if present.
    parsed = {c: _int_times(path, data, columns, times, values, frame[c]) for c in times}
    t_ns = parsed[time_col]
    if time_col == _STAMP and not t_ns.any():
        # A publisher that never fills header.stamp: the receive time is the only clock.
        time_col = _TIME
        t_ns = parsed[_TIME]
    vals = np.ascontiguousarray(frame[list(values)].to_numpy(dtype=np.float64), dtype=np.float64)
    return t_ns, vals, time_col


# --------------------------------------------------------------------------------------------------
# one run


def _compress(data: bytes) -> bytes:
    """zstd, single-threaded, content size in the frame: the same bytes every time."""
    return zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True, threads=0).compress(data)


def source_sha256(files: dict[str, str]) -> str:
    """Hash of a run's files: sha256 over ``"<name>\\0<file sha256 hex>\\n"`` for the names, sorted."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(f"{name}\0{files[name]}\n".encode())
    return h.hexdigest()


def _default_run_id(folder: Path) -> str:
    parts = Path(os.path.abspath(folder)).parts  # normalises "." and "..", keeps symlinked names
    return "/".join(parts[-2:]) if len(parts) >= 2 else parts[-1]


def read_run(
    folder: PathLike,
    description: RunDescription | None = None,
    object_name: str | None = None,
    run_id: str | None = None,
) -> TrialLog:
    """Read one run folder into a :class:`TrialLog` (``source: real``).

    Args:
        folder: the run folder (holds at least ``forces.txt`` and ``positions.txt``).
        description: the run's row of ``descriptions.csv``; gives the object and the controller.
        object_name: the object when there is no description (else ``"unknown"``).
        run_id: the run's name in the metadata; default the folder's last two path components
            joined with ``/`` (``"06_05/12"``).

    Returns:
        series ``ee_pose`` (identity orientation), ``wrench``, ``reference_force`` (if
        ``f_ref.txt`` exists); aux ``desired_y`` (if ``trajectory.txt`` exists); every ``.txt``
        file attached as ``source/<name>.zst``; metadata as described in the module docstring.

    Raises:
        InputError: missing required file, empty, truncated or unparsable file, missing column.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    for name in REQUIRED_FILES:
        if (folder / name).exists() and not (folder / name).is_file():
            raise InputError(f"{folder / name}: is a folder, not the {name} of a rostopic CSV run")
        if not (folder / name).is_file():
            raise InputError(f"{folder / name}: missing (a run folder needs {' and '.join(REQUIRED_FILES)})")

    try:
        names = sorted(
            e.name
            for e in os.scandir(folder)
            if e.name.endswith(".txt") and not e.name.startswith(".") and e.is_file()
        )
    except OSError as exc:
        raise InputError(f"{folder}: cannot list the folder: {exc.strerror or exc}") from exc
    raw: dict[str, bytes] = {}
    root = folder.resolve()
    for name in names:
        target = (folder / name).resolve()
        if not target.is_relative_to(root):  # a link out of the run: never store another file
            raise InputError(f"{folder / name}: a link to {target}, outside the run folder; copy the file "
                             "in or remove the link")
        try:
            size = (folder / name).stat().st_size
            if size > MAX_FILE_BYTES:
                raise InputError(f"{folder / name}: {size / 2**20:.0f} MiB, more than the "
                                 f"{MAX_FILE_BYTES // 2**20} MiB a run's file may be (hours of a 1 kHz "
                                 "topic); a file this size is not a rostopic echo of one cut")
            raw[name] = (folder / name).read_bytes()
        except OSError as exc:
            raise InputError(f"{folder / name}: cannot read: {exc.strerror or exc}") from exc

    series: dict[str, Series] = {}
    aux: dict[str, Series] = {}
    time_sources: dict[str, str] = {}
    for name, (values, kind, role) in _FILES.items():
        if name not in raw:
            continue
        t_ns, vals, time_col = _read_csv(folder / name, raw[name], values)
        time_sources[name] = time_col
        if role == "ee_pose":
            quat = np.zeros((len(t_ns), 4))
            quat[:, 3] = 1.0
            vals = np.ascontiguousarray(np.hstack([vals, quat]))
        (series if kind == "series" else aux)[role] = Series(t_ns, vals)

    file_sha = {name: hashlib.sha256(data).hexdigest() for name, data in raw.items()}
    attachments = {
        f"{ATTACHMENT_PREFIX}{name}.zst": (ATTACHMENT_MEDIA_TYPE, _compress(data))
        for name, data in raw.items()
    }
    if description is not None and description.has_controller:
        controller = {"name": "fixed", "params": description.controller_params()}
    else:
        controller = {"name": "unknown", "params": {}}
    obj = (description.object if description is not None else None) or object_name or "unknown"
    metadata: dict[str, Any] = {
        "source": "real",
        "object": obj,
        "run": run_id if run_id is not None else _default_run_id(folder),
        "controller": controller,
        "rates": {role: round(s.rate_hz, 3) for role, s in series.items()},
        "pose_orientation": "not recorded",
        "robot": ROBOT,
        "provenance": {
            "format": "rostopic-csv",
            "source_sha256": source_sha256(file_sha),
            "source_files": file_sha,
            "time_source": time_sources,
        },
    }
    return TrialLog(series=series, aux=aux, metadata=metadata, attachments=attachments)
