"""Correcting a stored trial's object class (``cutlab trials relabel``) without changing any
dataset version.

A trial's label is the catalog row's ``object``, which new dataset versions select by. Each
version keeps the label every member had when it was made (``dataset_trials.object``, and
``objects`` in its version.json), so a relabel changes what later versions select and how they are
split, never an existing version. The stored file is content-addressed and stays as it is: its own
metadata keeps the label it was ingested with.

Every relabel is also appended to ``datasets/labels.jsonl`` (written and fsynced before the
catalog is changed), so that a catalog rebuilt from the stored files
(:mod:`cutlab.store.rebuild`) has the corrected labels too.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cutlab.errors import InputError
from cutlab.paths import check_object_name
from cutlab.store.trials import TrialStore
from cutlab.timestamps import utc_now


@dataclass(frozen=True)
class Relabel:
    """What a relabel did.

    Attributes:
        trial_id: the trial.
        previous, object: its label before and after.
        changed: False when it already had this label (nothing was written).
        versions_keeping: dataset versions holding the trial, which keep ``previous``.
    """

    trial_id: str
    previous: str
    object: str
    changed: bool
    versions_keeping: list[str]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def torn_tail(path: Path) -> bytes:
    """The bytes after the last newline of ``path``: a line whose write was cut short (a kill, a
    full disk, a file-size limit), empty when the file ends whole or does not exist."""
    if not path.is_file():
        return b""
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        tail = b""
        while size > 0 and b"\n" not in tail:  # read back from the end until a newline
            step = min(4096, size)
            size -= step
            f.seek(size)
            tail = f.read(step) + tail
    return tail.rsplit(b"\n", 1)[-1] if b"\n" in tail else tail


def _set_aside_torn_tail(path: Path) -> None:
    """Cut a torn last line off before appending (its relabel never reached the catalog, which is
    changed only after the line is fsynced), keeping its bytes in ``labels.jsonl.torn``: appended
    to, the torn line would swallow the next record (issue 32)."""
    tail = torn_tail(path)
    if not tail:
        return
    with open(path.with_name(path.name + ".torn"), "ab") as kept:
        kept.write(tail + b"\n")
        kept.flush()
        os.fsync(kept.fileno())
    with open(path, "r+b") as f:
        f.truncate(path.stat().st_size - len(tail))
        f.flush()
        os.fsync(f.fileno())


def _append_line(path: Path, doc: dict[str, Any]) -> None:
    """Append one JSON line, flushed and fsynced (an append-only log: a line is whole or absent; a
    torn last line is set aside first, and skipped by :func:`read_labels`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _set_aside_torn_tail(path)
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(doc, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def relabel(store: TrialStore, ref: str, object_name: str) -> Relabel:
    """Give the trial ``ref`` (id or prefix) the object class ``object_name``."""
    check_object_name(object_name)
    row = store.resolve(ref)
    versions = [v.ref for v in store.catalog.versions()
                if row.id in store.catalog.version_objects(v.name, v.version)]
    if row.object == object_name:
        return Relabel(row.id, row.object, object_name, False, versions)
    _append_line(store.home.labels, {"trial_id": row.id, "object": object_name,
                                     "previous": row.object, "at": utc_now()})
    store.catalog.relabel(row.id, object_name)
    return Relabel(row.id, row.object, object_name, True, versions)


@dataclass(frozen=True)
class LabelRecord:
    """One line of labels.jsonl."""

    trial_id: str
    object: str
    previous: str
    at: str  # UTC, ISO 8601 to the second


def read_labels(path: Path) -> list[LabelRecord]:
    """The relabels of a labels.jsonl in the order they were made (empty when there is none).

    Raises:
        InputError: a line (other than a torn last one) is not a relabel record.
    """
    if not path.is_file():
        return []
    out: list[LabelRecord] = []
    lines = path.read_text(encoding="utf-8").split("\n")
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
            record = LabelRecord(doc["trial_id"], check_object_name(doc["object"]),
                                 check_object_name(doc["previous"]), doc["at"])
            if not isinstance(record.trial_id, str) or not isinstance(record.at, str):
                raise TypeError("trial_id and at must be strings")
        except (ValueError, KeyError, TypeError, InputError) as exc:
            if i == len(lines):  # the last line, cut off by a kill: it was never applied
                break
            raise InputError(f"{path}: line {i} is not a relabel record ({exc})") from None
        out.append(record)
    return out


def label_at(records: list[LabelRecord], trial_id: str, when: str, today: str) -> str:
    """A trial's label at time ``when`` (ISO UTC): the ``previous`` of its first relabel after
    ``when``, or ``today``'s when it was not relabelled since. Only versions made before labels
    were kept with them (no ``objects`` in their version.json) need this."""
    for r in records:
        if r.trial_id == trial_id and r.at > when:
            return r.previous
    return today
