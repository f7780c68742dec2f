"""The SQLite catalog: trials, dataset versions and their members.

One embedded database (``datasets/catalog.sqlite``) in WAL mode with a generous busy timeout, so
several cutlab processes can ingest at once. Every write is one transaction; a trial's row is only
inserted after its file is in place, so a row never points at a missing file.

Schema versions: 1 as written by cutlab 0.1; 2 adds ``dataset_trials.object``, the object class
each member had when its version was made, so that relabelling a trial
(``cutlab trials relabel``) never changes an existing version. Opening a version 1 catalog for
writing migrates it (its members get the labels of today, which no command could change before).
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cutlab.errors import CutlabError

SCHEMA_VERSION = 2

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trials (
    id TEXT PRIMARY KEY,            -- sha256 of the stored canonical MCAP file
    object TEXT NOT NULL,
    source TEXT NOT NULL,           -- sim | real
    controller TEXT NOT NULL,
    duration_s REAL NOT NULL,
    samples INTEGER NOT NULL,       -- wrench samples
    rates TEXT NOT NULL,            -- JSON: role -> mean rate (Hz)
    format TEXT NOT NULL,           -- cutlab | ros2-mcap | rosbag2 | rostopic-csv
    source_sha256 TEXT NOT NULL,    -- hash of what the user gave us
    source_name TEXT NOT NULL,      -- its base name (never an absolute path)
    provenance TEXT NOT NULL,       -- JSON
    params TEXT NOT NULL,           -- JSON: controller parameters
    bytes INTEGER NOT NULL,
    ingested_at TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS trials_object ON trials (object);
CREATE INDEX IF NOT EXISTS trials_source_sha ON trials (source_sha256);
CREATE TABLE IF NOT EXISTS dataset_versions (
    name TEXT NOT NULL,
    version INTEGER NOT NULL,
    created_at TEXT NOT NULL,
    filters TEXT NOT NULL,          -- JSON of the selection that made it
    n_trials INTEGER NOT NULL,
    PRIMARY KEY (name, version)
);
CREATE TABLE IF NOT EXISTS dataset_trials (
    name TEXT NOT NULL,
    version INTEGER NOT NULL,
    trial_id TEXT NOT NULL REFERENCES trials (id),
    object TEXT,                    -- the trial's object class when the version was made (v2)
    PRIMARY KEY (name, version, trial_id)
);
"""


@dataclass(frozen=True)
class TrialRow:
    """One catalog row (see the table's comments for units)."""

    id: str
    object: str
    source: str
    controller: str
    duration_s: float
    samples: int
    rates: dict[str, float]
    format: str
    source_sha256: str
    source_name: str
    provenance: dict[str, Any]
    params: dict[str, Any]
    bytes: int
    ingested_at: str

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


_COLUMNS = ("id", "object", "source", "controller", "duration_s", "samples", "rates", "format",
            "source_sha256", "source_name", "provenance", "params", "bytes", "ingested_at")
_JSON_COLUMNS = ("rates", "provenance", "params")


@dataclass(frozen=True)
class VersionRow:
    """One dataset version in the catalog."""

    name: str
    version: int
    ref: str  # NAME@vK
    created_at: str
    filters: dict[str, Any]  # the selection it was made with (Selection.to_dict)
    n_trials: int


def _row(values: tuple) -> TrialRow:
    d = dict(zip(_COLUMNS, values, strict=True))
    for k in _JSON_COLUMNS:
        d[k] = json.loads(d[k])
    return TrialRow(**d)


#: How long opening a new catalog retries switching it to WAL while another process does the same.
WAL_RETRY_S = 60.0


