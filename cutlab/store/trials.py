"""Content-addressed trial files under ``datasets/trials/<aa>/<sha256>.mcap`` and their rows.

A trial's id is the sha256 of its canonical MCAP bytes. Files are written to the store's own
scratch folder, fsynced and renamed into place, then the catalog row is committed: a killed
process leaves the store as it was, or with whole trials only (at worst a file whose row was not
yet committed, which the next ingest of the same content adopts and ``verify`` reports).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cutlab.atomic import one_writer, pid_alive, rename_into_place, sha256_file
from cutlab.config import ConfigError
from cutlab.errors import InputError
from cutlab.paths import Home, is_trial_id
from cutlab.store.catalog import Catalog, TrialRow
from cutlab.timestamps import utc_now
from cutlab.trial import TrialLog


def require_store(home: Home) -> Home:
    """``home``, which must hold a trial store: a command that only reads one (or builds on its
    datasets) must not answer a mistyped ``--home`` with a new, empty store."""
    if not home.catalog.exists():
        raise ConfigError("home", f" = {home.root}: no trial store here (no "
                          f"{home.catalog.relative_to(home.root)}; `cutlab ingest` makes one)")
    return home


def trial_log(home: Home, ref: Path) -> Path:
    """``ref`` itself when it is a file, else the stored log of the trial whose id (or a prefix of
    exactly one id, resolve_prefix) it is, in ``home``'s store.

    Raises:
        InputError: no such file, and not a stored trial's id (or no store there).
    """
    if ref.is_file() or not re.fullmatch(r"[0-9a-f]{1,64}", str(ref)):
        if not ref.is_file():
            raise InputError(f"{ref}: no such file (nor a stored trial's id)")
        return ref
    with TrialStore(require_store(home), read_only=True) as store:
        return store.path_of(store.resolve(str(ref)).id)


@dataclass(frozen=True)
class StoredTrial:
    """Outcome of putting one trial into the store."""

    trial_id: str
    added: bool  # False: the same content was already stored (idempotent)
    row: TrialRow
    same_messages: bool = False  # not added: the same recording was stored from another container


def row_for(log: TrialLog, trial_id: str, nbytes: int, fmt: str, source_sha256: str,
            source_name: str) -> TrialRow:
    """The catalog row of a stored trial, from its metadata and signals."""
    meta = log.metadata
    controller = meta.get("controller") or {}
    return TrialRow(
        id=trial_id,
        object=str(meta.get("object", "unknown")),
        source=str(meta.get("source", "unknown")),
        controller=str(controller.get("name", "unknown")),
        duration_s=float(log.duration_s),
        samples=int(log.samples),
        rates={role: round(s.rate_hz, 3) for role, s in sorted(log.series.items())},
        format=fmt,
        source_sha256=source_sha256,
        source_name=source_name,
        provenance=dict(meta.get("provenance") or {}),
        params=dict(controller.get("params") or {}),
        bytes=int(nbytes),
        ingested_at=utc_now(),
    )


#: The catalog's lock file, beside it in ``datasets/``.
CATALOG_LOCK = ".catalog.lock"


def catalog_lock(home: Home, *, exclusive: bool) -> contextlib.AbstractContextManager[None]:
    """The catalog's advisory lock: shared by every process that writes trials, labels or versions
    (SQLite serialises their transactions), exclusive for ``trials rebuild-catalog``, which moves
    the catalog aside (issue 32: a rebuild during an ingest lost the ingest's rows)."""
    home.datasets.mkdir(parents=True, exist_ok=True)
    if exclusive:
        return one_writer(home.datasets, "the trial catalog", lock_name=CATALOG_LOCK,
                          busy="the trial catalog is in use by another cutlab process (an ingest, a "
                               "relabel, a dataset create): rebuild it when that has finished")
    return one_writer(home.datasets, "the trial catalog", shared=True, lock_name=CATALOG_LOCK,
                      busy="the trial catalog is being rebuilt by pid {holder} now; run this command "
                           "again when the rebuild has finished")


class TrialStore:
    """The store under a home folder: files plus catalog."""

    def __init__(self, home: Home, *, read_only: bool = False, locked: bool = True):
        """Open the store under ``home``: make its scratch folder, open the catalog and delete the
        temporaries of killed processes. ``read_only=True`` does neither folder nor cleaning and
        opens the catalog read-only (for commands that only look, which then work on a home the
        user cannot write; ``cutlab doctor`` reports leftover temporaries instead).

        A writable store holds the catalog's lock shared (:func:`catalog_lock`), so that a
        rebuild of the catalog never moves it from under an ingest; ``locked=False`` for the
        rebuild itself, which holds it exclusively.

        Raises:
            InputError: the catalog is being rebuilt by another process.
        """
        self.home = home
        self._lock = contextlib.ExitStack()
        if not read_only:
            home.tmp.mkdir(parents=True, exist_ok=True)
            if locked:
                self._lock.enter_context(catalog_lock(home, exclusive=False))
        try:
            self.catalog = Catalog(home.catalog, read_only=read_only)
        except BaseException:
            self._lock.close()
            raise
        if not read_only:
            self._clean_scratch()

    def close(self) -> None:
        self.catalog.close()
        self._lock.close()

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _clean_scratch(self) -> None:
        """Remove temporaries left by killed cutlab processes (their pid is in the name)."""
        for p in self.home.tmp.glob("*.part"):
            try:
                pid = int(p.name.split("-", 2)[1])
            except (IndexError, ValueError):
                continue
            if not pid_alive(pid):
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()

    @contextlib.contextmanager
    def scratch(self, stem: str) -> Iterator[Path]:
        """A temporary path on the store's filesystem, removed afterwards unless moved away."""
        tmp = self.home.tmp / f"tmp-{os.getpid()}-{stem}.part"
        try:
            yield tmp
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()

    def _place(self, tmp: Path, trial_id: str) -> Path:
        """Move a complete, fsynced temporary file to its content address."""
        final = self.home.trial_path(trial_id)
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists() and sha256_file(final) == trial_id:
            return final  # the same bytes are already there (another process, an earlier run)
        rename_into_place(tmp, final)
        return final

    def put_canonical(self, src: Path, log: TrialLog, source_name: str) -> StoredTrial:
        """Store a canonical cutlab MCAP file byte for byte (validated by the caller)."""
        # Streamed (a long log is never whole in memory); a copy is hashed again as stored, so that
        # a file changed while it was read is not stored under the wrong id.
        trial_id, size = sha256_file(src), src.stat().st_size
        final = self.home.trial_path(trial_id)
        if not (final.exists() and sha256_file(final) == trial_id):
            with self.scratch("copy") as tmp:
                shutil.copyfile(src, tmp)
                with open(tmp, "rb+") as f:
                    os.fsync(f.fileno())
                if sha256_file(tmp) != trial_id:
                    raise InputError(f"{src}: the file changed while it was being ingested")
                self._place(tmp, trial_id)
        row = row_for(log, trial_id, size, "cutlab", trial_id, source_name)
        return StoredTrial(trial_id, self.catalog.add_trial(row), row)

    def put_log(self, log: TrialLog, fmt: str, source_sha256: str, source_name: str) -> StoredTrial:
        """Write a converted log in canonical form and store it.

        An input converted before (same source hash and format) is a duplicate even if the
        conversion's bytes would differ today (say, another zstd version compressing the
        attached originals): one input, one trial. So is a recording whose messages were stored
        before from another container (``provenance.messages_sha256``, cutlab.ingest.identity).
        """
        from cutlab.logs.trial_mcap import write_log

        if source_sha256:
            known = self.catalog.by_source(source_sha256, fmt)
            if known is not None and self.home.trial_path(known.id).exists():
                return StoredTrial(known.id, False, known)
        messages = log.info.provenance.get("messages_sha256")
        if isinstance(messages, str):  # the same recording in another container is one trial
            known = self.catalog.by_messages(messages)
            if known is not None and self.home.trial_path(known.id).exists():
                return StoredTrial(known.id, False, known, same_messages=True)

        with self.scratch("log") as tmp:
            trial_id = write_log(tmp, log)
            path = self._place(tmp, trial_id)
        row = row_for(log, trial_id, path.stat().st_size, fmt, source_sha256, source_name)
        return StoredTrial(trial_id, self.catalog.add_trial(row), row)

    # -- queries -------------------------------------------------------------------------------

    def resolve(self, ref: str) -> TrialRow:
        """A trial by id or by a prefix of exactly one id (resolve_prefix: hex digits, any number)."""
        from cutlab.paths import resolve_prefix

        ref = ref.strip().lower()
        if not ref or any(c not in "0123456789abcdef" for c in ref):
            raise InputError(f"trial {ref!r}: give a trial's id or a prefix of it (hex digits)")
        rows = {r.id: r for r in self.catalog.find_trials(ref)}
        if not rows:
            raise InputError(f"trial {ref!r}: no such trial in {self.home.catalog}")
        return rows[resolve_prefix("trial", ref, list(rows), f"in {self.home.catalog}")]

    def path_of(self, trial_id: str) -> Path:
        return self.home.trial_path(trial_id)

    def verify(self) -> dict[str, Any]:
        """Re-hash every catalogued trial; report mismatches, missing files and stray files."""
        rows = self.catalog.trials()
        ok, mismatched, missing = 0, [], []
        for row in rows:
            path = self.home.trial_path(row.id)
            if not path.exists():
                missing.append(row.id)
            elif sha256_file(path) != row.id:
                mismatched.append(row.id)
            else:
                ok += 1
        known = {r.id for r in rows}
        stray = sorted(p.stem for p in self.home.trials.glob("*/*.mcap")
                       if is_trial_id(p.stem) and p.stem not in known)
        unreferenced_refs = sorted(self.catalog.referenced_trials() - known)
        return {"trials": len(rows), "ok": ok, "mismatched": mismatched, "missing": missing,
                "uncatalogued_files": stray, "versions_with_unknown_trials": unreferenced_refs,
                "healthy": not (mismatched or missing or unreferenced_refs)}


@dataclass(frozen=True)
class TrialView:
    """``trials show``: a stored trial's catalog row, where its log lies, and the log itself."""

    row: TrialRow
    path: Path
    log: TrialLog


def show_trial(home: Home, ref: str) -> TrialView:
    """The stored trial whose id (or unique prefix) is ``ref``, its log read."""
    from cutlab.logs.trial_mcap import read_log

    with TrialStore(require_store(home), read_only=True) as store:
        row = store.resolve(ref)
        path = store.path_of(row.id)
        return TrialView(row, path, read_log(path))
