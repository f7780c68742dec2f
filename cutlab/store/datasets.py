"""Dataset versions: immutable, named sets of trial ids (``NAME@vK``).

A version is written once: ``datasets/<name>/v<k>/version.json`` (atomic) and its catalog rows, in
one catalog transaction that also picks ``K`` (so two concurrent creates get different numbers).
Removing trials is only ever a new version (``--from NAME@vK --exclude IDS``); nothing deletes a
stored trial.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from cutlab import __version__
from cutlab.atomic import write_json_atomic
from cutlab.config import ConfigError
from cutlab.errors import InputError
from cutlab.paths import DatasetRef, check_name, parse_ref
from cutlab.store.trials import TrialStore
from cutlab.timestamps import utc_now

FORMAT_VERSION = 1
#: The label of a trial whose object nobody named.
UNKNOWN = "unknown"


@dataclass(frozen=True)
class Selection:
    """Which trials a new version takes: the filters combine with AND; ``add`` joins trials to what
    they select (a version derived from another, plus new trials)."""

    objects: tuple[str, ...] = ()
    source: str | None = None
    trial_refs: tuple[str, ...] = ()  # ids or unique prefixes
    base: str | None = None  # start from this version's trials
    exclude: tuple[str, ...] = ()  # ids or prefixes to leave out
    add: tuple[str, ...] = ()  # ids or prefixes to add to the selection
    #: Trials labelled ``unknown`` are left out of a selection by filters unless asked for (here,
    #: or by ``objects`` naming ``unknown``): an unlabelled trial must not slip into a version.
    include_unknown: bool = False

    def to_dict(self) -> dict[str, Any]:
        out = {"objects": list(self.objects), "source": self.source,
               "trials": list(self.trial_refs), "from": self.base, "exclude": list(self.exclude),
               "add": list(self.add)}
        if self.include_unknown:  # only when set: the selections of older versions read the same
            out["include_unknown"] = True
        return out


def resolve_version(store: TrialStore, ref: DatasetRef | str) -> tuple[str, int]:
    """(name, version) of an existing version; ``NAME`` alone means the latest."""
    if isinstance(ref, str):
        ref = parse_ref(ref)
    latest = store.catalog.latest_version(ref.name)
    if latest == 0:  # a prefix of exactly one dataset's name names it too (cutlab.paths.resolve_prefix)
        names = sorted({v.name for v in store.catalog.versions()})
        matches = [n for n in names if n.startswith(ref.name)]
        if not matches:
            raise InputError(f"dataset {ref.name!r} does not exist (create it with "
                             f"`cutlab dataset create {ref.name}`)")
        from cutlab.paths import resolve_prefix

        ref = dataclasses.replace(ref, name=resolve_prefix("dataset", ref.name, names, "in the store"))
        latest = store.catalog.latest_version(ref.name)
    version = ref.version or latest
    if version > latest or not store.catalog.version_trials(ref.name, version):
        raise InputError(f"dataset {ref.name}@v{version} does not exist (latest: {ref.name}@v{latest})")
    return ref.name, version


def _select(store: TrialStore, sel: Selection) -> list[str]:
    if sel.source not in (None, "sim", "real"):
        raise ConfigError("dataset.source", f" = {sel.source!r}: expected sim or real")
    if sel.base:
        name, version = resolve_version(store, sel.base)
        pool = set(store.catalog.version_trials(name, version))
    else:
        pool = {r.id for r in store.catalog.trials()}
    if sel.trial_refs:
        pool &= {store.resolve(t).id for t in sel.trial_refs}
    if sel.objects or sel.source:
        pool &= {r.id for r in store.catalog.trials(list(sel.objects) or None, sel.source)}
    if not (sel.base or sel.trial_refs or sel.include_unknown or UNKNOWN in sel.objects):
        pool -= {r.id for r in store.catalog.trials([UNKNOWN])}
    pool -= {store.resolve(t).id for t in sel.exclude}
    pool |= {store.resolve(t).id for t in sel.add}
    return sorted(pool)


@dataclass(frozen=True)
class VersionInfo:
    """A dataset version: its catalog row, trials, counts per object and source, folder."""

    name: str
    version: int
    ref: str
    created_at: str
    filters: dict[str, Any]
    n_trials: int
    trial_ids: list[str]
    objects: dict[str, int]
    sources: dict[str, int]
    samples: int
    duration_s: float
    folder: str
    created: bool = True  # False: the latest version already held this selection (create_version)


def create_version(store: TrialStore, name: str, selection: Selection, force: bool = False) -> VersionInfo:
    """Make ``NAME@v(K+1)`` from the trials the selection matches; returns its description. Where
    the latest version already holds exactly these trials with these labels, it is returned
    (``created`` False) and nothing is made, unless ``force``: a version is a choice of data, and
    the same choice twice is one version."""
    check_name(name)
    trial_ids = _select(store, selection)
    if not trial_ids:
        raise InputError(f"dataset {name}: no trials match {json.dumps(selection.to_dict())}")
    objects = {t: store.catalog.trial(t).object for t in trial_ids}
    latest = store.catalog.latest_version(name)
    if (not force and latest and sorted(store.catalog.version_trials(name, latest)) == sorted(trial_ids)
            and store.catalog.version_objects(name, latest) == objects):
        return dataclasses.replace(describe_version(store, f"{name}@v{latest}"), created=False)
    with store.catalog.transaction() as db:
        version = store.catalog.latest_version(name) + 1
        created = utc_now()
        doc = {"format": FORMAT_VERSION, "name": name, "version": version, "ref": f"{name}@v{version}",
               "created_at": created, "cutlab_version": __version__, "filters": selection.to_dict(),
               "trial_ids": trial_ids, "objects": objects}
        # A folder left by a create that was killed before its commit is not a version: overwrite.
        write_json_atomic(store.home.version_dir(name, version) / "version.json", doc)
        store.catalog.add_version(db, name, version, created, selection.to_dict(), objects)
    return describe_version(store, f"{name}@v{version}")


def describe_version(store: TrialStore, ref: str) -> VersionInfo:
    """A version's trials, per object and source, and where its folder is."""
    name, version = resolve_version(store, ref)
    ids = store.catalog.version_trials(name, version)
    rows = [store.catalog.trial(t) for t in ids]
    per_object: dict[str, int] = {}
    per_source: dict[str, int] = {}
    for obj in store.catalog.version_objects(name, version).values():  # as the version was made
        per_object[obj] = per_object.get(obj, 0) + 1
    for r in rows:
        per_source[r.source] = per_source.get(r.source, 0) + 1
    meta = next(v for v in store.catalog.versions(name) if v.version == version)
    return VersionInfo(**meta.__dict__, trial_ids=ids, objects=dict(sorted(per_object.items())),
                       sources=per_source, samples=sum(r.samples for r in rows),
                       duration_s=round(sum(r.duration_s for r in rows), 3),
                       folder=str(store.home.version_dir(name, version)))