def _set_wal(db: sqlite3.Connection) -> None:
    """``PRAGMA journal_mode = WAL``. Switching the journal mode takes an exclusive lock for which
    SQLite does not always wait (its busy handler is skipped to avoid a deadlock): processes
    opening a new catalog at once (three ingests into an empty home) then get "database is locked"
    at once. Retried with a short back-off instead."""
    import time

    deadline = time.monotonic() + WAL_RETRY_S
    while True:
        try:
            db.execute("PRAGMA journal_mode = WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class Catalog:
    """Connection to the catalog; use as a context manager or call :meth:`close`."""

    def __init__(self, path: Path, *, read_only: bool = False):
        """Open (and, unless ``read_only``, create or migrate) the catalog at ``path``.

        ``read_only`` opens it with SQLite's ``mode=ro``, for commands that only look: they work
        on a home the user cannot write (a shared or archived store). When even that fails
        because SQLite cannot create the WAL index beside a read-only catalog, the file is opened
        ``immutable`` (no other process can be writing to a store in a read-only folder).
        """
        self.path = path
        if read_only:
            self.db = self._open_read_only(path)
            return
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(str(path), timeout=60.0, isolation_level=None)
            self.db.execute("PRAGMA busy_timeout = 60000")
            _set_wal(self.db)
            self.db.execute("PRAGMA synchronous = FULL")  # a committed row survives a power cut
            self.db.execute("PRAGMA foreign_keys = ON")
            with self.transaction():
                for stmt in filter(str.strip, _SCHEMA.split(";")):
                    self.db.execute(stmt)
                self.db.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                                (str(SCHEMA_VERSION),))
                self._migrate()
        except sqlite3.DatabaseError as exc:  # not a database, corrupt, read-only, locked
            if not os.access(path.parent, os.W_OK):
                raise CutlabError(f"{path}: the store is read-only here (SQLite writes its journal beside "
                                  "the catalog); commands that only read it work, this one writes") from None
            raise CutlabError(f"{path}: cannot use the trial catalog ({exc}); the stored trials are "
                              "untouched; `cutlab doctor` checks the home") from None
        except OSError as exc:
            raise CutlabError(f"{path.parent}: cannot create the store's folder ({exc.strerror})") from None

    def _migrate(self) -> None:
        """Version 1 -> 2 (inside the opening transaction): members' labels of today."""
        if not self._has_member_objects():
            self.db.execute("ALTER TABLE dataset_trials ADD COLUMN object TEXT")
            self.db.execute("UPDATE dataset_trials SET object = "
                            "(SELECT object FROM trials WHERE trials.id = dataset_trials.trial_id)")
        self.db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version' "
                        "AND CAST(value AS INTEGER) < ?", (str(SCHEMA_VERSION), SCHEMA_VERSION))

    def _has_member_objects(self) -> bool:
        return any(r[1] == "object" for r in self.db.execute("PRAGMA table_info(dataset_trials)"))

    @staticmethod
    def _open_read_only(path: Path) -> sqlite3.Connection:
        if not path.is_file():
            raise CutlabError(f"{path}: no trial catalog here")
        uri = path.resolve().as_uri()
        problem: Exception | None = None
        for query in ("?mode=ro", "?mode=ro&immutable=1"):
            try:
                db = sqlite3.connect(uri + query, uri=True, timeout=60.0, isolation_level=None)
                db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
                return db
            except sqlite3.DatabaseError as exc:  # not a database, corrupt, no WAL index possible
                problem = exc
        raise CutlabError(f"{path}: cannot use the trial catalog ({problem}); the stored trials are "
                          "untouched; `cutlab doctor` checks the home") from None

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Catalog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """``BEGIN IMMEDIATE`` ... ``COMMIT`` (rollback on error): one writer at a time."""
        self.db.execute("BEGIN IMMEDIATE")
        try:
            yield self.db
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")

    # -- trials ---------------------------------------------------------------------------------

    def add_trial(self, row: TrialRow) -> bool:
        """Insert a trial; False if a trial with this id is already there (idempotent)."""
        values = [json.dumps(getattr(row, c), sort_keys=True) if c in _JSON_COLUMNS
                  else getattr(row, c) for c in _COLUMNS]
        with self.transaction() as db:
            cur = db.execute(f"INSERT OR IGNORE INTO trials ({', '.join(_COLUMNS)}) "
                             f"VALUES ({', '.join('?' * len(_COLUMNS))})", values)
            return cur.rowcount == 1

    def trial(self, trial_id: str) -> TrialRow | None:
        cur = self.db.execute(f"SELECT {', '.join(_COLUMNS)} FROM trials WHERE id = ?", (trial_id,))
        r = cur.fetchone()
        return _row(r) if r else None

    def by_source(self, source_sha256: str, fmt: str) -> TrialRow | None:
        """The trial converted from this exact input (same source hash and format), if any."""
        cur = self.db.execute(f"SELECT {', '.join(_COLUMNS)} FROM trials WHERE source_sha256 = ? "
                              "AND format = ? ORDER BY id LIMIT 1", (source_sha256, fmt))
        r = cur.fetchone()
        return _row(r) if r else None

    def by_messages(self, messages_sha256: str) -> TrialRow | None:
        """A trial whose recording held these messages (``provenance.messages_sha256``), if any:
        the same recording from another container (cutlab.ingest.identity)."""
        cur = self.db.execute(f"SELECT {', '.join(_COLUMNS)} FROM trials WHERE "
                              "json_extract(provenance, '$.messages_sha256') = ? ORDER BY id LIMIT 1",
                              (messages_sha256,))
        r = cur.fetchone()
        return _row(r) if r else None

    def find_trials(self, prefix: str) -> list[TrialRow]:
        """Trials whose id starts with ``prefix`` (hex)."""
        cur = self.db.execute(f"SELECT {', '.join(_COLUMNS)} FROM trials WHERE id LIKE ? ORDER BY id",
                              (prefix.lower() + "%",))
        return [_row(r) for r in cur.fetchall()]

    def trials(self, objects: list[str] | None = None, source: str | None = None,
               controller: str | None = None) -> list[TrialRow]:
        """Trials matching every given filter, ordered by object then id."""
        where, args = [], []
        if objects:
            where.append(f"object IN ({', '.join('?' * len(objects))})")
            args.extend(objects)
        if source:
            where.append("source = ?")
            args.append(source)
        if controller:
            where.append("controller = ?")
            args.append(controller)
        sql = f"SELECT {', '.join(_COLUMNS)} FROM trials"
        if where:
            sql += " WHERE " + " AND ".join(where)
        return [_row(r) for r in self.db.execute(sql + " ORDER BY object, id", args).fetchall()]

    # -- dataset versions -------------------------------------------------------------------------

    def latest_version(self, name: str) -> int:
        cur = self.db.execute("SELECT MAX(version) FROM dataset_versions WHERE name = ?", (name,))
        v = cur.fetchone()[0]
        return int(v) if v is not None else 0

    def add_version(self, db: sqlite3.Connection, name: str, version: int, created_at: str,
                    filters: dict[str, Any], objects: dict[str, str]) -> None:
        """Record a version inside the caller's transaction (``db`` from :meth:`transaction`):
        ``objects`` maps each member trial to its object class (kept with the version)."""
        db.execute("INSERT INTO dataset_versions VALUES (?, ?, ?, ?, ?)",
                   (name, version, created_at, json.dumps(filters, sort_keys=True), len(objects)))
        db.executemany("INSERT INTO dataset_trials (name, version, trial_id, object) VALUES (?, ?, ?, ?)",
                       [(name, version, t, o) for t, o in sorted(objects.items())])

    def versions(self, name: str | None = None) -> list[VersionRow]:
        sql = "SELECT name, version, created_at, filters, n_trials FROM dataset_versions"
        args: tuple = ()
        if name:
            sql += " WHERE name = ?"
            args = (name,)
        rows = self.db.execute(sql + " ORDER BY name, version", args).fetchall()
        return [VersionRow(n, v, f"{n}@v{v}", c, json.loads(f), k) for n, v, c, f, k in rows]

    def version_trials(self, name: str, version: int) -> list[str]:
        rows = self.db.execute("SELECT trial_id FROM dataset_trials WHERE name = ? AND version = ? "
                               "ORDER BY trial_id", (name, version)).fetchall()
        return [r[0] for r in rows]

    def version_objects(self, name: str, version: int) -> dict[str, str]:
        """Each member trial's object class as the version was made (a catalog of schema 1, or a
        row an older cutlab wrote, falls back on the trial's label)."""
        own = "dt.object" if self._has_member_objects() else "NULL"
        rows = self.db.execute(
            f"SELECT dt.trial_id, COALESCE({own}, t.object, 'unknown') FROM dataset_trials dt "
            "LEFT JOIN trials t ON t.id = dt.trial_id WHERE dt.name = ? AND dt.version = ? "
            "ORDER BY dt.trial_id", (name, version)).fetchall()
        return dict(rows)

    def relabel(self, trial_id: str, object_name: str) -> None:
        """Set a trial's object class (dataset versions keep the label they were made with)."""
        with self.transaction() as db:
            db.execute("UPDATE trials SET object = ? WHERE id = ?", (object_name, trial_id))

    def referenced_trials(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT DISTINCT trial_id FROM dataset_trials")}
