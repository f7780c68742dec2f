"""MCAP files as numpy arrays: bulk writing of message streams, bulk reading of channels.

Writing (:func:`encode_mcap`): every stream is a topic with ``n`` fixed-size encoded payloads and
``n`` log times, each on its own clock. The messages of all streams are merged in log-time order
(ties: stream order) and laid out with numpy a chunk at a time, never one Python call per message
and never the whole file in memory:
``mcap.writer.Writer.add_message`` costs ~3.5 us per message, more than the whole budget of a
6,000-sample trial (see ``benchmarks/bench_trial_log.py``). The file is:

* data section: Header, Schemas, Channels, then chunks (zstd, each followed by its
  MessageIndex records), the Metadata records (by name), the Attachments, DataEnd;
* summary: Schemas, Channels, Statistics, ChunkIndexes, AttachmentIndexes, MetadataIndexes and
  SummaryOffsets, then the Footer.

Output is deterministic: the same streams, metadata and attachments give the same bytes
(attachment create_time is 0).

Reading (:func:`read_mcap`): the file is memory-mapped; ``mcap.reader.SeekingReader`` gives the
summary, metadata and attachments, and the chunk and message indexes gather each wanted channel's
payloads into arrays chunk by chunk (only one decompressed chunk is held at a time). Files without
complete indexes are read linearly with the ``mcap`` reader. Messages keep the order in which they
are stored (for files written here that is log-time order), so a recording whose clock went
backwards still shows it. Every failure becomes an :class:`~cutlab.errors.InputError` naming the
file.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import mmap
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import StreamReader
from numba import njit

from cutlab.atomic import write_bytes_atomic
from cutlab.errors import InputError

MAGIC = b"\x89MCAP0\r\n"
#: Uncompressed bytes per chunk (as mcap's own writer): small enough for partial reads.
CHUNK_SIZE = 1024 * 1024
#: Bytes hashed between page releases when a file is digested (see ``_Pages``).
_DIGEST_PIECE = 64 * 1024 * 1024
# Level 1: on trial data it compresses as well as the default level 3 in about half the time.
_ZSTD_LEVEL = 1

# Message record up to its payload: opcode, record length, channel id, sequence, log time,
# publish time (MCAP spec; packed, little-endian).
_MESSAGE_HEAD = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel_id", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.itemsize  # 31
_MESSAGE_FIXED = _MESSAGE_HEAD_SIZE - 9  # record body before the payload: 22 bytes
# The head's layout as the compiled writer writes it: opcode, and each field's byte offset.
_OP_MESSAGE = int(Opcode.MESSAGE)
_AT_LENGTH, _AT_CHANNEL, _AT_SEQUENCE, _AT_LOG_TIME, _AT_PUBLISH_TIME = (
    _MESSAGE_HEAD.fields[f][1] for f in ("length", "channel_id", "sequence", "log_time", "publish_time"))

PathLike = str | os.PathLike


# ----------------------------------------------------------------------------------- writing


@dataclass
class Stream:
    """One topic to write.

    Attributes:
        topic: channel topic.
        schema_name: ``pkg/msg/Type``; the channel's schema.
        schema_data: the schema's definition text (UTF-8).
        log_time: ``n`` int64 log times (ns), non-decreasing and >= 0; also the publish times.
        payloads: ``n x P`` uint8, row i the encoded payload of message i: an array, or any
            object with ``shape`` ``(n, P)`` whose ``[a:b]`` gives rows ``a..b-1`` as such an
            array (:class:`cutlab.logs.trial_mcap` encodes a series' rows only when asked).
    """

    topic: str
    schema_name: str
    schema_data: bytes
    log_time: np.ndarray
    payloads: Any


@dataclass
class AttachmentData:
    """One attachment to write."""

    name: str
    media_type: str
    data: bytes


class _FileBuilder:
    """Collects the file's bytes as a list of buffers, tracking offset and data-section CRC; the
    writer takes the buffers as it goes (:meth:`take`), so that a long log is never whole in memory.
    """

    def __init__(self) -> None:
        self.parts: list[Any] = []
        self.offset = 0
        self.crc = 0

    def add(self, data: Any) -> int:
        """Append raw bytes; returns their file offset."""
        start = self.offset
        self.parts.append(data)
        self.offset += memoryview(data).nbytes
        self.crc = zlib.crc32(data, self.crc)
        return start

    def add_records(self, *records: McapRecord) -> tuple[int, int]:
        """Append serialised records; returns (offset, length)."""
        builder = RecordBuilder()
        for record in records:
            record.write(builder)
        data = builder.end()
        return self.add(data), len(data)

    def take(self) -> list[Any]:
        """The buffers added since the last call."""
        parts, self.parts = self.parts, []
        return parts


@dataclass
class _Order:
    """Where every message goes in the file, without its bytes (those are built a chunk at a time).

    Attributes:
        channel: ``M`` uint16 channel id of each message, in file order.
        log_time: ``M`` int64 log times (non-decreasing).
        offset: ``M + 1`` int64 offsets of the records in the concatenation of all Message
            records (the last is its length).
        widths: record length of each stream's messages (streams have fixed-size payloads).
    """

    channel: np.ndarray
    log_time: np.ndarray
    offset: np.ndarray
    widths: np.ndarray


def _merge_order(streams: Sequence[Stream]) -> _Order:
    """Merge the streams' messages by log time (ties: stream order)."""
    counts = np.array([len(s.log_time) for s in streams], dtype=np.int64)
    n = int(counts.sum())
    channel = np.repeat(np.arange(1, len(streams) + 1, dtype=np.uint16), counts)
    times = np.concatenate([s.log_time for s in streams] + [np.empty(0, np.int64)])
    # lexsort is stable: equal (time, channel) keeps the stream's own order.
    order = np.lexsort((channel, times))
    channel, times = channel[order], times[order]
    del order  # M int64: the largest temporary of a long log
    widths = np.array([_MESSAGE_HEAD_SIZE + s.payloads.shape[1] for s in streams], np.int64)
    offset = np.zeros(n + 1, np.int64)
    np.cumsum(widths[channel.astype(np.intp) - 1], out=offset[1:])
    return _Order(channel, times, offset, widths)


def _records(streams: Sequence[Stream], order: _Order, a: int, b: int, done: list[int]) -> np.ndarray:
    """The Message records of messages ``[a, b)`` of the file, as uint8.

    ``done[s]`` counts the messages of stream ``s`` before ``a`` and is advanced: a stream's
    messages in the window are the next ones of that stream, so its payloads are asked for by one
    slice (a lazy stream encodes only those); one compiled pass then writes every record.
    """
    channel = order.channel[a:b]
    counts = np.bincount(channel, minlength=len(streams) + 1)[1:]
    payloads = tuple(np.ascontiguousarray(stream.payloads[d : d + int(k)], dtype=np.uint8)
                     for stream, d, k in zip(streams, done, counts, strict=True))
    out = np.empty(int(order.offset[b] - order.offset[a]), np.uint8)
    _place_records(out, channel, order.offset[a:b] - order.offset[a], order.log_time[a:b],
                   np.asarray(done, dtype=np.int64), payloads)
    for s, k in enumerate(counts.tolist()):
        done[s] += k
    return out


@njit(cache=True)
def _put_le(out: np.ndarray, at: int, value: int, size: int) -> None:
    for i in range(size):
        out[at + i] = (value >> (8 * i)) & 0xFF


@njit(cache=True)
def _place_records(out, channel, starts, log_time, first, payloads):  # pragma: no cover - compiled
    """Write message ``m``'s record at ``starts[m]`` of ``out``: the head (opcode, length,
    channel id, sequence = the message's index in its stream, wrapping at 2^32, log and publish
    time; little-endian) and the next payload row of its stream (``payloads[channel - 1]``; stream
    ``s`` starts at index ``first[s]``)."""
    taken = np.zeros(len(first), np.int64)
    for m in range(channel.shape[0]):
        s = channel[m] - 1
        rows = payloads[s]
        at, width = starts[m], rows.shape[1]
        out[at] = _OP_MESSAGE
        _put_le(out, at + _AT_LENGTH, _MESSAGE_FIXED + width, 8)
        _put_le(out, at + _AT_CHANNEL, s + 1, 2)
        _put_le(out, at + _AT_SEQUENCE, (first[s] + taken[s]) & 0xFFFFFFFF, 4)
        _put_le(out, at + _AT_LOG_TIME, log_time[m], 8)
        _put_le(out, at + _AT_PUBLISH_TIME, log_time[m], 8)
        out[at + _MESSAGE_HEAD_SIZE:at + _MESSAGE_HEAD_SIZE + width] = rows[taken[s]]
        taken[s] += 1


def _message_index(channel_id: int, times: np.ndarray, offsets: np.ndarray) -> bytes:
    """A MessageIndex record: ``(log_time, offset in chunk)`` of each of a channel's messages."""
    entries = np.empty((len(times), 2), "<u8")
    entries[:, 0], entries[:, 1] = times, offsets
    body = entries.tobytes()
    return struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(body), channel_id, len(body)) + body


