"""Preprocessings stored under a dataset version: find one, describe one (``cutlab blocks show``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cutlab.errors import InputError
from cutlab.paths import Home
from cutlab.preprocess.manifest import Manifest, Stats, find_preprocessing, split_order, verify_preprocessing
from cutlab.store.datasets import resolve_version
from cutlab.store.trials import TrialStore, require_store


def find_blocks(home: Home, ref: str, pre: str | None = None) -> Path:
    """The preprocessing folder of a dataset version ``ref`` (``NAME`` or ``NAME@vK``): its only one,
    or the one whose config hash starts with ``pre``."""
    with TrialStore(require_store(home), read_only=True) as store:
        name, version = resolve_version(store, ref)
    return find_preprocessing(home, name, version, pre)


@dataclass(frozen=True)
class BlocksView:
    """A preprocessing: its folder, manifest and channel statistics, and blocks per split and
    object (splits in their order, objects sorted)."""

    folder: Path
    manifest: Manifest
    stats: Stats
    blocks: dict[str, dict[str, int]]
    #: what does not match the manifest's hashes (an edited stats.json, a damaged shard): shown,
    #: not refused, since looking is how a user finds it; training refuses such a folder
    problems: tuple[str, ...] = ()


def describe_blocks(home: Home, ref: str, pre: str | None = None) -> BlocksView:
    """What ``blocks show`` prints of the preprocessing :func:`find_blocks` finds."""
    folder = find_blocks(home, ref, pre)
    manifest = Manifest.load(folder)
    table: dict[str, dict[str, int]] = {}
    for info in manifest.trials.values():
        row = table.setdefault(info.split, {})
        row[info.object] = row.get(info.object, 0) + info.blocks
    table = {s: dict(sorted(table[s].items())) for s in sorted(table, key=split_order)}
    try:
        verify_preprocessing(folder, cached=False)
        problems: tuple[str, ...] = ()
    except InputError as exc:
        problems = (str(exc),)
    return BlocksView(folder, manifest, Stats.load(folder), table, problems)
