"""Write and read one trial as an MCAP file (profile ``ros2``, CDR messages, zstd chunks).

A file holds one :class:`~cutlab.trial.TrialLog`: each canonical role on its own topic and clock
(``cutlab.logs.topics.ROLE_TOPICS``), ``sim[name]`` on ``/cutlab/sim/<name>`` and ``aux[name]`` on
``/cutlab/aux/<name>`` (width 1: ``std_msgs/msg/Float64``, width 3: ``Vector3Stamped``), the
``cutlab.trial`` metadata record (the format version, then each top-level key as JSON text) and
every attachment with its media type. A stamped message's header stamp, log time and publish time
are its sample time; Float64 messages carry theirs in the log time alone.

Messages of all topics are merged in log-time order, ties in the fixed topic order (roles as in
``ROLE_TOPICS``, then sim and aux topics by name), with the bulk numpy layout of
:mod:`cutlab.logs.mcap_write`, so the same log always gives the same bytes. A rig trial
(:class:`~cutlab.trial.TrialRecord`, one clock) is the special case :func:`write_trial`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from mcap.records import Attachment, Metadata

from cutlab import __version__
from cutlab.errors import InputError
from cutlab.logs import cdr, layouts, msgdefs, topics
from cutlab.logs.mcap_read import ChannelData, McapContents, input_errors, read_mcap
from cutlab.logs.mcap_write import AttachmentData, Stream, encode_mcap, write_atomic
from cutlab.trial import (
    ROLE_WIDTHS,
    Plans,
    Series,
    TrialInfo,
    TrialLog,
    TrialRecord,
    record_to_log,
    required_roles,
)

_LIBRARY = f"cutlab/{__version__}"
#: Rate (Hz) ``/tf`` is written at, at most about: every pose sample up to 1.5x this rate.
_TF_RATE_HZ = 100.0

PathLike = str | os.PathLike


# ----------------------------------------------------------------------------------- writing


def _times(label: str, t_ns: Any) -> np.ndarray:
    """``N`` int64 sample times, checked to be valid non-decreasing MCAP log times."""
    t = np.asarray(t_ns)
    if t.ndim != 1 or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"{label}.t_ns must be a 1-D integer array, got {t.dtype} {t.shape}")
    t = t.astype(np.int64, copy=False)
    if t.size and t.min() < 0:
        raise ValueError(f"{label}.t_ns must be >= 0 (MCAP log times are unsigned)")
    if np.any(np.diff(t) < 0):
        raise ValueError(f"{label}.t_ns must be non-decreasing")
    return t


@dataclass(frozen=True)
class _Payloads:
    """A series' CDR payloads, encoded a slice at a time as the writer asks for them (a long log's
    payloads are never all in memory at once)."""

    schema: str
    values: np.ndarray  # n x k float64
    t_ns: np.ndarray  # n int64, also the header stamps
    frame: str = topics.FRAME_ID  # header.frame_id (for /tf, the parent frame)

    @property
    def shape(self) -> tuple[int, int]:
        if self.schema == topics.TF_MESSAGE:
            return (len(self.t_ns), layouts.tf_layout(self.frame, topics.KNIFE_FRAME).size)
        return (len(self.t_ns), cdr.payload_size(self.schema, self.frame))

    def __getitem__(self, rows: slice) -> np.ndarray:
        if self.schema == topics.TF_MESSAGE:
            return layouts.encode_tf(self.t_ns[rows], self.values[rows], self.frame, topics.KNIFE_FRAME)
        return cdr.encode(self.schema, self.values[rows], self.t_ns[rows], self.frame)


def _frame(log: TrialLog, role: str) -> str:
    """A role's header.frame_id: the recorded one (TrialLog.frames; ``""`` where the recording
    named none), else ``world``."""
    frame = log.frames.get(role, topics.FRAME_ID)
    if not isinstance(frame, str) or "\x00" in frame or len(frame.encode()) > 255:
        raise ValueError(f"TrialLog.frames[{role!r}] = {frame!r}: not a frame name")
    return frame


def _object_centre(metadata: dict[str, Any]) -> tuple[float, float, float] | None:
    """The centre of a simulated trial's object (m, world frame): on the table, at its Y offset."""
    inst = metadata.get("object_instance")
    rig = metadata.get("rig")
    if not (isinstance(inst, dict) and isinstance(rig, dict)):
        return None
    shape = (inst.get("instance") or {}).get("shape") if isinstance(inst.get("instance"), dict) else None
    try:
        height = float(shape["height"])
        return 0.0, float(inst.get("y_offset_m", 0.0)), float(rig.get("table_height", 0.0)) + 0.5 * height
    except (TypeError, KeyError, ValueError):
        return None


