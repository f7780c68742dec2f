"""Durable, atomic writes: every file cutlab writes goes through here.

A file is written to a temporary beside its target, flushed and fsynced, renamed over the target,
and the folder is fsynced so that the rename survives a power cut. A reader sees the old file or
the new one, never half of one; a killed writer leaves at most a ``.<name>.<pid>.part``
temporary, which the next write of the same file does not depend on (and which the store's and
doctor's scratch checks recognise by the pid in its name).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any


def fsync_dir(folder: Path | str) -> None:
    """Make a rename in ``folder`` durable (best effort: not every platform opens folders)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def naming(path: Path | str) -> Iterator[None]:
    """An ``OSError`` raised in the block without a file name (``write`` on a full disk, past a
    file-size limit) is raised again naming ``path``, so the user learns which file it was."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None or exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror, str(path)) from exc


def write_durable(path: Path, parts: bytes | Iterable[bytes]) -> str:
    """Write ``parts`` to ``path`` (no rename: for files inside a folder that is itself renamed into
    place), flushed and fsynced; returns their sha256."""
    with naming(path):
        return _write_parts(path, parts)


def _write_parts(path: Path, parts: bytes | Iterable[bytes]) -> str:
    digest = hashlib.sha256()
    with open(path, "wb") as f:
        for part in [parts] if isinstance(parts, bytes | bytearray | memoryview) else parts:
            f.write(part)
            digest.update(part)
        f.flush()
        os.fsync(f.fileno())
    return digest.hexdigest()


def sha256_file(path: Path | str) -> str:
    """Hex sha256 of a file's bytes, streamed (never the whole file in memory)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def temporary_beside(path: Path) -> Path:
    """The temporary a write of ``path`` goes through (its pid tells whether its writer still runs)."""
    return path.with_name(f".{path.name}.{os.getpid()}.part")


def _temporary_pid(name: str) -> int | None:
    """The writer's pid in a temporary's name (``.<name>.<pid>.part``), else None."""
    parts = name.split(".")
    if len(parts) >= 4 and parts[0] == "" and parts[-1] == "part" and parts[-2].isdigit():
        return int(parts[-2])
    return None


def dead_temporaries(folder: Path, *, recursive: bool = False) -> list[Path]:
    """The temporaries (``.<name>.<pid>.part``) under ``folder`` whose writer no longer runs: what a
    killed command left (a running writer's are never listed)."""
    if not folder.is_dir():
        return []
    found = folder.rglob(".*.part") if recursive else folder.glob(".*.part")
    return sorted(p for p in found
                  if (pid := _temporary_pid(p.name)) is not None and not pid_alive(pid) and p.is_file())


def remove_dead_temporaries(folder: Path, *, recursive: bool = False) -> int:
    """Delete :func:`dead_temporaries`; returns how many."""
    gone = 0
    for p in dead_temporaries(folder, recursive=recursive):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
            gone += 1
    return gone


def rename_into_place(tmp: Path, final: Path) -> None:
    """``os.replace`` a finished, fsynced file (or folder) onto ``final`` and fsync its folder."""
    os.replace(tmp, final)
    fsync_dir(final.parent)


@contextlib.contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """A temporary path for a writer that makes the file itself (a recorder, a copy): when the block
    ends without an error the file is fsynced and renamed onto ``path``; otherwise it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_beside(path)
    try:
        with naming(path):
            yield tmp
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        rename_into_place(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes_atomic(path: Path | str, parts: bytes | Iterable[bytes]) -> str:
    """Write ``parts`` (bytes, or an iterable of byte strings) to ``path`` atomically; returns sha256."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_beside(path)
    try:
        with naming(path):  # the file the user knows, not its temporary
            digest = _write_parts(tmp, parts)
        rename_into_place(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return digest


def write_text_atomic(path: Path | str, text: str) -> str:
    return write_bytes_atomic(path, text.encode("utf-8"))


def json_bytes(doc: Any) -> bytes:
    """The one JSON layout of cutlab's documents: keys sorted, indented by 2, a final newline."""
    return (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode("utf-8")


def write_json_atomic(path: Path | str, doc: Any) -> str:
    return write_bytes_atomic(path, json_bytes(doc))


def pid_alive(pid: int) -> bool:
    """Whether a process with this id runs (its temporaries must be left alone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: The lock file of a place one writer at a time may change (a collection's folder, a campaign's).
LOCK_NAME = ".cutlab.lock"


@contextlib.contextmanager
def one_writer(folder: Path | str, what: str, *, shared: bool = False,
               lock_name: str = LOCK_NAME, busy: str | None = None) -> Iterator[None]:
    """Hold ``folder``'s advisory lock (``fcntl.flock`` on ``lock_name``) for the block: a second
    writer of the same place is refused at once, naming the holder, instead of both writing (issue
    32: two collects into one folder both succeeded, one's trials silently replaced). The kernel
    drops the lock when the holder dies, so a killed writer never leaves the place locked.

    ``shared``: many holders at once (writers that a database already serialises, such as ingests
    into one catalog), each refused while an exclusive holder (its maintenance) has it, and the
    other way round. ``busy``: the refusal's words after the folder, where the holder is not one
    pid (``{holder}`` is replaced by what the exclusive holder wrote).

    Raises:
        InputError: another process holds the lock (its pid, as it wrote it).
    """
    import fcntl

    from cutlab.errors import InputError

    path = Path(folder) / lock_name
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "another process"
            words = (busy or "{what} is being written by pid {holder} now; wait for it to finish, or use "
                     "another folder").format(what=what, holder=holder)
            raise InputError(f"{folder}: {words}") from None
        if not shared:  # a shared holder is one of many: only the exclusive one says who it is
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # closing releases the lock
