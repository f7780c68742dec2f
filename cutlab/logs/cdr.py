"""Bulk CDR encoding and decoding of the fixed-layout messages of a cutlab trial log.

Every message type here is a run of float64 values, optionally preceded by a ``std_msgs/Header``.
So, for one frame_id, every message of a type has the same byte layout, and N messages can be
encoded or decoded as one ``(N, size)`` uint8 array with numpy instead of field by field.

Layout of a payload (XCDR1 / plain CDR, little-endian, offsets in bytes from the payload start)::

    0   encapsulation header 00 01 00 00 (CDR_LE, no options)
    4   header.stamp.sec       int32       } stamped types only; CDR alignment is relative
    8   header.stamp.nanosec   uint32      } to byte 4, i.e. the first byte after the
    12  frame_id length L      uint32      } encapsulation header
    16  frame_id bytes + NUL   L bytes
    ..  zero padding up to the next multiple of 8 (counted from byte 4)
    ..  k float64 values

Values are copied bytewise, so they are bit-identical to what ``mcap_ros2`` decodes (NaN payloads
and signed zeros included).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cutlab.logs import topics

#: Encapsulation header of little-endian plain CDR (representation id CDR_LE, options 0).
ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_ENCAP = 4
# Offsets from the payload start of the header fields of a stamped message.
_SEC, _NANOSEC, _FRAME_LEN, _FRAME = 4, 8, 12, 16
_NS_PER_S = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True)
class MessageType:
    """The fixed part of a message type's layout.

    Attributes:
        schema_name: ``pkg/msg/Type``.
        n_values: number of float64 values after the (optional) header, in field order.
        stamped: whether the message starts with a ``std_msgs/Header``.
    """

    schema_name: str
    n_values: int
    stamped: bool


#: The supported types. Value order: PoseStamped position x, y, z then orientation x, y, z, w;
#: WrenchStamped force then torque; TwistStamped linear then angular; Vector3Stamped and
#: PointStamped x, y, z; Float64 data.
MESSAGE_TYPES: dict[str, MessageType] = {
    t.schema_name: t
    for t in (
        MessageType(topics.POSE_STAMPED, 7, True),
        MessageType(topics.WRENCH_STAMPED, 6, True),
        MessageType(topics.VECTOR3_STAMPED, 3, True),
        MessageType(topics.TWIST_STAMPED, 6, True),
        MessageType(topics.FLOAT64, 1, False),
        MessageType(topics.POINT_STAMPED, 3, True),
    )
}


@dataclass
class Decoded:
    """Messages of one type decoded in bulk.

    Attributes:
        values: ``N x k`` float64, the message's float64 fields in :data:`MESSAGE_TYPES` order.
        sec: ``N`` int32 header.stamp.sec, or ``None`` for unstamped types.
        nanosec: ``N`` uint32 header.stamp.nanosec, or ``None``.
        frame_id: ``N`` object array of str, or ``None``.
    """

    values: np.ndarray
    sec: np.ndarray | None = None
    nanosec: np.ndarray | None = None
    frame_id: np.ndarray | None = None

    @property
    def stamp_ns(self) -> np.ndarray | None:
        """``N`` int64 header stamps in ns (``sec * 1e9 + nanosec``), or ``None``."""
        if self.sec is None or self.nanosec is None:
            return None
        return self.sec.astype(np.int64) * _NS_PER_S + self.nanosec.astype(np.int64)


def message_type(schema_name: str) -> MessageType:
    """The :class:`MessageType` of ``schema_name``; ``pkg/Type`` is accepted for ``pkg/msg/Type``.

    Raises:
        ValueError: the type is not one of :data:`MESSAGE_TYPES`.
    """
    name = schema_name
    parts = name.split("/")
    if len(parts) == 2:
        name = f"{parts[0]}/msg/{parts[1]}"
    try:
        return MESSAGE_TYPES[name]
    except KeyError:
        raise ValueError(f"unsupported message type {schema_name!r}") from None


def _align8(offset: np.ndarray | int) -> np.ndarray | int:
    """Round a CDR offset (counted from the end of the encapsulation header) up to 8."""
    return (offset + 7) // 8 * 8


def payload_size(schema_name: str, frame_id: str = topics.FRAME_ID) -> int:
    """Bytes of one encoded message of ``schema_name`` (encapsulation header included)."""
    mtype = message_type(schema_name)
    if not mtype.stamped:
        return _ENCAP + 8 * mtype.n_values
    return _values_offset(len(frame_id.encode()) + 1) + 8 * mtype.n_values


def _values_offset(frame_len: np.ndarray | int) -> np.ndarray | int:
    """Payload offset of the first float64 of a stamped message whose frame_id CDR length
    (bytes incl. the NUL) is ``frame_len``."""
    return _ENCAP + _align8(_FRAME - _ENCAP + frame_len)


def _encode_dtype(mtype: MessageType, frame: bytes) -> np.dtype:
    """Packed structured dtype of one payload (``frame`` includes the NUL)."""
    fields: list[tuple] = [("encap", "u1", (_ENCAP,))]
    if mtype.stamped:
        pad = _values_offset(len(frame)) - _FRAME - len(frame)
        fields += [("sec", "<i4"), ("nanosec", "<u4"), ("frame_len", "<u4")]
        fields += [("frame", "u1", (len(frame),))]
        if pad:
            fields += [("pad", "u1", (pad,))]
    fields += [("values", "<f8", (mtype.n_values,))]
    return np.dtype(fields)


def split_stamps(stamp_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split ``N`` int64 ns stamps into ROS 2 ``(sec int32, nanosec uint32)``, nanosec in
    ``[0, 1e9)`` (floor division, so negative stamps have negative sec).

    Raises:
        ValueError: a stamp's seconds do not fit an int32.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    sec, nanosec = np.divmod(stamp_ns, _NS_PER_S)
    if sec.size and (sec.min() < _INT32_MIN or sec.max() > _INT32_MAX):
        raise ValueError("stamp seconds out of the int32 range of builtin_interfaces/Time")
    return sec.astype(np.int32), nanosec.astype(np.uint32)


def encode(
    schema_name: str,
    values: np.ndarray,
    stamp_ns: np.ndarray | None = None,
    frame_id: str = topics.FRAME_ID,
) -> np.ndarray:
    """Encode N messages of one type at once.

    Args:
        schema_name: one of :data:`MESSAGE_TYPES`.
        values: ``N x k`` (or ``N`` when k == 1) float64, fields in :data:`MESSAGE_TYPES` order.
        stamp_ns: ``N`` int64 header stamps (ns); required for stamped types, ignored otherwise.
        frame_id: header.frame_id of every message.

    Returns:
        ``N x payload_size`` uint8; row i is message i's complete payload.
    """
    mtype = message_type(schema_name)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1 and mtype.n_values == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[1] != mtype.n_values:
        raise ValueError(
            f"{schema_name}: values must be N x {mtype.n_values}, got shape {values.shape}"
        )
    frame = frame_id.encode() + b"\x00"
    out = np.zeros(values.shape[0], dtype=_encode_dtype(mtype, frame))
    out["encap"] = np.frombuffer(ENCAPSULATION_LE, np.uint8)
    if mtype.stamped:
        if stamp_ns is None or np.shape(stamp_ns) != (values.shape[0],):
            raise ValueError(f"{schema_name}: stamp_ns must have shape ({values.shape[0]},)")
        out["sec"], out["nanosec"] = split_stamps(stamp_ns)
        out["frame_len"] = len(frame)
        out["frame"] = np.frombuffer(frame, np.uint8)
    out["values"] = values
    return out.view(np.uint8).reshape(values.shape[0], out.dtype.itemsize)


def _field(rows: np.ndarray, start: int, dtype: str) -> np.ndarray:
    """Column of little-endian scalars of ``dtype`` at byte ``start`` of every row."""
    width = np.dtype(dtype).itemsize
    return np.ascontiguousarray(rows[:, start : start + width]).view(dtype)[:, 0]


def _check_encapsulation(rows: np.ndarray, index: np.ndarray, schema_name: str) -> None:
    """Raise ValueError unless every row starts with the CDR_LE encapsulation header."""
    bad = np.flatnonzero(np.any(rows[:, :_ENCAP] != np.frombuffer(ENCAPSULATION_LE, "u1"), 1))
    if bad.size:
        got = bytes(rows[bad[0], :_ENCAP]).hex(" ")
        raise ValueError(
            f"{schema_name}: message {index[bad[0]]}: encapsulation header {got} is not "
            f"little-endian plain CDR (00 01 00 00)"
        )


def _decode_frames(rows: np.ndarray, frame_len: np.ndarray, width: int) -> np.ndarray:
    """``n`` object array of frame_id strings from the frame bytes of ``rows``.

    Decodes each distinct frame_id once (there is usually only one), not each message.
    """
    region = rows[:, _FRAME : _FRAME + width]
    # Zero what lies beyond each string (its NUL and CDR padding, whose content is arbitrary)
    # so that equal frame_ids give equal rows.
    keep = np.arange(width) < (frame_len[:, None].astype(np.int64) - 1)
    keyed = np.column_stack([frame_len.view(np.uint8).reshape(-1, 4), region * keep])
    if np.all(keyed == keyed[0]):
        # The usual case: one frame_id for every message.
        uniq, inverse = keyed[:1], np.zeros(len(keyed), np.intp)
    else:
        # Rows as single opaque items: sorting those is much faster than np.unique(axis=0).
        items = np.ascontiguousarray(keyed).view(np.dtype((np.void, keyed.shape[1])))[:, 0]
        uniq_items, inverse = np.unique(items, return_inverse=True)
        uniq = uniq_items.view(np.uint8).reshape(len(uniq_items), -1)
    names = np.empty(len(uniq), dtype=object)
    for j, row in enumerate(uniq):
        n = int(np.ascontiguousarray(row[:4]).view("<u4")[0])
        try:
            names[j] = bytes(row[4 : 4 + max(n - 1, 0)]).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"frame_id is not UTF-8: {exc}") from None
    return names[inverse.reshape(-1)]


def _decode_rows(rows: np.ndarray, mtype: MessageType, index: np.ndarray) -> Decoded:
    """Decode payloads of one length, ``rows`` (``n x length`` uint8); ``index`` gives each
    row's position in the caller's sequence, for error messages."""
    length = rows.shape[1]
    name = mtype.schema_name
    if length < _ENCAP:
        raise ValueError(f"{name}: message {index[0]}: {length} bytes is shorter than the header")
    _check_encapsulation(rows, index, name)
    start = length - 8 * mtype.n_values
    if not mtype.stamped:
        expected = _ENCAP + 8 * mtype.n_values
        if length != expected:
            raise ValueError(f"{name}: message {index[0]}: {length} bytes, expected {expected}")
        return Decoded(values=_values(rows, start, mtype.n_values))
    if start < _FRAME:
        raise ValueError(f"{name}: message {index[0]}: {length} bytes is too short")
    frame_len = _field(rows, _FRAME_LEN, "<u4")
    # The values must start exactly where the frame_id (and its padding) ends: this checks the
    # payload length against each message's own frame_id length.
    bad = np.flatnonzero(_values_offset(frame_len.astype(np.int64)) != start)
    if bad.size:
        raise ValueError(
            f"{name}: message {index[bad[0]]}: {length} bytes does not match a frame_id of "
            f"{frame_len[bad[0]]} bytes and {mtype.n_values} float64 values"
        )
    has_nul = frame_len > 0
    nul_at = _FRAME + frame_len.astype(np.int64) - 1
    bad = np.flatnonzero(has_nul & (rows[np.arange(len(rows)), np.maximum(nul_at, 0)] != 0))
    if bad.size:
        raise ValueError(f"{name}: message {index[bad[0]]}: frame_id is not NUL-terminated")
    return Decoded(
        values=_values(rows, start, mtype.n_values),
        sec=_field(rows, _SEC, "<i4"),
        nanosec=_field(rows, _NANOSEC, "<u4"),
        frame_id=_decode_frames(rows, frame_len, start - _FRAME),
    )


def _values(rows: np.ndarray, start: int, k: int) -> np.ndarray:
    """``n x k`` native float64 from the bytes ``[start, start + 8k)`` of every row."""
    raw = np.ascontiguousarray(rows[:, start : start + 8 * k]).view("<f8")
    return raw.astype(np.float64, copy=False)


def _rows_by_length(payloads: Sequence[bytes]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Group payloads by length: ``[(index n, rows n x length uint8), ...]``."""
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
    unique = np.unique(lengths)
    if len(unique) == 1:
        rows = np.frombuffer(b"".join(payloads), np.uint8).reshape(len(payloads), -1)
        return [(np.arange(len(payloads)), rows)]
    groups = []
    for length in unique:
        index = np.flatnonzero(lengths == length)
        joined = b"".join([payloads[i] for i in index])
        groups.append((index, np.frombuffer(joined, np.uint8).reshape(len(index), int(length))))
    return groups


