"""Rebuilding the catalog from what the store holds (``cutlab trials rebuild-catalog``), losing
nothing: for a catalog that is corrupt, or was lost.

The stored files are the truth: each ``datasets/trials/<aa>/<sha256>.mcap`` whose bytes still hash to
its name gets its row back from its own metadata (format, source hash and name from its
provenance; the run id for a CSV run); corrected labels come back from ``datasets/labels.jsonl``
and dataset versions from their ``version.json`` (members, selection, creation time and the
labels they were made with). The old catalog is moved aside, never deleted. What cannot come back
is said: a damaged file (its trial is left out), a version naming a trial that is not stored (left
out; its version.json stays, so a rebuild after re-ingesting the trial restores it). What only
the ingest knew (the input's file name, the ingest time) is taken from the old catalog where it
can still be read; from a destroyed one, a copied cutlab log's row names the trial id instead.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cutlab.config import ConfigError
from cutlab.errors import CutlabError, InputError
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home, check_name, is_trial_id
from cutlab.progress import Progress, tell
from cutlab.store.catalog import Catalog, TrialRow
from cutlab.store.labels import LabelRecord, label_at, read_labels
from cutlab.store.trials import TrialStore, catalog_lock, row_for, sha256_file
from cutlab.timestamps import utc_now


@dataclass
class RebuildResult:
    """What a rebuild found and restored."""

    catalog: str
    moved_aside: list[str] = field(default_factory=list)
    trials: int = 0
    relabelled: int = 0
    versions: list[str] = field(default_factory=list)
    damaged: list[str] = field(default_factory=list)  # stored files whose bytes changed
    versions_left_out: list[str] = field(default_factory=list)  # "NAME@vK: why"

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _checkpoint(home: Home) -> None:
    """Fold the catalog's write-ahead log into the file itself, so the copy set aside is whole on
    its own (issue 32: the aside catalog lacked rows that sat in its renamed WAL). A catalog too
    damaged to open is set aside as it is."""
    if not home.catalog.is_file():
        return
    with contextlib.suppress(sqlite3.Error), contextlib.closing(sqlite3.connect(home.catalog)) as db:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")


def _move_aside(home: Home) -> list[str]:
    """The catalog and its WAL files renamed to ``*.aside-<time>`` (kept for the user)."""
    _checkpoint(home)
    stamp = utc_now().replace(":", "").replace("-", "")
    moved = []
    for suffix in ("", "-wal", "-shm"):
        path = Path(str(home.catalog) + suffix)
        if path.exists():
            aside = path.with_name(f"{path.name}.aside-{stamp}")
            os.replace(path, aside)
            moved.append(str(aside))
    return moved


def _salvage(home: Home) -> dict[str, TrialRow]:
    """The old catalog's trial rows, where it can still be read (a damaged catalog often can)."""
    if not home.catalog.is_file():
        return {}
    try:
        with Catalog(home.catalog, read_only=True) as old:
            return {r.id: r for r in old.trials()}
    except (CutlabError, sqlite3.Error, ValueError, TypeError):
        return {}


def _row_names(log_meta: dict[str, Any], trial_id: str) -> tuple[str, str, str]:
    """``(format, source_sha256, source_name)`` of a stored trial, from its provenance."""
    prov = log_meta.get("provenance") if isinstance(log_meta.get("provenance"), dict) else {}
    fmt = prov.get("format") if isinstance(prov.get("format"), str) else "cutlab"
    src = prov.get("source_sha256") if isinstance(prov.get("source_sha256"), str) else trial_id
    name = prov.get("source_name") or (log_meta.get("run") if fmt == "rostopic-csv" else None)
    return fmt, src, name if isinstance(name, str) and name else f"{trial_id[:12]}.mcap"


def _version_docs(home: Home) -> list[tuple[Path, dict[str, Any]]]:
    out = []
    for path in sorted(home.datasets.glob("*/v*/version.json")):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(doc, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: not a readable version.json ({exc}); move it aside to rebuild "
                             "without that version") from None
        out.append((path, doc))
    return out