def _write_chunks(out: _FileBuilder, streams: Sequence[Stream], order: _Order) -> Iterator[ChunkIndex]:
    """Append the chunks (whole messages, about CHUNK_SIZE bytes each) and message indexes,
    yielding each chunk's index once its bytes are in ``out`` (so that the caller can pass them
    on before the next chunk is built)."""
    n = len(order.channel)
    starts = order.offset[:-1]
    # A chunk holds the messages that start in its CHUNK_SIZE window of the record bytes.
    firsts = np.searchsorted(starts, np.arange(0, int(order.offset[-1]), CHUNK_SIZE))
    bounds = np.unique(np.append(firsts, n))
    compressor = zstandard.ZstdCompressor(level=_ZSTD_LEVEL)
    done = [0] * len(streams)
    for a, b in itertools.pairwise(bounds.tolist()):
        data = _records(streams, order, a, b, done)
        chunk = Chunk(
            compression="zstd",
            data=compressor.compress(data),
            message_start_time=int(order.log_time[a]),
            message_end_time=int(order.log_time[b - 1]),
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=data.nbytes,
        )
        del data
        start, length = out.add_records(chunk)
        index_start = out.offset
        channel = order.channel[a:b]
        local = starts[a:b] - starts[a]
        offsets = {}
        for channel_id in range(1, len(streams) + 1):
            mine = channel == channel_id
            if mine.any():
                entry = _message_index(channel_id, order.log_time[a:b][mine], local[mine])
                offsets[channel_id] = out.add(entry)
        yield ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            chunk_start_offset=start,
            chunk_length=length,
            message_index_offsets=offsets,
            message_index_length=out.offset - index_start,
            compression=chunk.compression,
            compressed_size=len(chunk.data),
            uncompressed_size=chunk.uncompressed_size,
        )