def decode(schema_name: str, payloads: Sequence[bytes] | np.ndarray, first_index: int = 0) -> Decoded:
    """Decode N payloads of one type at once.

    Args:
        schema_name: one of :data:`MESSAGE_TYPES` (``pkg/Type`` accepted).
        payloads: a sequence of N raw payloads (bytes-like), or an ``N x length`` uint8 array.
            Lengths (that is, frame_id lengths) may differ between messages.
        first_index: the number errors give the first payload ("message {i}"), for a caller
            decoding a long topic a batch at a time.

    Returns:
        The decoded arrays, in the order of ``payloads``.

    Raises:
        ValueError: a payload does not match the type's layout (length, encapsulation header,
            frame_id length or terminator, frame_id encoding).
    """
    mtype = message_type(schema_name)
    if isinstance(payloads, np.ndarray):
        if payloads.dtype != np.uint8 or payloads.ndim != 2:
            raise ValueError("payload array must be N x length uint8")
        groups = [(np.arange(len(payloads)), payloads)]
    else:
        groups = _rows_by_length(payloads)
    n = sum(len(index) for index, _ in groups)
    if n == 0:
        return _empty(mtype)
    if len(groups) == 1:
        return _decode_rows(groups[0][1], mtype, groups[0][0] + first_index)
    return _merge(mtype, n, [(index, _decode_rows(rows, mtype, index + first_index))
                             for index, rows in groups])