def rebuild_catalog(home: Home, progress: Progress | None = None) -> RebuildResult:
    """Move the catalog aside and rebuild it from the stored files, labels.jsonl and version.json.

    Raises:
        InputError: there is no store under ``home``, or a labels.jsonl line or a version.json
            cannot be read (nothing has been moved then).
    """
    if not home.trials.is_dir():
        raise ConfigError("home", f" = {home.root}: no trial store here (no {home.trials})")
    with catalog_lock(home, exclusive=True):  # no ingest adds a file or a row from here on
        labels = read_labels(home.labels)
        docs = _version_docs(home)
        files = sorted(p for p in home.trials.glob("*/*.mcap")
                       if is_trial_id(p.stem) and p.parent.name == p.stem[:2])
        salvaged = _salvage(home)
        result = RebuildResult(str(home.catalog), moved_aside=_move_aside(home))
        _rebuild(home, files, labels, docs, salvaged, result, progress)
    return result


def _rebuild(home: Home, files: list[Path], labels: list[LabelRecord],
             docs: list[tuple[Path, dict[str, Any]]], salvaged: dict[str, TrialRow],
             result: RebuildResult, progress: Progress | None) -> None:
    """The new catalog from the stored files, the labels and the version documents."""
    with TrialStore(home, locked=False) as store:
        for i, path in enumerate(files):
            trial_id = path.stem
            if sha256_file(path) != trial_id:
                result.damaged.append(str(path))
                continue
            try:
                log = read_log(path)
            except CutlabError:
                result.damaged.append(str(path))
                continue
            fmt, src, name = _row_names(log.metadata, trial_id)
            row = row_for(log, trial_id, path.stat().st_size, fmt, src, name)
            if trial_id in salvaged:  # what only the ingest knew: the input's name, format and time
                old = salvaged[trial_id]
                row = replace(row, format=old.format, source_sha256=old.source_sha256,
                              source_name=old.source_name, ingested_at=old.ingested_at)
            store.catalog.add_trial(row)
            result.trials += 1
            tell(progress, "trials", i + 1, len(files))
        latest = {r.trial_id: r.object for r in labels}
        for trial_id, obj in latest.items():
            row = store.catalog.trial(trial_id)
            if row is not None and row.object != obj:
                store.catalog.relabel(trial_id, obj)
                result.relabelled += 1
        for path, doc in docs:
            _restore_version(store, path, doc, labels, result)


def _restore_version(store: TrialStore, path: Path, doc: dict[str, Any], labels: list[LabelRecord],
                     result: RebuildResult) -> None:
    name, version = path.parent.parent.name, path.parent.name[1:]
    ref = f"{name}@v{version}"
    ids = doc.get("trial_ids")
    try:
        check_name(name)
        version_no = int(version)
        if doc.get("name") != name or doc.get("version") != version_no:
            raise ValueError(f"it names {doc.get('name')}@v{doc.get('version')}")
        if not isinstance(ids, list) or not ids or not all(isinstance(t, str) for t in ids):
            raise ValueError("no trial_ids")
    except (InputError, ValueError) as exc:
        result.versions_left_out.append(f"{ref}: {exc}")
        return
    missing = [t for t in ids if store.catalog.trial(t) is None]
    if missing:
        result.versions_left_out.append(f"{ref}: {len(missing)} of its trials are not stored "
                                        f"({missing[0][:12]}...); ingest them again and rebuild")
        return
    # A version made before labels were kept with it: each label as it was at its creation.
    kept = doc.get("objects") if isinstance(doc.get("objects"), dict) else {}
    created = str(doc.get("created_at") or "")
    objects = {t: str(kept.get(t) or label_at(labels, t, created, store.catalog.trial(t).object))
               for t in ids}
    filters = doc.get("filters") if isinstance(doc.get("filters"), dict) else {}
    with store.catalog.transaction() as db:
        store.catalog.add_version(db, name, version_no, str(doc.get("created_at") or ""), filters, objects)
    result.versions.append(ref)