def _viewer_streams(log: TrialLog) -> list[Stream]:
    """``/tf`` (the knife frame at every pose sample) and ``/cutlab/plan`` (the MPC's plans): what
    Foxglove or RViz draw in 3D; readers of the log take neither (the pose is ``/cutlab/ee_pose``)."""
    out = []
    pose = log.series.get("ee_pose")
    if pose is not None and len(pose):
        # At most about _TF_RATE_HZ: a frame for a viewer, not a signal (a 1 kHz arm's every pose
        # would double a long log's messages for nothing).
        step = max(1, round(pose.rate_hz / _TF_RATE_HZ)) if len(pose) > 1 else 1
        t = _times("TrialLog.series['ee_pose']", pose.t_ns)[::step]
        values = np.ascontiguousarray(pose.values[::step], dtype=np.float64)
        out.append(Stream(topics.TF, topics.TF_MESSAGE, msgdefs.schema_data(topics.TF_MESSAGE), t,
                          _Payloads(topics.TF_MESSAGE, values, t, _frame(log, "ee_pose"))))
    centre = _object_centre(log.metadata)
    if centre is not None and pose is not None and len(pose):
        t0 = np.asarray(pose.t_ns[:1], dtype=np.int64)
        rows = layouts.encode_tf(t0, np.array([[*centre, 0.0, 0.0, 0.0, 1.0]]), _frame(log, "ee_pose"),
                                 topics.OBJECT_FRAME)
        out.append(Stream(topics.TF_STATIC, topics.TF_MESSAGE, msgdefs.schema_data(topics.TF_MESSAGE),
                          t0, rows))
    plans = log.plans
    if plans is not None and len(plans.t_ns):
        t = _times("TrialLog.plans", plans.t_ns)
        positions = np.asarray(plans.positions, dtype=np.float64)
        if positions.ndim != 3 or positions.shape[0] != len(t) or positions.shape[2] != 3:
            raise ValueError(f"TrialLog.plans.positions must be ({len(t)}, P, 3), got {positions.shape}")
        offsets = (np.arange(positions.shape[1], dtype=np.int64) + 1) * int(plans.step_ns)
        rows = layouts.encode_path(t, positions, topics.WORLD_FRAME, offsets)
        out.append(Stream(topics.PLAN, topics.PATH, msgdefs.schema_data(topics.PATH), t, rows))
    return out


def _stream(label: str, topic: str, schema: str, series: Series, frame: str = topics.FRAME_ID) -> Stream:
    """Check one series; its payloads are encoded when written."""
    if not isinstance(series, Series):
        raise ValueError(f"{label} must be a Series, got {type(series).__name__}")
    t = _times(label, series.t_ns)
    width = cdr.message_type(schema).n_values
    values = np.ascontiguousarray(series.values, dtype=np.float64)
    if values.shape != (len(t), width):
        raise ValueError(f"{label}.values must have shape {(len(t), width)}, got {values.shape}")
    if cdr.message_type(schema).stamped:
        try:
            cdr.split_stamps(t[[0, -1]] if len(t) else t)  # sorted: the ends bound every stamp
        except ValueError as exc:
            raise ValueError(f"{label}.t_ns: {exc}") from None
    return Stream(topic, schema, msgdefs.schema_data(schema), t, _Payloads(schema, values, t, frame))