def _empty(mtype: MessageType) -> Decoded:
    """Decoded of zero messages."""
    values = np.empty((0, mtype.n_values), np.float64)
    if not mtype.stamped:
        return Decoded(values)
    return Decoded(values, np.empty(0, np.int32), np.empty(0, np.uint32), np.empty(0, object))


def _merge(mtype: MessageType, n: int, parts: list[tuple[np.ndarray, Decoded]]) -> Decoded:
    """Scatter per-length decodings back into one Decoded of ``n`` messages in input order."""
    out = Decoded(np.empty((n, mtype.n_values), np.float64))
    if mtype.stamped:
        out.sec, out.nanosec = np.empty(n, np.int32), np.empty(n, np.uint32)
        out.frame_id = np.empty(n, object)
    for index, part in parts:
        out.values[index] = part.values
        if mtype.stamped:
            out.sec[index], out.nanosec[index] = part.sec, part.nanosec
            out.frame_id[index] = part.frame_id
    return out


@dataclass
class Batch:
    """One batch of a channel's messages, decoded as it was read (its payloads are not kept), for
    readers that bound memory by decoding a chunk at a time (:func:`cutlab.logs.mcap_read.read_mcap`
    with a ``transform``).

    Attributes:
        values: ``n x k`` float64, or None when the batch did not decode (see ``error``).
        stamp_ns: ``n`` int64 header stamps, for stamped types (else None).
        frames: the distinct frame_ids of the batch.
        error: why it did not decode.
    """

    values: np.ndarray | None
    stamp_ns: np.ndarray | None = None
    frames: frozenset[str] = frozenset()
    error: str | None = None


