"""Foreign ROS 2 recordings as :class:`~cutlab.trial.TrialLog`: a bare ``.mcap`` file, or a rosbag2
folder (``metadata.yaml`` plus storage files). Uncompressed mcap storage is read by
:mod:`cutlab.logs.mcap_read` (memory-mapped, chunk by chunk); sqlite3 storage and zstd compression
(by file or by message) through the storage reader of ``rosbags``, which yields each message's raw
bytes. Either way the messages are decoded here, in batches.

Messages must be CDR with ``ros2msg`` (or ``ros2idl``) schemas; schema names may be ``pkg/msg/Type``
or ``pkg/Type``. The topics of the types roles take are decoded in bulk with :mod:`cutlab.logs.cdr`
(frame_ids may differ in length between messages) a chunk at a time as they are read, so that a
long recording's payloads are never all in memory: what is held is the decoded arrays.

Which topic is which role:

* ``topic_map`` (role -> topic) names them; a named topic must exist and have a type the role
  accepts (:data:`ROLE_TYPES`).
* Roles not in the map are detected by type, among the non-empty topics not already used:
  ``wrench`` is the one ``WrenchStamped`` topic; ``ee_pose`` the one ``PoseStamped`` topic, else the
  one ``TransformStamped`` / ``PoseWithCovarianceStamped`` topic (:mod:`cutlab.ingest.poses`), else
  the one ``Vector3Stamped`` / ``PointStamped`` topic (a position only: the
  orientation becomes the identity quaternion and the metadata says
  ``"pose_orientation": "not recorded"``); ``cmd_vel`` the one ``TwistStamped`` topic, if there is
  exactly one. ``nav_msgs/Odometry`` is a pose only when named (``--pose-topic``): it is more often a
  mobile base's. ``reference_force`` and ``desired_pose`` come only through the map (their types
  are those of positions and poses).
* Two candidates for a required role is an error naming them and the flag that picks one
  (``--wrench-topic``, ``--pose-topic``, ...).

A sample's time is its header stamp when every stamp of the topic is > 0, else its log time (the
metadata's ``provenance.time`` says which). Messages keep their recorded order: a recording
whose stamps go backwards is rejected by validation, not silently re-sorted.

The result's metadata holds no absolute path and no current time: the same recording always
gives the same log, hence the same canonical bytes in the content-addressed store.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from types import SimpleNamespace
from typing import Any

import numpy as np
import yaml

from cutlab.atomic import sha256_file
from cutlab.config import ConfigError
from cutlab.errors import InputError
from cutlab.ingest import identity, poses
from cutlab.ingest.generic import aux_series_name, decode_generic, join_generic
from cutlab.ingest.tf import TF_TYPE, TfTree, decode_tf
from cutlab.logs import cdr, topics
from cutlab.logs.mcap_read import McapContents, input_errors, read_mcap
from cutlab.trial import POSE_KEY, POSE_NOT_RECORDED, REQUIRED_ROLES, ROLE_WIDTHS, Series, TrialLog

PathLike = str | os.PathLike

_POSITION_TYPES = (topics.VECTOR3_STAMPED, topics.POINT_STAMPED)
#: Message types each role accepts through a topic map.
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "ee_pose": (topics.POSE_STAMPED, *poses.POSE_SOURCE_TYPES, *_POSITION_TYPES),
    "wrench": (topics.WRENCH_STAMPED,),
    "reference_force": (topics.VECTOR3_STAMPED,),
    "cmd_vel": (topics.TWIST_STAMPED,),
    "desired_pose": (topics.POSE_STAMPED, *poses.POSE_SOURCE_TYPES, *_POSITION_TYPES),
}
#: Auto-detection: role -> tiers of types; the first tier with a candidate decides.
AUTO_DETECT: dict[str, tuple[tuple[str, ...], ...]] = {
    "wrench": ((topics.WRENCH_STAMPED,),),
    # Odometry is never guessed: it is more often a mobile base's than a tool's (--pose-topic takes it).
    "ee_pose": ((topics.POSE_STAMPED,), (poses.TRANSFORM_STAMPED, poses.POSE_WITH_COVARIANCE_STAMPED),
                _POSITION_TYPES),
    "cmd_vel": ((topics.TWIST_STAMPED,),),
}
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
#: The CLI flag that names each role's topic (the errors say it in the user's words).
_ROLE_FLAGS = {"wrench": "--wrench-topic", "ee_pose": "--pose-topic",
               "reference_force": "--reference-force-topic", "cmd_vel": "--cmd-vel-topic"}
_MAX_LISTED = 12

FORMAT_MCAP = "ros2-mcap"
FORMAT_ROSBAG2 = "rosbag2"
METADATA_YAML = "metadata.yaml"
#: Attachment keeping a bag's metadata.yaml (topics, QoS, message counts) in the stored log.
METADATA_ATTACHMENT = "rosbag2/metadata.yaml"


def _type_name(schema_name: str) -> str:
    """``pkg/msg/Type`` for ``pkg/Type`` or ``pkg/msg/Type``."""
    parts = schema_name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else schema_name


def _readable(type_name: str, tf: bool = False) -> bool:
    """A type whose messages are read: the fixed layouts of the bulk decoder, the other pose types,
    and /tf when the
    pose comes from it (decoding every TFMessage of a recording that has a pose topic is waste)."""
    fixed = type_name in cdr.MESSAGE_TYPES or type_name in poses.POSE_SOURCE_TYPES
    return fixed or (tf and type_name == TF_TYPE)


def _decoder(numbered: dict[str, int], aux_topics: frozenset[str] = frozenset()) -> Any:
    """The read transform: each batch of a supported channel decoded into a
    :class:`~cutlab.logs.cdr.Batch` (a TfBatch for /tf, a GenericBatch for a topic mapped to aux
    series); ``numbered`` (topic -> messages so far) numbers messages in errors over batches and
    files."""

    def transform(channel: Any, schema: Any, log_time: np.ndarray, payloads: Any) -> Any:
        first = numbered.get(channel.topic, 0)
        numbered[channel.topic] = first + len(log_time)
        if channel.message_encoding != topics.MESSAGE_ENCODING:
            return cdr.Batch(None)  # refused if it becomes a role (_decode_role)
        if channel.topic in aux_topics:
            data = getattr(schema, "data", None)
            text = data.decode("utf-8", "replace") if isinstance(data, bytes) else data
            raw = payloads if isinstance(payloads, list) else [bytes(r) for r in payloads]
            return decode_generic(_type_name(schema.name), text, raw)
        if _type_name(schema.name) == TF_TYPE:
            return decode_tf(payloads if isinstance(payloads, list) else [bytes(r) for r in payloads])
        if _type_name(schema.name) in poses.POSE_SOURCE_TYPES:
            return poses.decode_poses(_type_name(schema.name), payloads)
        return cdr.decode_batch(_type_name(schema.name), payloads, first)

    return transform


@dataclass
class _Topic:
    """One topic of the recording, over all its channels and storage files."""

    name: str
    type: str  # pkg/msg/Type
    message_encoding: str
    mixed: bool = False  # channels of several types or encodings: never a role
    count: int = 0
    log_time: list[np.ndarray] = field(default_factory=list)
    parts: list[Any] = field(default_factory=list)  # cdr.Batch, or TfBatch for /tf


@dataclass
class _Source:
    """Where the messages come from."""

    name: str  # how errors name the input
    fmt: str
    files: list[tuple[Path, str]]  # (path, how errors name it)
    metadata_yaml: bytes | None = None
    rosbags_folder: Path | None = None  # read with rosbags (sqlite3 storage, compression)
    custom_data: dict[str, str] = field(default_factory=dict)  # metadata.yaml's (cutlab.export.rosbag2)


def _bag_source(path: Path, name: str) -> _Source:
    """The storage files of a rosbag2 folder, from its metadata.yaml."""
    meta_path = path / METADATA_YAML
    if not meta_path.is_file():
        raise InputError(
            f"{name}: a folder without {METADATA_YAML} is not a rosbag2 bag (if recording was "
            f"interrupted, `ros2 bag reindex` rebuilds it; or pass the .mcap file itself)"
        )
    raw = meta_path.read_bytes()
    try:
        doc = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{name}: {METADATA_YAML} is not valid YAML: {detail}") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise InputError(f"{name}: {METADATA_YAML} has no rosbag2_bagfile_information")
    storage = info.get("storage_identifier")
    if storage not in ("mcap", "sqlite3"):
        raise InputError(f"{name}: rosbag2 storage {storage!r} is not supported (mcap or sqlite3)")
    compression = info.get("compression_format") or ""
    if compression not in ("", "zstd"):
        raise InputError(f"{name}: rosbag2 compression {compression!r} is not supported (only zstd)")
    rels = info.get("relative_file_paths")
    if not isinstance(rels, list) or not rels or not all(isinstance(r, str) and r for r in rels):
        raise InputError(f"{name}: {METADATA_YAML} lists no storage files (relative_file_paths)")
    files = []
    for rel in rels:
        pure = PurePosixPath(rel)
        if pure.is_absolute() or ".." in pure.parts:
            raise InputError(f"{name}: storage file {rel!r} in {METADATA_YAML} is outside the bag")
        if not (path / rel).is_file():
            raise InputError(f"{name}: storage file {rel!r} listed in {METADATA_YAML} is missing")
        if not (path / rel).resolve().is_relative_to(Path(path).resolve()):  # a link out of the bag
            raise InputError(f"{name}: storage file {rel!r} is a link to {(path / rel).resolve()}, "
                             "outside the bag")
        files.append((path / rel, f"{name}: {rel}"))
    # The fast path reads uncompressed mcap storage itself; sqlite3 storage and compressed bags go
    # through rosbags' reader (its storage plugins and decompression), the decoding stays ours.
    via_rosbags = storage == "sqlite3" or bool(compression)
    custom = info.get("custom_data")
    custom = {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
    return _Source(name, FORMAT_ROSBAG2, files, raw, path if via_rosbags else None, custom)


def _source(path: PathLike) -> _Source:
    name = str(path)
    p = Path(path)
    if p.is_dir():
        return _bag_source(p, name)
    if p.is_file():
        return _Source(name, FORMAT_MCAP, [(p, name)])
    raise InputError(f"{name}: no such file or folder")


def _add_file(found: dict[str, _Topic], contents: McapContents, name: str) -> None:
    """Add one storage file's channels to ``found`` (topics merged over channels and files)."""
    here: dict[str, list[int]] = {}
    for channel_id, (channel, schema) in sorted(contents.seen.items()):
        type_name = _type_name(schema.name) if schema is not None else "(no schema)"
        topic = found.setdefault(channel.topic, _Topic(channel.topic, type_name, channel.message_encoding))
        topic.mixed |= (topic.type, topic.message_encoding) != (type_name, channel.message_encoding)
        here.setdefault(channel.topic, []).append(channel_id)
    for topic_name, ids in here.items():
        # Only channels of supported types were read; the others stay at count 0.
        parts = [contents.channels[c] for c in ids if c in contents.channels]
        if not parts:
            continue
        topic = found[topic_name]
        topic.count += sum(len(d.log_time) for d in parts)
        if topic.mixed:  # never a role: its messages are not kept
            topic.log_time, topic.parts = [], []
        elif len(parts) == 1 or topic.type == TF_TYPE:  # transforms are ordered by their stamps later
            for d in parts:
                topic.log_time.append(d.log_time)
                topic.parts += d.parts
        else:
            # One topic on several channels of one file: their interleaving is lost, log time
            # is the best order there is.
            t = np.concatenate([d.log_time for d in parts])
            order = np.argsort(t, kind="stable")
            topic.log_time.append(t[order])
            topic.parts.append(_reordered([p for d in parts for p in d.parts], order))
        for d in parts:  # the topic holds the batches now (each is freed once copied)
            d.parts = []