def _named_streams(kind: str, prefix: str, named: dict[str, Series]) -> list[Stream]:
    """The sim or aux series, sorted by name so that the file does not depend on dict order."""
    out = []
    for name in sorted(named):
        label = f"TrialLog.{kind}[{name!r}]"
        if not isinstance(name, str) or not topics.SIM_NAME_RE.fullmatch(name):
            raise ValueError(f"TrialLog.{kind} name {name!r} is not a valid topic name token")
        if not isinstance(named[name], Series):
            raise ValueError(f"{label} must be a Series, got {type(named[name]).__name__}")
        width = np.shape(named[name].values)[1:]
        if width not in ((1,), (3,)):
            raise ValueError(f"{label} must have width 1 or 3, got shape {np.shape(named[name].values)}")
        if prefix == topics.AUX_PREFIX and name in topics.FLAG_SERIES and width == (1,):
            out.append(_flag_stream(label, prefix + name, named[name]))
            continue
        out.append(_stream(label, prefix + name, topics.SERIES_SCHEMAS[width[0]], named[name]))
    return out


def _flag_stream(label: str, topic: str, series: Series) -> Stream:
    """A 0/1 series as std_msgs/msg/Bool (a flag, not a number, for viewers and ROS tools)."""
    t = _times(label, series.t_ns)
    v = np.asarray(series.values, dtype=np.float64).reshape(-1)
    if v.shape != t.shape or not np.all((v == 0.0) | (v == 1.0)):
        raise ValueError(f"{label}: a flag series holds 0 and 1 only")
    rows = layouts.bool_layout().encode(len(t), {"data": v.astype(np.uint8)})
    return Stream(topic, topics.BOOL, msgdefs.schema_data(topics.BOOL), t, rows)


def _log_streams(log: TrialLog) -> list[Stream]:
    """Every topic of ``log`` in channel order."""
    unknown = sorted(set(log.series) - set(topics.ROLE_TOPICS), key=str)
    if unknown:
        raise ValueError(f"TrialLog.series has unknown roles {unknown} (roles: {list(ROLE_WIDTHS)})")
    out = [
        _stream(f"TrialLog.series[{role!r}]", topic, topics.TOPIC_SCHEMAS[topic], log.series[role],
                _frame(log, role))
        for role, topic in topics.ROLE_TOPICS.items()
        if role in log.series
    ]
    out += _viewer_streams(log)
    out += _named_streams("sim", topics.SIM_PREFIX, log.sim)
    return out + _named_streams("aux", topics.AUX_PREFIX, log.aux)


def _metadata_map(metadata: dict[str, Any]) -> dict[str, str]:
    """The ``cutlab.trial`` map: format version, then each top-level key as JSON text."""
    out = {topics.META_FORMAT_KEY: topics.LOG_FORMAT_VERSION}
    for key in sorted(metadata, key=str):
        if not isinstance(key, str) or key == topics.META_FORMAT_KEY:
            raise ValueError(f"TrialLog.metadata key {key!r} is not allowed")
        try:
            out[key] = json.dumps(metadata[key], sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"TrialLog.metadata[{key!r}] is not valid JSON: {exc}") from None
    return out


def _attachment_list(attachments: dict[str, tuple[str, bytes]]) -> list[AttachmentData]:
    """The attachments by name, checked."""
    out = []
    for name in sorted(attachments, key=str):
        entry = attachments[name]
        if not isinstance(name, str) or not name:
            raise ValueError(f"TrialLog.attachments name {name!r} is not a non-empty str")
        if (
            not isinstance(entry, tuple)
            or len(entry) != 2
            or not isinstance(entry[0], str)
            or not isinstance(entry[1], bytes | bytearray | memoryview)
        ):
            raise ValueError(f"TrialLog.attachments[{name!r}] must be (media type str, bytes)")
        out.append(AttachmentData(name, entry[0], bytes(entry[1])))
    return out


