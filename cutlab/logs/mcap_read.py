"""MCAP files read into numpy arrays: bulk reading of channels.

Reading (:func:`read_mcap`): the file is memory-mapped; ``mcap.reader.SeekingReader`` gives the
summary, metadata and attachments, and the chunk and message indexes gather each wanted channel's
payloads into arrays chunk by chunk (only one decompressed chunk is held at a time). Files without
complete indexes are read linearly with the ``mcap`` reader. Messages keep the order in which they
are stored (for files written here that is log-time order), so a recording whose clock went
backwards still shows it. Every failure becomes an :class:`~cutlab.errors.InputError` naming the
file. :mod:`cutlab.logs.mcap_write` writes the files cutlab makes.
"""

from __future__ import annotations

import contextlib
import hashlib
import mmap
import os
import struct
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    ChunkIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader

from cutlab.errors import InputError
from cutlab.logs.mcap_records import MAGIC, MESSAGE_FIXED, MESSAGE_HEAD, MESSAGE_HEAD_SIZE, PathLike

#: Bytes hashed between page releases when a file is digested (see ``_Pages``).
_DIGEST_PIECE = 64 * 1024 * 1024
#: Bytes a chunk may claim above 1024 times the whole file's size (zstd's best ratio is far below).
_SIZE_SLACK = 1024 * 1024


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
    if size > len(buf) * 1024 + _SIZE_SLACK:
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
    if offsets.size and (offsets.min() < 0 or offsets.max() + MESSAGE_HEAD_SIZE > len(chunk)):
        raise _Malformed("message index points outside its chunk")
    head = _rows_at(chunk, offsets, MESSAGE_HEAD_SIZE).view(MESSAGE_HEAD)[:, 0]
    length = head["length"].astype(np.int64)
    if (
        np.any(head["opcode"] != Opcode.MESSAGE)
        or np.any(head["channel_id"] != channel_id)
        or np.any(head["log_time"] != entries[:, 0])
        or np.any(length < MESSAGE_FIXED)
        or np.any(offsets + 9 + length > len(chunk))
    ):
        raise _Malformed(f"message index of channel {channel_id} does not match its chunk")
    sizes = length - MESSAGE_FIXED
    starts = offsets + MESSAGE_HEAD_SIZE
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


#: The Footer record before the end magic: opcode, length (20), summary start, summary offset
#: start, summary CRC; and the DataEnd record before the summary: opcode, length (4), data CRC.
_FOOTER = struct.Struct("<BQQQI")
_DATA_END = struct.Struct("<BQI")
_OP_FOOTER, _OP_DATA_END = 0x02, 0x0F
_CRC_PIECE = 1 << 24


def _crc32(buf: memoryview, start: int, end: int) -> int:
    crc = 0
    for at in range(start, end, _CRC_PIECE):
        crc = zlib.crc32(buf[at : min(at + _CRC_PIECE, end)], crc)
    return crc


def _check_crcs(name: str, buf: memoryview) -> None:
    """The summary section's and the data section's CRC-32s, where the writer recorded them (0
    means it did not): a flipped byte in the summary or in a record outside every chunk (the trial
    metadata record among them) is a corrupt file, never a new class or gain (issue 32)."""
    size = len(buf)
    footer_at = size - len(MAGIC) - _FOOTER.size
    if footer_at < len(MAGIC):
        return
    op, length, summary_start, _offsets, summary_crc = _FOOTER.unpack_from(buf, footer_at)
    if op != _OP_FOOTER or length != _FOOTER.size - 9:  # the footer is fixed-size, right before the magic
        raise InputError(f"{name}: corrupt MCAP file (no footer record before its closing magic)")
    if summary_start and summary_crc and not len(MAGIC) <= summary_start <= footer_at:
        raise InputError(f"{name}: corrupt MCAP file (the footer points the summary outside the file)")
    if summary_crc and _crc32(buf, summary_start or footer_at, size - len(MAGIC) - 4) != summary_crc:
        raise InputError(f"{name}: corrupt MCAP file (its summary section's CRC does not match: a damaged "
                         "or altered byte)")
    data_end_at = (summary_start or footer_at) - _DATA_END.size
    if data_end_at < len(MAGIC):
        return
    op, length, data_crc = _DATA_END.unpack_from(buf, data_end_at)
    if (op != _OP_DATA_END or length != 4) and summary_crc:
        # the data section ends with a data-end record right before the summary; a writer that
        # records CRCs writes it whole (a flipped byte in its length was read past, issue 32)
        raise InputError(f"{name}: corrupt MCAP file (no data-end record where its data section ends)")
    if op == _OP_DATA_END and length == 4 and data_crc and _crc32(buf, 0, data_end_at) != data_crc:
        raise InputError(f"{name}: corrupt MCAP file (its data section's CRC does not match: a damaged or "
                         "altered byte in its records)")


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
        _check_crcs(name, buf)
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