def _summary(out: _FileBuilder, groups: list[tuple[int, list[McapRecord]]]) -> None:
    """Append the summary section (non-empty groups, then their SummaryOffsets) and Footer."""
    summary_start = out.offset
    builder = RecordBuilder()
    offsets = []
    for opcode, records in groups:
        if not records:
            continue
        group_start = builder.count
        for record in records:
            record.write(builder)
        offsets.append(SummaryOffset(opcode, summary_start + group_start, builder.count - group_start))
    offset_start = summary_start + builder.count
    for offset in offsets:
        offset.write(builder)
    summary = builder.end()
    out.add(summary)
    # The footer CRC covers the summary and the footer up to the CRC field.
    footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
    crc = zlib.crc32(footer_head, zlib.crc32(summary))
    out.add_records(Footer(summary_start, offset_start, crc))
    out.add(MAGIC)


def _schemas_and_channels(
    streams: Sequence[Stream], schema_encoding: str, message_encoding: str
) -> tuple[list[Schema], list[Channel]]:
    """One Schema per message type used (ids from 1 in first-use order), one Channel per stream
    (ids from 1 in stream order)."""
    schemas: dict[str, Schema] = {}
    for s in streams:
        if s.schema_name not in schemas:
            schemas[s.schema_name] = Schema(
                id=len(schemas) + 1, name=s.schema_name, encoding=schema_encoding, data=s.schema_data
            )
    channels = [
        Channel(
            id=i,
            topic=s.topic,
            message_encoding=message_encoding,
            schema_id=schemas[s.schema_name].id,
            metadata={},
        )
        for i, s in enumerate(streams, 1)
    ]
    return list(schemas.values()), channels