def encode_log(log: TrialLog) -> Iterator[Any]:
    """The complete MCAP file of ``log`` as buffers, produced as they are consumed (what
    :func:`write_log` writes). An invalid log raises ValueError here, before the first buffer."""
    return encode_mcap(
        _log_streams(log),
        {topics.METADATA_NAME: _metadata_map(log.metadata)},
        _attachment_list(log.attachments),
        profile=topics.PROFILE,
        library=_LIBRARY,
        schema_encoding=topics.SCHEMA_ENCODING,
        message_encoding=topics.MESSAGE_ENCODING,
    )


def write_log(path: PathLike, log: TrialLog) -> str:
    """Write ``log`` as one canonical MCAP trial log, atomically.

    Args:
        path: destination file (its folder must exist); replaced if it exists.
        log: the trial. Each series' ``t_ns`` must be non-decreasing and >= 0; role series have
            their role's width, sim and aux series width 1 or 3 and names that are one topic-name
            token; metadata values must be JSON; attachments are ``(media type, bytes)``.

    Returns:
        sha256 hex digest of the file's bytes (the same log always gives the same bytes).

    Raises:
        ValueError: the log is invalid (nothing is written).
        OSError: the file could not be written (nothing is left behind).
    """
    return write_atomic(path, encode_log(log))


_RECORD_WIDTHS = {
    "position": 3,
    "orientation": 4,
    "force": 3,
    "torque": 3,
    "reference_force": 3,
    "cmd_vel": 3,
    "desired_position": 3,
}


def _checked_log(record: TrialRecord, mjcf: str | None) -> TrialLog:
    t = np.asarray(record.t_ns)
    if t.ndim != 1:
        raise ValueError(f"TrialRecord.t_ns must be a 1-D integer array, got {t.dtype} {t.shape}")
    for name, width in _RECORD_WIDTHS.items():
        value = getattr(record, name)
        if value is not None and np.shape(value) != (len(t), width):
            raise ValueError(f"TrialRecord.{name} must have shape {(len(t), width)}, got {np.shape(value)}")
    return record_to_log(record, mjcf)


def write_trial(path: PathLike, record: TrialRecord, mjcf: str | None = None) -> str:
    """Write a rig trial: ``write_log(path, record_to_log(record, mjcf))``.

    ``t_ns`` becomes every message's header stamp, log time and publish time; optional arrays
    that are None and empty ``sim`` give no topic; ``mjcf`` is attached as ``rig.xml``.

    Returns:
        sha256 hex digest of the file's bytes.

    Raises:
        ValueError: the record's shapes, times, sim names or metadata are invalid (nothing is
            written).
        OSError: the file could not be written (nothing is left behind).
    """
    return write_log(path, _checked_log(record, mjcf))


def encode_trial(record: TrialRecord, mjcf: str | None = None) -> bytes:
    """The bytes :func:`write_trial` would write (a worker's log, sent to the driver to write)."""
    return b"".join(encode_log(_checked_log(record, mjcf)))


# ----------------------------------------------------------------------------------- reading


def _decode_metadata(path: PathLike, records: list[Metadata]) -> dict[str, Any]:
    """The ``cutlab.trial`` map with JSON values decoded; the format key stays a plain str."""
    found = [m for m in records if m.name == topics.METADATA_NAME]
    if len(found) != 1:
        raise InputError(
            f"{path}: expected one {topics.METADATA_NAME!r} metadata record, found {len(found)}"
        )
    raw = found[0].metadata
    version = raw.get(topics.META_FORMAT_KEY)
    if version not in topics.READABLE_FORMAT_VERSIONS:
        raise InputError(
            f"{path}: unsupported cutlab log format {version!r} "
            f"(this cutlab reads {', '.join(map(repr, topics.READABLE_FORMAT_VERSIONS))})"
        )
    out: dict[str, Any] = {topics.META_FORMAT_KEY: version}
    for key, text in raw.items():
        if key == topics.META_FORMAT_KEY:
            continue
        try:
            out[key] = json.loads(text)
        except ValueError as exc:
            raise InputError(f"{path}: metadata key {key!r} is not JSON: {exc}") from None
    return out