def _reordered(parts: list[cdr.Batch], order: np.ndarray) -> cdr.Batch:
    """The parts as one, its messages in ``order``."""
    bad = [p for p in parts if p.values is None]
    if bad:
        return bad[0]
    stamps = None if any(p.stamp_ns is None for p in parts) else np.concatenate([p.stamp_ns for p in parts])
    return cdr.Batch(np.concatenate([p.values for p in parts])[order],
                 None if stamps is None else stamps[order], frozenset().union(*(p.frames for p in parts)))


#: Messages per topic gathered from rosbags' reader before they are decoded as one batch.
_ROSBAGS_BATCH = 1 << 16


def _read_with_rosbags(source: _Source, found: dict[str, _Topic], decode: Any,
                       aux_topics: frozenset[str] = frozenset(), tf: bool = False) -> None:
    """Fill ``found`` from a bag that rosbags reads (sqlite3 storage, file or message compression):
    its reader yields each message's raw CDR bytes, in storage order, which are decoded in batches
    as the mcap path does (a long bag's payloads are never all held)."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    try:
        with Reader(source.rosbags_folder) as reader:
            pending: dict[int, tuple[list[int], list[bytes]]] = {}
            conns = {}
            for c in reader.connections:
                type_name = _type_name(c.msgtype)
                encoding = getattr(c.ext, "serialization_format", "cdr")
                topic = found.setdefault(c.topic, _Topic(c.topic, type_name, encoding))
                topic.mixed |= (topic.type, topic.message_encoding) != (type_name, encoding)
                conns[c.id] = (c, _readable(type_name, tf) or c.topic in aux_topics)

            def flush(cid: int) -> None:
                times, data = pending.pop(cid)
                conn = conns[cid][0]
                topic = found[conn.topic]
                t = np.array(times, dtype=np.int64)
                topic.count += len(t)
                if topic.mixed:
                    return
                # The transform takes mcap's records; these two fields are all it reads of them.
                channel = SimpleNamespace(topic=conn.topic, message_encoding=topic.message_encoding)
                topic.log_time.append(t)
                definition = getattr(getattr(conn, "msgdef", None), "data", None)
                schema = SimpleNamespace(name=conn.msgtype, data=definition)
                topic.parts.append(decode(channel, schema, t, data))

            for conn, timestamp, raw in reader.messages():
                if not conns[conn.id][1]:
                    found[conn.topic].count += 1
                    continue
                times, data = pending.setdefault(conn.id, ([], []))
                times.append(timestamp)
                data.append(raw)
                if len(times) >= _ROSBAGS_BATCH:
                    flush(conn.id)
            for cid in list(pending):
                flush(cid)
    except ReaderError as exc:
        raise InputError(f"{source.name}: not a readable rosbag2 bag: {exc}") from None


def _listing(found: dict[str, _Topic]) -> str:
    """``/a (geometry_msgs/msg/WrenchStamped), ...`` for error messages."""
    names = sorted(found)
    text = ", ".join(f"{t} ({found[t].type})" for t in names[:_MAX_LISTED])
    if len(names) > _MAX_LISTED:
        text += f" and {len(names) - _MAX_LISTED} more"
    return text or "none"


def _check_map(name: str, topic_map: Any) -> dict[str, str]:
    if topic_map is None:
        return {}
    if not isinstance(topic_map, dict):
        raise InputError(f"{name}: the topic map must map roles to topic names")
    seen: dict[str, str] = {}
    for role, topic in topic_map.items():
        if role not in ROLE_WIDTHS:
            raise InputError(
                f"{name}: unknown role {role!r} in the topic map (roles: {', '.join(ROLE_WIDTHS)})"
            )
        if not isinstance(topic, str) or not topic:
            raise InputError(f"{name}: the topic map gives {topic!r} for role '{role}', not a topic name")
        if topic in seen:
            raise InputError(f"{name}: the topic map gives {topic} for both '{seen[topic]}' and '{role}'")
        seen[topic] = role
    return dict(topic_map)


def _assign_roles(name: str, found: dict[str, _Topic], topic_map: dict[str, str],
                  pose_from_tf: bool = False, force_only: bool = False) -> dict[str, str]:
    """role -> topic: the map's, then auto-detected (see the module docstring); with
    ``pose_from_tf`` the pose is not a topic's (it comes from /tf); with ``force_only`` there is
    none (any pose topic is left out)."""
    roles: dict[str, str] = {}
    for role, topic in topic_map.items():
        if topic not in found:
            raise InputError(
                f"{name}: topic {topic} for role '{role}' is not in the recording "
                f"(topics: {_listing(found)})"
            )
        if found[topic].mixed:
            raise InputError(
                f"{name}: topic {topic} for role '{role}' has channels of several types or encodings"
            )
        if found[topic].type not in ROLE_TYPES[role]:
            raise InputError(
                f"{name}: topic {topic} for role '{role}' has type {found[topic].type}, "
                f"expected {' or '.join(ROLE_TYPES[role])}"
            )
        roles[role] = topic
    for role, topic in topics.ROLE_TOPICS.items():  # cutlab's own names (an exported bag) by name
        skip = role == "ee_pose" and (pose_from_tf or force_only)
        info = found.get(topic)
        if (role not in roles and not skip and info is not None and info.count and not info.mixed
                and info.type == topics.TOPIC_SCHEMAS[topic] and topic not in roles.values()):
            roles[role] = topic
    for role, tiers in AUTO_DETECT.items():
        if role in roles or (role == "ee_pose" and (pose_from_tf or force_only)):
            continue
        used = set(roles.values())
        for tier in tiers:
            candidates = sorted(
                t
                for t, info in found.items()
                if info.type in tier and info.count and not info.mixed and t not in used
            )
            if len(candidates) == 1:
                roles[role] = candidates[0]
                break
            if len(candidates) > 1:
                if role in REQUIRED_ROLES:
                    raise InputError(
                        f"{name}: cannot tell which topic is role '{role}': "
                        f"{', '.join(candidates)} are all {' or '.join(tier)}; name it with "
                        f"{_ROLE_FLAGS.get(role, '--topic-map')} TOPIC (or a topic map)"
                    )
                break  # an ambiguous optional role is left out
    for role in REQUIRED_ROLES:
        if role not in roles and not (role == "ee_pose" and (pose_from_tf or force_only)):
            kinds = [t for tier in AUTO_DETECT[role] for t in tier]
            empty = sorted(t for t, info in found.items() if info.type in kinds and not info.count)
            if empty:  # the topic is there, but was never published on
                raise InputError(f"{name}: missing role '{role}': topic {', '.join(empty)} "
                                 f"({found[empty[0]].type}) has no messages")
            tf_hint = ("; the pose may be in /tf: pass --tf PARENT:CHILD" if role == "ee_pose" and any(
                info.type == TF_TYPE for info in found.values()) else "")
            raise InputError(
                f"{name}: missing role '{role}': no {' or '.join(kinds)} topic (topics: {_listing(found)}); "
                f"name it with {_ROLE_FLAGS.get(role, '--topic-map')} TOPIC (or a topic map){tf_hint}"
                + ("; or store the forces alone with --force-only" if role == "ee_pose" else "")
            )
    return {role: roles[role] for role in ROLE_WIDTHS if role in roles}


@dataclass
class _Decoded:
    series: Series
    time: str  # "header" | "log"
    frame_ids: list[str]
    position_only: bool


def _decode_role(name: str, role: str, topic: _Topic) -> _Decoded:
    """One role's series from its topic's decoded batches (each batch freed once copied: peak
    memory is the series plus one batch)."""
    if topic.message_encoding != topics.MESSAGE_ENCODING:
        raise InputError(
            f"{name}: topic {topic.name}: message encoding {topic.message_encoding!r} is not "
            f"supported (expected {topics.MESSAGE_ENCODING!r})"
        )
    for part in topic.parts:
        if part.values is None:
            raise InputError(f"{name}: topic {topic.name}: undecodable {topic.type} message: "
                             f"{part.error or 'not CDR'}")
    width = ROLE_WIDTHS[role]
    position_only = topic.type in _POSITION_TYPES and width == 7
    values, stamps, frames = cdr.join_batches(topic.parts, width)
    if position_only:
        values[:, 3:] = _IDENTITY
    log_time = np.concatenate(topic.log_time) if topic.log_time else np.empty(0, np.int64)
    topic.log_time = []
    use_header = stamps is not None and len(stamps) > 0 and bool(np.all(stamps > 0))
    return _Decoded(
        Series(stamps if use_header else log_time, values),
        "header" if use_header else "log",
        frames,
        position_only,
    )


def _check_aux(name: str, aux_topics: Any) -> dict[str, str]:
    if not aux_topics:
        return {}
    if not isinstance(aux_topics, dict):
        raise InputError(f"{name}: the aux map must map names to topic names")
    for aux_name, topic in aux_topics.items():
        if not isinstance(aux_name, str) or not topics.SIM_NAME_RE.fullmatch(aux_name):
            raise InputError(f"{name}: aux name {aux_name!r}: use letters, digits and '_' "
                             "(not a digit first)")
        if not isinstance(topic, str) or not topic:
            raise InputError(f"{name}: the aux map gives {topic!r} for '{aux_name}', not a topic name")
    return dict(aux_topics)


def _tf_pose(name: str, found: dict[str, _Topic], frames: tuple[str, str]) -> tuple[_Decoded, str]:
    """The pose of ``frames[1]`` in ``frames[0]`` from every TFMessage topic (/tf, /tf_static)."""
    batches = [p for t in found.values() if t.type == TF_TYPE and not t.mixed for p in t.parts]
    if not batches:
        raise InputError(f"{name}: the pose of {frames[1]} in {frames[0]} asked for: the recording has no "
                         f"{TF_TYPE} topic (topics: {_listing(found)})")
    for b in batches:
        if b.error:
            raise InputError(f"{name}: /tf: undecodable {TF_TYPE} {b.error}")
    try:
        pose = TfTree.of(batches).pose(*frames)
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from None
    topics_used = sorted(t.name for t in found.values() if t.type == TF_TYPE)
    return (_Decoded(pose, "header", [frames[0]], False),
            f"{'+'.join(topics_used)} ({frames[0]} -> {frames[1]})")


def _source_sha256(source: _Source, digests: list[str]) -> str:
    """The bare file's sha256, or for a bag the sha256 of its storage files' hex digests (in
    metadata.yaml order) followed by metadata.yaml's."""
    if source.metadata_yaml is None:
        return digests[0]
    joined = "".join(digests) + hashlib.sha256(source.metadata_yaml).hexdigest()
    return hashlib.sha256(joined.encode("ascii")).hexdigest()


