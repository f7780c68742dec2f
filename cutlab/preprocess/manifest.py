"""The documents of a preprocessing folder ``datasets/NAME/vK/pre-<hash>/``: ``manifest.json`` and
``stats.json``, typed, and where to find a version's preprocessings.

The manifest's ``config`` is what the folder's name hashes (:meth:`BlocksConfig.digest`); the files
are written sorted and without timestamps, so the same version and config give the same bytes.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cutlab.config import ConfigError
from cutlab.documents import Document, plain
from cutlab.errors import InputError

if TYPE_CHECKING:
    from cutlab.paths import Home

FORMAT = 1
CHANNELS = ("pos_x", "pos_y", "pos_z", "force_x", "force_y", "force_z", "input_x", "input_y", "input_z")
#: Split names in display order (a k-fold folder has the one split ``all``).
SPLIT_ORDER = ("train", "val", "test", "all")
PREFIX = "pre-"


def split_order(name: str) -> tuple[int, str]:
    return (SPLIT_ORDER.index(name) if name in SPLIT_ORDER else len(SPLIT_ORDER), name)


@dataclass(frozen=True)
class BlocksConfig:
    """Everything that decides a preprocessing's bytes (hashed into the folder's name).

    Exactly one of ``split`` (fractions by trial), ``split_file_sha256`` (a split file's content) and
    ``folds`` (grouped k-fold) is set.
    """

    dataset: str
    block_size: int  # M, samples per block
    rate_hz: float  # Hz, the uniform grid
    input: str  # measured_force | reference_force
    seed: int
    shard_rows: int
    split: dict[str, float] | None = None
    split_file_sha256: str | None = None
    folds: int | None = None
    format: int = FORMAT

    def to_dict(self) -> dict[str, Any]:
        return plain(self)

    def digest(self) -> str:
        """sha256 of the config (the folder is ``pre-<first 12 hex digits>``). Not
        :func:`cutlab.config.digest`: this JSON layout (default separators) is the one existing
        folders were named with."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class TrialEntry:
    """One trial of a preprocessing: its class, split (fold), lengths and first grid time."""

    object: str
    split: str
    fold: int  # -1 outside k-fold folders
    samples: int
    blocks: int
    t0_ns: int
    source: str


@dataclass(frozen=True)
class Shard:
    file: str
    split: str
    rows: int
    sha256: str


@dataclass(frozen=True)
class Manifest(Document):
    """``manifest.json``: config, splits, trials, shards with their hashes, conventions, versions."""

    FILE = "manifest.json"

    config: BlocksConfig
    config_hash: str
    dataset: str
    splits: dict[str, tuple[str, ...]]
    trials: dict[str, TrialEntry]
    shards: tuple[Shard, ...]
    stats_sha256: str
    columns: dict[str, str]
    conventions: dict[str, str]
    versions: dict[str, str]
    folds: tuple[tuple[str, ...], ...] | None = None
    format: int = FORMAT

    @property
    def block_size(self) -> int:
        return self.config.block_size

    @property
    def k_folds(self) -> int | None:
        return self.config.folds

    def counts(self) -> dict[str, dict[str, int]]:
        """Trials and blocks per split, in display order."""
        per: dict[str, dict[str, int]] = {}
        for info in self.trials.values():
            d = per.setdefault(info.split, {"trials": 0, "blocks": 0})
            d["trials"] += 1
            d["blocks"] += info.blocks
        return dict(sorted(per.items(), key=lambda kv: split_order(kv[0])))

    def training_objects(self) -> set[str]:
        """Classes of the train split (a k-fold folder has none: its trials are split ``all``)."""
        return {t.object for t in self.trials.values() if t.split == "train"}


@dataclass(frozen=True)
class ChannelStats:
    mean: float
    std: float  # the scaler's scale: 1 for a constant channel (scikit-learn's convention)
    count: int
    min: float
    max: float
    quantiles: dict[str, float]
    # The channel's own std where it is not ``std``: 0.0 for a constant channel, which the scaler
    # divides by 1 instead (absent in files written before it was kept).
    measured_std: float | None = None


@dataclass(frozen=True)
class Stats(Document):
    """``stats.json``: per channel the scaler's mean and std and the distribution they came from."""

    FILE = "stats.json"

    fitted_on: str  # train | all (k-fold)
    channels: dict[str, ChannelStats]
    order: tuple[str, ...] = CHANNELS

    def mean(self) -> np.ndarray:
        """(9,) channel means in :data:`CHANNELS` order (m for positions, N for forces and inputs)."""
        return np.array([self.channels[c].mean for c in self.order])

    def std(self) -> np.ndarray:
        """(9,) channel scales in :data:`CHANNELS` order."""
        return np.array([self.channels[c].std for c in self.order])

    def constant(self) -> np.ndarray:
        """(9,) bool: channels that never varied in the data the scaler was fitted on (on the rig X is
        held exactly, so its relative position is 0 in every block; its std is 1 by convention, so a
        prediction on it would be read in metres)."""
        return np.array([self.channels[c].min == self.channels[c].max for c in self.order])

    def check(self, where: str) -> Stats:
        if tuple(self.order) != CHANNELS or set(self.channels) != set(CHANNELS):
            raise InputError(f"{where}: stats must give the 9 channels {', '.join(CHANNELS)}")
        std = self.std()
        if not (np.all(np.isfinite(std)) and np.all(std > 0) and np.all(np.isfinite(self.mean()))):
            raise InputError(f"{where}: stats need finite means and positive, finite stds")
        return self


_VERIFIED: dict[Path, tuple[int, int]] = {}  # folder -> (manifest mtime_ns, size) verified


def verify_preprocessing(folder: Path, cached: bool = True) -> Manifest:
    """The folder's manifest, after checking every shard and stats.json against the hashes it
    records (with ``cached``, once per process and manifest: a folder in use is not re-hashed per
    window); a missing, changed or swapped file is an InputError naming it."""
    manifest = Manifest.load(folder)
    path = Manifest.path_in(folder)
    stat = path.stat()
    key = (stat.st_mtime_ns, stat.st_size)
    if cached and _VERIFIED.get(folder.resolve()) == key:
        return manifest
    fix = "run `cutlab preprocess` on its version again to rebuild it"
    files = [(s.file, s.sha256) for s in manifest.shards] + [(Stats.FILE, manifest.stats_sha256)]
    for name, want in files:
        file = folder / name
        try:
            with open(file, "rb") as f:
                got = hashlib.file_digest(f, "sha256").hexdigest()
        except OSError as exc:
            raise InputError(f"{file}: cannot read a file of this preprocessing ({exc.strerror}); "
                             f"{fix}") from None
        if got != want:
            raise InputError(f"{file}: differs from the hash its manifest records (damaged or "
                             f"replaced); {fix}")
    _VERIFIED[folder.resolve()] = key
    return manifest


def folder_of(version_dir: Path, digest: str) -> Path:
    return version_dir / f"{PREFIX}{digest[:12]}"


def preprocessings(version_dir: Path) -> list[Path]:
    """The finished preprocessing folders of a version (those with a manifest), sorted."""
    return sorted(p for p in version_dir.glob(f"{PREFIX}*") if Manifest.exists_in(p))


def find_preprocessing(home: Home, name: str, version: int, pre: str | None = None) -> Path:
    """The one preprocessing folder of ``name@v<version>`` (``pre``: a config-hash prefix to choose)."""
    ref = f"{name}@v{version}"
    found = preprocessings(home.version_dir(name, version))
    if pre is not None:
        pre = pre.removeprefix(PREFIX)
        found = [p for p in found if p.name[len(PREFIX):].startswith(pre)]
        if len(found) != 1:
            raise ConfigError("preprocessing", f" {pre!r}: {'no' if not found else 'several'} "
                              f"preprocessings of {ref} match")
    if not found:
        raise InputError(f"{ref} has not been preprocessed (run `cutlab preprocess {ref}`)")
    if len(found) > 1:
        raise ConfigError("preprocessing", f" not chosen: {ref} has {len(found)} preprocessings ("
                          f"{', '.join(p.name[len(PREFIX):] for p in found)}): choose one by its hash")
    return found[0]