def encode_mcap(
    streams: Sequence[Stream],
    metadata: dict[str, dict[str, str]],
    attachments: Sequence[AttachmentData],
    *,
    profile: str,
    library: str,
    schema_encoding: str,
    message_encoding: str,
) -> Iterator[Any]:
    """The complete MCAP file as buffers, produced a chunk at a time (peak memory: the streams'
    arrays, about 18 bytes per message of ordering, and one chunk; a stream's ``payloads`` may
    be a lazy object that encodes the rows asked for, see :class:`Stream`).

    Args:
        streams: the topics, in channel order (also the order of messages with equal log times).
        metadata: Metadata records, name -> string map, written in name order.
        attachments: written in the given order, ``log_time`` the first message's log time.
    """
    out = _FileBuilder()
    out.add(MAGIC)
    out.add_records(Header(profile=profile, library=library))
    schemas, channels = _schemas_and_channels(streams, schema_encoding, message_encoding)
    out.add_records(*schemas, *channels)
    order = _merge_order(streams)
    chunk_indexes = []
    for index in _write_chunks(out, streams, order):
        chunk_indexes.append(index)
        yield from out.take()
    metadata_indexes = []
    for name in sorted(metadata):
        offset, length = out.add_records(Metadata(name=name, metadata=metadata[name]))
        metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
    t0 = int(order.log_time[0]) if len(order.log_time) else 0
    t1 = int(order.log_time[-1]) if len(order.log_time) else 0
    attachment_indexes = []
    for a in attachments:
        record = Attachment(
            create_time=0, log_time=t0, name=a.name, media_type=a.media_type, data=a.data
        )
        offset, length = out.add_records(record)
        attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                log_time=t0,
                create_time=0,
                data_size=len(a.data),
                name=a.name,
                media_type=a.media_type,
            )
        )
    out.add_records(DataEnd(data_section_crc=out.crc))
    counts = np.bincount(order.channel, minlength=len(channels) + 1)
    stats = Statistics(
        message_count=len(order.channel),
        schema_count=len(schemas),
        channel_count=len(channels),
        attachment_count=len(attachment_indexes),
        metadata_count=len(metadata_indexes),
        chunk_count=len(chunk_indexes),
        message_start_time=t0,
        message_end_time=t1,
        channel_message_counts={c.id: int(counts[c.id]) for c in channels if counts[c.id]},
    )
    _summary(
        out,
        [
            (Opcode.SCHEMA, schemas),
            (Opcode.CHANNEL, channels),
            (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, attachment_indexes),
            (Opcode.METADATA_INDEX, metadata_indexes),
        ],
    )
    yield from out.take()


def write_atomic(path: PathLike, parts: Iterable[bytes]) -> str:
    """Write ``parts`` to ``path`` atomically and durably (:mod:`cutlab.atomic`), consuming them
    one at a time; returns sha256.

    On any failure the temporary is removed and ``path`` is left as it was.
    """
    return write_bytes_atomic(path, parts)




# ----------------------------------------------------------------------------------- reading


@dataclass
class ChannelData:
    """One channel's messages as read, in stored order.

    Attributes:
        channel, schema: the records (``schema`` None for schemaless channels).
        log_time: ``n`` int64 log times.
        payloads: ``n x P`` uint8 when all payloads have one length, else a list of bytes; empty
            when :func:`read_mcap` was given a ``transform``.
        parts: with a ``transform``, what it returned for each batch of messages, in order (the
            payloads themselves are not kept).
    """

    channel: Channel
    schema: Schema | None
    log_time: np.ndarray
    payloads: np.ndarray | list[bytes]
    parts: list[Any] = field(default_factory=list)