def _series(path: PathLike, data: ChannelData, expected: str) -> tuple[Series, list[str]]:
    """Check a canonical topic's encodings and schema, then bulk-decode it into a Series; with the
    frame_ids its messages carry."""
    topic = data.channel.topic
    if data.channel.message_encoding != topics.MESSAGE_ENCODING:
        raise InputError(
            f"{path}: {topic}: message encoding {data.channel.message_encoding!r}, "
            f"expected {topics.MESSAGE_ENCODING!r}"
        )
    if data.schema is None or data.schema.encoding != topics.SCHEMA_ENCODING:
        raise InputError(f"{path}: {topic}: no {topics.SCHEMA_ENCODING} schema")
    try:
        actual = cdr.message_type(data.schema.name).schema_name
    except ValueError:
        actual = data.schema.name
    if actual != expected:
        raise InputError(f"{path}: {topic}: schema {data.schema.name!r}, expected {expected!r}")
    for batch in data.parts:
        if batch.values is None:
            raise InputError(f"{path}: {topic}: {batch.error}")
    values, stamps, frames = cdr.join_batches(data.parts)
    if not len(values):
        values = np.empty((0, cdr.message_type(expected).n_values))
    return Series(data.log_time if stamps is None else stamps, values), frames


def _canonical_decoder() -> Any:
    """The read transform of a canonical log: each batch of a ``/cutlab/`` topic decoded as it is
    read (a long log's payloads are never all in memory; errors number messages over batches);
    other topics are not decoded."""
    numbered: dict[int, int] = {}

    def transform(channel: Any, schema: Any, log_time: np.ndarray, payloads: Any) -> cdr.Batch:
        first = numbered.get(channel.id, 0)
        numbered[channel.id] = first + len(log_time)
        if not channel.topic.startswith("/cutlab/"):
            return cdr.Batch(None, error="not a cutlab topic")
        if channel.topic == topics.PLAN or (schema is not None and schema.name == topics.BOOL):
            return payloads  # variable-length Paths (decoded whole by _plans), or Bool flags (_flags)
        if schema is None or channel.message_encoding != topics.MESSAGE_ENCODING:
            return cdr.Batch(None, error="not CDR")  # _series names the encoding or schema first
        return cdr.decode_batch(schema.name, payloads, first)

    return transform


def _named_series(path: PathLike, by_topic: dict[str, ChannelData], prefix: str) -> dict[str, Series]:
    """The ``<prefix><name>`` topics: Float64 -> width 1, Vector3Stamped -> width 3."""
    out = {}
    for topic in sorted(by_topic):
        if not topic.startswith(prefix):
            continue
        name = topic[len(prefix) :]
        if not topics.SIM_NAME_RE.fullmatch(name):
            raise InputError(f"{path}: {topic}: {name!r} is not a valid series name")
        schema = by_topic[topic].schema
        if schema is not None and schema.name == topics.BOOL:
            out[name] = _flags(path, topic, by_topic[topic])
            continue
        try:
            actual = cdr.message_type(schema.name).schema_name if schema else ""
        except ValueError:
            actual = ""
        if actual not in topics.SERIES_SCHEMAS.values():
            raise InputError(
                f"{path}: {topic}: schema {schema.name if schema else None!r}, expected "
                f"{topics.SIM_SCHEMA_SCALAR} or {topics.SIM_SCHEMA_VECTOR3}"
            )
        out[name] = _series(path, by_topic[topic], actual)[0]
    return out