def decode_batch(schema_name: str, payloads: Sequence[bytes] | np.ndarray, first_index: int = 0) -> Batch:
    """:func:`decode` as a :class:`Batch`: a payload that does not decode gives a batch holding
    the error (raised by the caller if, and when, the topic is used)."""
    try:
        decoded = decode(schema_name, payloads, first_index)
    except ValueError as exc:
        return Batch(None, error=str(exc))
    frames = frozenset(decoded.frame_id.tolist()) if decoded.frame_id is not None else frozenset()
    return Batch(decoded.values, decoded.stamp_ns, frames)


#: Bytes of batches copied by :func:`join_batches` between returns of their memory to the system.
_TRIM_BYTES = 64 * 1024 * 1024


def join_batches(
    batches: list[Batch], width: int | None = None
) -> tuple[np.ndarray, np.ndarray | None, list[str]]:
    """Concatenate decoded batches, emptying ``batches`` as it goes: each batch is freed once
    copied, and the freed memory returned to the system (:mod:`cutlab.memory`), so that the peak is
    the result plus one batch rather than twice the result.

    Args:
        batches: decoded batches (``values`` not None), in message order; emptied.
        width: columns of the result (default: the batches' width); the batches fill the first
            ones, the rest are left for the caller to fill.

    Returns:
        ``(values N x width, stamp_ns N or None when a batch has no stamps, sorted frame_ids)``.
    """
    from cutlab.memory import return_free_memory

    n = sum(len(b.values) for b in batches)
    k = batches[0].values.shape[1] if batches else 0
    values = np.empty((n, k if width is None else width), np.float64)
    stamps = np.empty(n, np.int64) if all(b.stamp_ns is not None for b in batches) else None
    frames: set[str] = set()
    at = freed = 0
    batches.reverse()  # popped from the end, in message order
    while batches:
        batch = batches.pop()
        m = len(batch.values)
        values[at : at + m, : batch.values.shape[1]] = batch.values
        if stamps is not None:
            stamps[at : at + m] = batch.stamp_ns
        frames |= batch.frames
        at += m
        freed += batch.values.nbytes
        del batch
        if freed > _TRIM_BYTES:
            return_free_memory()
            freed = 0
    return_free_memory()
    return values, stamps, sorted(frames)