@dataclass
class McapContents:
    """What :func:`read_mcap` found.

    Attributes:
        channels: channel id -> messages, for the wanted channels (every channel of the summary,
            or seen in the file, that ``want`` accepts; those without messages too).
        seen: channel id -> ``(channel, schema)`` of every channel, wanted or not.
        metadata, attachments: every Metadata and Attachment record (when asked for).
        sha256: hex digest of the file's bytes (when asked for).
    """

    channels: dict[int, ChannelData] = field(default_factory=dict)
    seen: dict[int, tuple[Channel, Schema | None]] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    sha256: str | None = None


class _Malformed(Exception):
    """A structural problem found by this module's own parsing (becomes an InputError)."""


def _u(fmt: str, buf: memoryview, offset: int) -> tuple:
    """``struct.unpack_from`` that reports reads past the end as :class:`_Malformed`."""
    if offset < 0 or offset + struct.calcsize(fmt) > len(buf):
        raise _Malformed(f"record at byte {offset} runs past the end of the file")
    return struct.unpack_from(fmt, buf, offset)


def _read_chunk(buf: memoryview, index: ChunkIndex) -> np.ndarray:
    """The decompressed, CRC-checked records of the chunk at ``index`` as uint8."""
    at = index.chunk_start_offset
    opcode, _ = _u("<BQ", buf, at)
    if opcode != Opcode.CHUNK:
        raise _Malformed(f"no chunk record at byte {at}")
    _, _, size, crc, name_len = _u("<QQQII", buf, at + 9)
    compression = bytes(buf[at + 41 : at + 41 + name_len]).decode()
    (data_len,) = _u("<Q", buf, at + 41 + name_len)
    start = at + 49 + name_len
    if start + data_len > len(buf):
        raise _Malformed(f"chunk at byte {at} runs past the end of the file")
    data = buf[start : start + data_len]
    if size > len(buf) * 1024 + CHUNK_SIZE:
        raise _Malformed(f"chunk at byte {at} claims an implausible size of {size} bytes")
    if compression == "zstd":
        raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == "lz4":
        import lz4.frame  # only foreign files use lz4

        raw = lz4.frame.decompress(data)
    elif compression == "":
        raw = bytes(data)
    else:
        raise _Malformed(f"unsupported chunk compression {compression!r}")
    if len(raw) != size or (crc and zlib.crc32(raw) != crc):
        raise _Malformed(f"chunk at byte {at} is corrupt (size or CRC mismatch)")
    return np.frombuffer(raw, np.uint8)


def _message_index_size(buf: memoryview, at: int, channel_id: int) -> int:
    """Number of entries of the MessageIndex record at ``at``, after checking its header."""
    opcode, _, found, body = _u("<BQHI", buf, at)
    if opcode != Opcode.MESSAGE_INDEX or found != channel_id or body % 16:
        raise _Malformed(f"bad message index at byte {at}")
    if at + 15 + body > len(buf):
        raise _Malformed(f"message index at byte {at} runs past the end of the file")
    return body // 16


def _read_message_index(buf: memoryview, at: int, n: int) -> np.ndarray:
    """``n x 2`` uint64 ``(log_time, offset)`` entries of the (checked) MessageIndex at ``at``."""
    # A copy, so that no view of the memory map outlives the read.
    return np.frombuffer(buf, "<u8", count=2 * n, offset=at + 15).reshape(-1, 2).copy()