def _flags(path: PathLike, topic: str, data: ChannelData) -> Series:
    """A Bool topic as a width-1 series of 0.0 and 1.0 on its log times."""
    parts = [p for p in data.parts if len(p)]
    lay = layouts.bool_layout()
    if not all(isinstance(p, np.ndarray) and p.ndim == 2 and p.shape[1] == lay.size for p in parts):
        raise InputError(f"{path}: {topic}: not std_msgs/msg/Bool messages of {lay.size} bytes")
    rows = np.concatenate(parts) if parts else np.empty((0, lay.size), np.uint8)
    if not lay.matches(rows) and len(rows):
        raise InputError(f"{path}: {topic}: not little-endian CDR Bool messages")
    values = lay.decode(rows, "data").astype(np.float64) if len(rows) else np.empty(0)
    return Series(data.log_time.astype(np.int64), (values != 0).astype(np.float64).reshape(-1, 1))


def _attachments(path: PathLike, records: list[Attachment]) -> dict[str, tuple[str, bytes]]:
    """Attachments by name; names must be unique."""
    out: dict[str, tuple[str, bytes]] = {}
    for a in records:
        if a.name in out:
            raise InputError(f"{path}: attachment {a.name!r} appears more than once")
        out[a.name] = (a.media_type, bytes(a.data))
    return out


def _log_from(path: PathLike, contents: McapContents) -> TrialLog:
    """Assemble the TrialLog from a read file."""
    metadata = _decode_metadata(path, contents.metadata)
    del metadata[topics.META_FORMAT_KEY]
    by_topic: dict[str, ChannelData] = {}
    for data in contents.channels.values():
        if data.channel.topic in by_topic:
            raise InputError(f"{path}: topic {data.channel.topic} is on more than one channel")
        by_topic[data.channel.topic] = data
    series, frames = {}, {}
    for role, topic in topics.ROLE_TOPICS.items():
        if topic in by_topic:
            series[role], seen = _series(path, by_topic[topic], topics.TOPIC_SCHEMAS[topic])
            if len(seen) > 1:
                raise InputError(f"{path}: {topic}: messages in several frames ({', '.join(seen)})")
            if seen and seen[0] != topics.FRAME_ID:
                frames[role] = seen[0]
        elif role in required_roles(metadata):
            raise InputError(f"{path}: no {topic} topic (not a cutlab trial log)")
    return TrialLog(
        series=series,
        sim=_named_series(path, by_topic, topics.SIM_PREFIX),
        aux=_named_series(path, by_topic, topics.AUX_PREFIX),
        metadata=metadata,
        attachments=_attachments(path, contents.attachments),
        plans=_plans(path, by_topic.get(topics.PLAN)),
        frames=frames,
    )


def _plans(path: PathLike, data: ChannelData | None) -> Plans | None:
    """The ``/cutlab/plan`` Paths as :class:`~cutlab.trial.Plans` (every plan has the same count)."""
    if data is None or not len(data.log_time):
        return None
    if data.schema is None or data.schema.name != topics.PATH:
        raise InputError(f"{path}: {topics.PLAN}: schema {data.schema.name if data.schema else None!r}, "
                         f"expected {topics.PATH!r}")
    parts = [p for p in data.parts if len(p)]
    if not all(isinstance(p, np.ndarray) for p in parts) or len({p.shape[1] for p in parts}) > 1:
        raise InputError(f"{path}: {topics.PLAN}: plans of different sizes")
    rows = np.concatenate(parts)
    n = layouts.path_poses(rows[0])
    try:
        positions = layouts.decode_path(rows, topics.WORLD_FRAME, n)
    except ValueError as exc:
        raise InputError(f"{path}: {topics.PLAN}: {exc}") from None
    lay = layouts.path_layout(topics.WORLD_FRAME, n)

    def stamp(prefix: str) -> int:
        return int(lay.decode(rows[:1], prefix + "sec")[0]) * 1_000_000_000 + int(
            lay.decode(rows[:1], prefix + "nanosec")[0])

    step = stamp("p0_") - stamp("") if n else 0  # pose 0 is one step after its plan
    return Plans(data.log_time.astype(np.int64), positions, step)


