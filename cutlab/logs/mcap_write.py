"""MCAP files written from numpy arrays: bulk writing of message streams.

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
(attachment create_time is 0). :mod:`cutlab.logs.mcap_read` reads them back.
"""

from __future__ import annotations

import itertools
import struct
import zlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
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
from numba import njit

from cutlab.atomic import write_bytes_atomic
from cutlab.logs.mcap_records import MAGIC, MESSAGE_FIXED, MESSAGE_HEAD, MESSAGE_HEAD_SIZE, PathLike

#: Uncompressed bytes per chunk (as mcap's own writer): small enough for partial reads.
CHUNK_SIZE = 1024 * 1024
# Level 1: on trial data it compresses as well as the default level 3 in about half the time.
_ZSTD_LEVEL = 1
# The head's layout as the compiled writer writes it: opcode, and each field's byte offset.
_OP_MESSAGE = int(Opcode.MESSAGE)
_AT_LENGTH, _AT_CHANNEL, _AT_SEQUENCE, _AT_LOG_TIME, _AT_PUBLISH_TIME = (
    MESSAGE_HEAD.fields[f][1] for f in ("length", "channel_id", "sequence", "log_time", "publish_time"))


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
    widths = np.array([MESSAGE_HEAD_SIZE + s.payloads.shape[1] for s in streams], np.int64)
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
        _put_le(out, at + _AT_LENGTH, MESSAGE_FIXED + width, 8)
        _put_le(out, at + _AT_CHANNEL, s + 1, 2)
        _put_le(out, at + _AT_SEQUENCE, (first[s] + taken[s]) & 0xFFFFFFFF, 4)
        _put_le(out, at + _AT_LOG_TIME, log_time[m], 8)
        _put_le(out, at + _AT_PUBLISH_TIME, log_time[m], 8)
        out[at + MESSAGE_HEAD_SIZE:at + MESSAGE_HEAD_SIZE + width] = rows[taken[s]]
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