def _rows_at(chunk: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """``n x width`` copy of the bytes of ``chunk`` at each offset; the caller has checked that
    they lie inside ``chunk``."""
    if len(offsets) > 1:
        step = np.diff(offsets)
        if step[0] >= width and np.all(step == step[0]):
            # Evenly spaced records (a log on one clock): a strided view is ~10x faster than
            # gathering with a fancy index.
            view = np.lib.stride_tricks.as_strided(
                chunk[offsets[0] :], (len(offsets), width), (int(step[0]), 1), writeable=False
            )
            return view.copy()
    return chunk[offsets[:, None] + np.arange(width)]


def _gather(chunk: np.ndarray, channel_id: int, entries: np.ndarray) -> tuple[np.ndarray, Any]:
    """Messages of one channel in one chunk, in stored order: ``(log_time n, payloads)``, checked
    against the records found at the indexed offsets."""
    if np.any(np.diff(entries[:, 1].astype(np.int64)) < 0):
        entries = entries[np.argsort(entries[:, 1], kind="stable")]
    offsets = entries[:, 1].astype(np.int64)
    if offsets.size and (offsets.min() < 0 or offsets.max() + _MESSAGE_HEAD_SIZE > len(chunk)):
        raise _Malformed("message index points outside its chunk")
    head = _rows_at(chunk, offsets, _MESSAGE_HEAD_SIZE).view(_MESSAGE_HEAD)[:, 0]
    length = head["length"].astype(np.int64)
    if (
        np.any(head["opcode"] != Opcode.MESSAGE)
        or np.any(head["channel_id"] != channel_id)
        or np.any(head["log_time"] != entries[:, 0])
        or np.any(length < _MESSAGE_FIXED)
        or np.any(offsets + 9 + length > len(chunk))
    ):
        raise _Malformed(f"message index of channel {channel_id} does not match its chunk")
    sizes = length - _MESSAGE_FIXED
    starts = offsets + _MESSAGE_HEAD_SIZE
    # A copy: a view of the field would keep every message's 31-byte head alive.
    log_time = head["log_time"].astype(np.int64)
    if sizes.size and np.all(sizes == sizes[0]):
        return log_time, _rows_at(chunk, starts, int(sizes[0]))
    raw = chunk.tobytes()
    return log_time, [raw[s : s + n] for s, n in zip(starts, sizes, strict=True)]


def join_payloads(parts: Sequence[np.ndarray | list[bytes]]) -> np.ndarray | list[bytes]:
    """Concatenate payload groups: one array when all share a width, else a bytes list."""
    arrays = [p for p in parts if isinstance(p, np.ndarray)]
    if len(arrays) == len(parts) and len({a.shape[1] for a in arrays if len(a)}) <= 1:
        arrays = [a for a in arrays if len(a)] or arrays[:1]
        return np.concatenate(arrays) if arrays else np.empty((0, 0), np.uint8)
    out: list[bytes] = []
    for p in parts:
        out += [r.tobytes() for r in p] if isinstance(p, np.ndarray) else p
    return out


_Want = Callable[[Channel, Schema | None], bool]
#: ``(channel, schema, log_time n, payloads) -> part``: applied to each batch of a wanted
#: channel's messages as they are read (a chunk's worth, or :data:`_LINEAR_BATCH` messages).
Transform = Callable[[Channel, Schema | None, np.ndarray, Any], Any]
#: Messages per channel gathered before a transform is applied, when a file is read linearly.
_LINEAR_BATCH = 1 << 16


class _Gathered:
    """One wanted channel's messages as they are read: payload batches, or their transforms."""

    def __init__(self, channel: Channel, schema: Schema | None, transform: Transform | None):
        self.channel, self.schema, self.transform = channel, schema, transform
        self.times: list[np.ndarray] = []
        self.parts: list[Any] = []

    def add(self, log_time: np.ndarray, payloads: Any) -> None:
        self.times.append(log_time)
        self.parts.append(payloads if self.transform is None
                          else self.transform(self.channel, self.schema, log_time, payloads))

    def result(self) -> ChannelData:
        t = np.concatenate(self.times).astype(np.int64, copy=False) if self.times else np.empty(0, np.int64)
        if self.transform is not None:
            return ChannelData(self.channel, self.schema, t, [], self.parts)
        return ChannelData(self.channel, self.schema, t, join_payloads(self.parts))


class _Pages:
    """Gives the pages of a read-only file mapping back once they are read: without this a long
    file's every page stays resident (and counted in the process's RSS) until it is closed."""

    def __init__(self, mm: mmap.mmap):
        self.mm = mm

    def release(self, start: int, end: int) -> None:
        advice = getattr(mmap, "MADV_DONTNEED", None)
        start -= start % mmap.PAGESIZE
        if advice is None or end <= start:
            return
        with contextlib.suppress(OSError, ValueError):
            self.mm.madvise(advice, start, min(end, len(self.mm)) - start)


def _indexed_channels(
    buf: memoryview, summary: Any, want: _Want, transform: Transform | None, pages: _Pages
) -> dict[int, ChannelData] | None:
    """Every wanted channel's messages via the chunk and message indexes, or None when the
    indexes do not cover every message (then the caller reads linearly). One chunk and its
    message indexes are held at a time."""
    if summary.statistics is None:
        return None
    wanted = {c for c, ch in summary.channels.items() if want(ch, summary.schemas.get(ch.schema_id))}
    # First only the index sizes (to check they cover every message), then the entries chunk by
    # chunk: a long file's entries (16 bytes a message) are never all held.
    per_chunk: list[tuple[ChunkIndex, dict[int, tuple[int, int]]]] = []
    total = 0
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        entries = {}
        for channel_id, at in index.message_index_offsets.items():
            if channel_id not in summary.channels:
                raise _Malformed(f"message index of unknown channel {channel_id}")
            n = _message_index_size(buf, at, channel_id)
            total += n
            if channel_id in wanted and n:
                entries[channel_id] = (at, n)
        per_chunk.append((index, entries))
    if total != summary.statistics.message_count:
        return None
    gathered = {
        c: _Gathered(summary.channels[c], summary.schemas.get(summary.channels[c].schema_id), transform)
        for c in sorted(wanted)
    }
    for index, entries in per_chunk:
        if not entries:
            continue
        chunk = _read_chunk(buf, index)
        for channel_id, (at, n) in entries.items():
            gathered[channel_id].add(*_gather(chunk, channel_id, _read_message_index(buf, at, n)))
        del chunk
        pages.release(index.chunk_start_offset,
                      index.chunk_start_offset + index.chunk_length + index.message_index_length)
    return {c: g.result() for c, g in gathered.items()}


def _linear_channels(
    reader: SeekingReader,
    summary: Any,
    want: _Want,
    seen: dict[int, tuple[Channel, Schema | None]],
    transform: Transform | None,
) -> dict[int, ChannelData]:
    """Fallback for files without complete indexes: the wanted channels' messages by iterating
    the mcap reader, in stored order; fills ``seen`` with every channel met."""
    gathered: dict[int, _Gathered] = {}
    times: dict[int, list[int]] = {}
    data: dict[int, list[bytes]] = {}

    def start(c: int) -> None:
        if want(*seen[c]):
            gathered[c] = _Gathered(*seen[c], transform)
            times[c], data[c] = [], []

    def flush(c: int) -> None:
        if times[c]:
            gathered[c].add(np.array(times[c], dtype=np.uint64).astype(np.int64), data[c])
            times[c], data[c] = [], []

    if summary is not None:
        for c, ch in summary.channels.items():
            seen[c] = (ch, summary.schemas.get(ch.schema_id))
            start(c)
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        if channel.id not in seen:
            seen[channel.id] = (channel, schema)
            start(channel.id)
        if channel.id in times:
            times[channel.id].append(message.log_time)
            data[channel.id].append(message.data)
            if transform is not None and len(times[channel.id]) >= _LINEAR_BATCH:
                flush(channel.id)
    for c in times:
        flush(c)
    return {c: gathered[c].result() for c in sorted(gathered)}


def _side_records(
    reader: SeekingReader, summary: Any, stream: IO[bytes], size: int
) -> tuple[list[Metadata], list[Attachment]]:
    """All Metadata and Attachment records: via the summary's indexes when they list them all,
    else by scanning the file (SeekingReader trusts a summary without those indexes, and then
    finds none)."""
    stats = summary.statistics if summary is not None else None
    if stats is not None and (stats.metadata_count, stats.attachment_count) == (
        len(summary.metadata_indexes),
        len(summary.attachment_indexes),
    ):
        return list(reader.iter_metadata()), list(reader.iter_attachments())
    stream.seek(0)
    metadata, attachments = [], []
    for record in StreamReader(stream, record_size_limit=size).records:
        if isinstance(record, Metadata):
            metadata.append(record)
        elif isinstance(record, Attachment):
            attachments.append(record)
    return metadata, attachments


@contextlib.contextmanager
def input_errors(name: str, what: str = "MCAP file") -> Iterator[None]:
    """Turn any failure inside the block into an InputError ``"{name}: ..."``."""
    try:
        yield
    except InputError:
        raise
    except OSError as exc:
        raise InputError(f"{name}: cannot read: {exc.strerror or exc}") from exc
    except Exception as exc:  # mcap's McapError, EndOfFile, struct.error, MemoryError, ...
        detail = str(exc) or type(exc).__name__
        raise InputError(f"{name}: not a valid {what}: {detail}") from exc


def _check_magic(name: str, buf: memoryview) -> None:
    """A readable reason for the commonest bad inputs: not MCAP at all, or cut off."""
    if len(buf) < 2 * len(MAGIC) or bytes(buf[: len(MAGIC)]) != MAGIC:
        raise InputError(f"{name}: not an MCAP file (no MCAP magic at the start)")
    if bytes(buf[-len(MAGIC) :]) != MAGIC:
        raise InputError(
            f"{name}: truncated MCAP file (no end magic: the recording was cut off or is "
            f"incomplete; `mcap recover` may rescue it)"
        )


def read_mcap(
    path: PathLike,
    *,
    want: _Want | None = None,
    messages: bool = True,
    side_records: bool = True,
    digest: bool = False,
    name: str | None = None,
    transform: Transform | None = None,
) -> McapContents:
    """Read an MCAP file.

    Args:
        path: the file.
        want: which channels' messages to gather (default: all).
        messages: False to read only the summary, metadata and attachments.
        side_records: whether to read the Metadata and Attachment records.
        digest: whether to compute the sha256 of the file's bytes.
        name: how errors name the file (default ``str(path)``).
        transform: applied to each batch of a wanted channel's messages as it is read (see
            :data:`Transform`); the channels' ``parts`` then hold what it returned and no
            payloads are kept, so that memory is bounded by the transformed data.

    Raises:
        InputError: ``"{name}: <problem>"`` for any unreadable, non-MCAP, truncated or corrupt file.
    """
    name = str(path) if name is None else name
    want = want or (lambda channel, schema: True)
    with input_errors(name), open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise InputError(f"{name}: not an MCAP file (empty)")
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        pages = _Pages(mm)
        buf = memoryview(mm)
        _check_magic(name, buf)
        out = McapContents()
        if digest:
            sha = hashlib.sha256()
            for at in range(0, size, _DIGEST_PIECE):
                sha.update(buf[at : at + _DIGEST_PIECE])
                pages.release(at, at + _DIGEST_PIECE)
            out.sha256 = sha.hexdigest()
        # A record length beyond the file size can only come from corruption; the limit stops
        # the reader from trying to allocate it (foxglove/mcap#1220).
        reader = SeekingReader(f, record_size_limit=size)
        summary = reader.get_summary()
        if messages:
            channels = (_indexed_channels(buf, summary, want, transform, pages)
                        if summary is not None else None)
            if channels is None:
                channels = _linear_channels(reader, summary, want, out.seen, transform)
            else:
                out.seen = {
                    c: (ch, summary.schemas.get(ch.schema_id)) for c, ch in summary.channels.items()
                }
            out.channels = channels
        if side_records:
            out.metadata, out.attachments = _side_records(reader, summary, f, size)
        return out