def read_log(path: PathLike) -> TrialLog:
    """Read a canonical cutlab trial log.

    Returns:
        The log: each role's series (times from the header stamps), sim and aux series (Float64
        topics: times from the log times), the metadata without the format key, and every
        attachment as ``(media type, bytes)``. Topics outside ``/cutlab/`` are ignored.

    Raises:
        InputError: ``"{path}: <problem>"``: the file cannot be read, is not MCAP, is truncated or
            corrupt, lacks the ``cutlab.trial`` metadata or a required role's topic, has a wrong
            schema or encoding for a canonical topic, or an undecodable payload.
    """
    contents = read_mcap(path, transform=_canonical_decoder())
    with input_errors(str(path), "cutlab trial log"):
        return _log_from(path, contents)


def _same_clock(path: PathLike, topic: str, series: Series, t_ns: np.ndarray) -> np.ndarray:
    """``series.values`` after checking that its times are the wrench times."""
    if not np.array_equal(series.t_ns, t_ns):
        raise InputError(
            f"{path}: {topic}: {len(series)} messages whose stamps differ from "
            f"the {len(t_ns)} of {topics.WRENCH}"
        )
    return series.values


def read_trial(path: PathLike) -> tuple[TrialRecord, dict[str, bytes]]:
    """Read a cutlab trial log whose topics share one clock (a rig trial).

    Returns:
        ``(record, attachments)``: the record (times from the ``/cutlab/wrench`` header stamps;
        ``metadata`` without the format key; aux series keep their own clocks) and the
        attachments' bytes by name (``rig.xml``).

    Raises:
        InputError: as :func:`read_log`, or a topic's stamps differ from the wrench stamps.

    Example (``tmp`` a folder)::

        >>> from cutlab.rig.config import RigConfig
        >>> from cutlab.rig.controllers import FixedTrajectoryController
        >>> from cutlab.rig.objects import get_object
        >>> from cutlab.rig.runner import run_trial
        >>> _ = run_trial(get_object("cake"), FixedTrajectoryController(), 0, RigConfig(time_limit=1.0),
        ...               log_path=tmp / "cake.mcap")
        >>> record, attachments = read_trial(tmp / "cake.mcap")
        >>> record.position.shape, record.metadata["object"], sorted(attachments)
        ((101, 3), 'cake', ['rig.xml'])
    """
    log = read_log(path)
    t = log.series["wrench"].t_ns
    values = {
        role: np.ascontiguousarray(_same_clock(path, topics.ROLE_TOPICS[role], s, t))
        for role, s in log.series.items()
    }
    sim = {}
    for name, s in log.sim.items():
        v = _same_clock(path, topics.sim_topic(name), s, t)
        sim[name] = v[:, 0].copy() if v.shape[1] == 1 else v

    def xyz(role: str) -> np.ndarray | None:
        """The first three values of a role (position, force, linear velocity), if present."""
        return np.ascontiguousarray(values[role][:, :3]) if role in values else None

    record = TrialRecord(
        t_ns=t,
        position=xyz("ee_pose"),
        orientation=np.ascontiguousarray(values["ee_pose"][:, 3:]),
        force=xyz("wrench"),
        torque=np.ascontiguousarray(values["wrench"][:, 3:]),
        reference_force=values.get("reference_force"),
        cmd_vel=xyz("cmd_vel"),
        desired_position=xyz("desired_pose"),
        sim=sim,
        metadata=log.metadata,
        aux=dict(log.aux),
        plans=log.plans,
    )
    return record, {name: data for name, (_, data) in log.attachments.items()}


def read_metadata(path: PathLike) -> dict[str, Any]:
    """The ``cutlab.trial`` metadata of a log: each key's JSON value decoded, plus
    ``cutlab_log_format`` (a str). Reads no messages.

    Raises:
        InputError: as :func:`read_log`, for the file and the metadata record.
    """
    contents = read_mcap(path, messages=False)
    return _decode_metadata(path, contents.metadata)


def read_info(path: PathLike) -> TrialInfo:
    """The typed view of a log's metadata (:class:`cutlab.trial.TrialInfo`). Reads no messages.

    Raises:
        InputError: as :func:`read_metadata`.
    """
    return TrialInfo.of(read_metadata(path))