def read_ros2(
    path: PathLike, topic_map: dict[str, str] | None = None, *, object_name: str | None = None,
    tf_frames: tuple[str, str] | None = None, aux_topics: dict[str, str] | None = None,
    force_only: bool = False,
) -> TrialLog:
    """Read a ROS 2 recording (bare ``.mcap`` or rosbag2 folder with mcap storage) as a TrialLog.

    Args:
        path: the ``.mcap`` file or the bag folder.
        topic_map: canonical role -> topic name; roles not in it are detected by message type
            (see the module docstring).
        object_name: the object class, if known (else ``"unknown"``).
        tf_frames: ``(parent, child)``: the pose is the child frame's in the parent frame, from
            the /tf and /tf_static transforms (:mod:`cutlab.ingest.tf`).
        aux_topics: aux name -> topic of any message type: each numeric field becomes an aux
            series (:mod:`cutlab.ingest.generic`).
        force_only: store the wrench without a pose (metadata ``pose = "not recorded"``): any
            pose topic is left out.

    Returns:
        The log, ``source`` ``"real"``, with ``provenance``: ``format`` (``"ros2-mcap"`` or
        ``"rosbag2"``), ``source_sha256``, ``source_name`` (base name), ``topics`` (role ->
        topic), ``time`` (role -> ``"header"`` or ``"log"``) and ``frame_ids`` (role -> the
        frame_ids seen). A bag's metadata.yaml is attached as ``rosbag2/metadata.yaml``. The log
        is not validated (see :func:`cutlab.ingest.validate.validate_log`).

    Raises:
        InputError: ``"{path}: <reason>"``: no such input, not MCAP, truncated or corrupt, a
            sqlite3 or compressed bag, a bad metadata.yaml, a missing or ambiguous required
            role, a mapped topic that is absent or of the wrong type, a non-CDR encoding, an
            undecodable payload.
    """
    name = str(path)
    with input_errors(name, "ROS 2 recording"):
        source = _source(path)
        topic_map = _check_map(name, topic_map)
        found: dict[str, _Topic] = {}
        digests = []
        aux_map = _check_aux(name, aux_topics)
        wanted_aux = frozenset(aux_map.values())
        decode = _decoder({}, wanted_aux)

        tf = tf_frames is not None

        def want(channel: Any, schema: Any) -> bool:
            readable = schema is not None and _readable(_type_name(schema.name), tf)
            return readable or channel.topic in wanted_aux

        if source.rosbags_folder is not None:
            digests = [sha256_file(file) for file, _ in source.files]
            _read_with_rosbags(source, found, decode, wanted_aux, tf)
        for file, file_name in source.files if source.rosbags_folder is None else ():
            contents = read_mcap(file, want=want, side_records=False, digest=True, name=file_name,
                                 transform=decode)
            digests.append(contents.sha256)
            _add_file(found, contents, file_name)
            del contents
        for aux_name, topic in aux_map.items():
            if topic not in found:
                raise InputError(f"{name}: topic {topic} for aux '{aux_name}' is not in the recording "
                                 f"(topics: {_listing(found)})")
            if found[topic].type in cdr.MESSAGE_TYPES:
                raise InputError(f"{name}: topic {topic} for aux '{aux_name}' is a {found[topic].type}, "
                                 "a role's type: map it as a role (--topic-map)")
        if tf_frames is not None and "ee_pose" in topic_map:
            raise ConfigError("ingest.tf", f" and the topic map both give {name}'s pose: give one of them")
        if force_only and (tf_frames is not None or "ee_pose" in topic_map):
            raise ConfigError("ingest.force_only", f": {name} is to be stored without a pose, but "
                              f"{'--tf' if tf_frames is not None else 'the topic map'} gives one")
        roles = _assign_roles(name, found, topic_map, pose_from_tf=tf_frames is not None,
                              force_only=force_only)
        decoded = {role: _decode_role(name, role, found[topic]) for role, topic in roles.items()}
        if tf_frames is not None:
            decoded["ee_pose"], roles["ee_pose"] = _tf_pose(name, found, tf_frames)
            order = list(ROLE_WIDTHS)
            roles = dict(sorted(roles.items(), key=lambda kv: order.index(kv[0])))
            decoded = dict(sorted(decoded.items(), key=lambda kv: order.index(kv[0])))
        metadata: dict[str, Any] = {
            "source": "real",
            # A bag cutlab exported names its object class (cutlab.export.rosbag2).
            "object": object_name or source.custom_data.get(topics.BAG_OBJECT_KEY) or "unknown",
            "controller": {"name": "unknown", "params": {}},
            "provenance": {
                "format": source.fmt,
                "source_sha256": _source_sha256(source, digests),
                "source_name": os.path.basename(os.path.abspath(path)),
                "topics": roles,
                "time": {role: d.time for role, d in decoded.items()},
                "frame_ids": {role: d.frame_ids for role, d in decoded.items()},
            },
        }
        if force_only:
            metadata[POSE_KEY] = POSE_NOT_RECORDED
        for role, key in (("ee_pose", "pose_orientation"), ("desired_pose", "desired_pose_orientation")):
            if role in decoded and decoded[role].position_only:
                metadata[key] = "not recorded"
        aux: dict[str, Series] = {}
        if aux_map:
            metadata["provenance"]["aux_topics"] = aux_map
            metadata["provenance"]["aux_time"] = {}
            for aux_name, topic in aux_map.items():
                info = found[topic]
                log_time = np.concatenate(info.log_time) if info.log_time else np.empty(0, np.int64)
                t, columns, clock = join_generic(name, topic, info.parts, log_time)
                metadata["provenance"]["aux_time"][aux_name] = clock
                for field_name, values in columns.items():
                    aux[aux_series_name(aux_name, field_name)] = Series(t, values.reshape(-1, 1))
        attachments = {}
        if source.metadata_yaml is not None:
            attachments[METADATA_ATTACHMENT] = ("application/yaml", source.metadata_yaml)
        # Each role keeps the one frame its messages were recorded in (values as recorded: no
        # transform is applied), an empty one included: it stays empty (unknown) in the stored
        # headers, never 'world'. A role recorded in several frames is written in 'world' and its
        # frames stay listed in the provenance.
        frames = {role: d.frame_ids[0] for role, d in decoded.items()
                  if len(d.frame_ids) == 1 and d.frame_ids[0] != topics.FRAME_ID}
        log = TrialLog(
            series={role: d.series for role, d in decoded.items()},
            aux=aux,
            metadata=metadata,
            attachments=attachments,
            frames=frames,
        )
        # One recording, one trial, whichever container it came in (cutlab.ingest.identity).
        metadata["provenance"][identity.KEY] = identity.messages_sha256(log)
        return log
