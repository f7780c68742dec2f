"""``cutlab preprocess``: a dataset version -> ``datasets/NAME/vK/pre-<config-hash>/`` (atomic).

Everything is validated and computed in memory before anything is written; the folder is written
whole into ``.pre-<hash>.<pid>.part`` beside it and renamed into place, so a killed run leaves no
half folder (the next run removes temporaries of dead processes). The same version and config give
byte-identical shards and manifest (no timestamps, everything sorted); an existing folder is a no-op.

Normalisation: one scikit-learn ``StandardScaler`` per group (3 position, 3 force, 3 input channels,
shared by the M steps of a block) fitted on the train split's stored float32 raw values; with
``folds`` (grouped k-fold) on all trials, since every trial is in some fold's validation set.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cutlab.atomic import pid_alive, rename_into_place
from cutlab.config import ConfigError
from cutlab.errors import InputError
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.preprocess import splits as splits_mod
from cutlab.preprocess.blocking import TrialBlocks, cut_blocks
from cutlab.preprocess.defaults import resolve as resolve_defaults
from cutlab.preprocess.manifest import (
    BlocksConfig,
    Manifest,
    Shard,
    Stats,
    TrialEntry,
    folder_of,
    split_order,
    verify_preprocessing,
)
from cutlab.preprocess.resample import grid_samples, overlap, resample
from cutlab.preprocess.shards import block_table, channel_stats, write_shards
from cutlab.progress import Progress, tell
from cutlab.store.datasets import resolve_version
from cutlab.store.trials import TrialStore
from cutlab.timestamps import id_stamp
from cutlab.versions import library_versions

#: Fractions by trial when a preprocessing names no split, split file or folds.
DEFAULT_SPLIT = {"train": 0.8, "val": 0.1, "test": 0.1}
INPUT_KINDS = ("measured_force", "reference_force")
_RATE_TOL = 1e-6


@dataclass(frozen=True)
class PreprocessConfig:
    """How to cut a dataset version into blocks (``cutlab preprocess``'s options)."""

    block_size: int = 10  # M, samples per block
    rate_hz: float | None = None  # Hz; None: chosen from the data (cutlab.preprocess.defaults)
    split: dict[str, float] | None = None  # fractions by trial (None: DEFAULT_SPLIT, or split_file, folds)
    split_file: Path | None = None
    folds: int | None = None
    seed: int = 0
    # The model's input: the logged reference force (the MPC's action). The paper's measured force
    # makes the MPC push without cutting on the rig (docs/mpc.md, "Which input").
    # None: the reference force when every trial logged one, else the measured force (defaults.py).
    input_kind: str | None = None
    shard_rows: int = 50_000

    @classmethod
    def like(cls, blocks: BlocksConfig) -> PreprocessConfig:
        """The configuration that made ``blocks`` (a manifest's config), for another version: the same
        block size, rate, input, split fractions, seed and shard size. A split file or folds name
        the trials of one version and do not carry over."""
        if blocks.split is None:
            raise InputError(f"{blocks.dataset}: its blocks were not split by fractions (k-fold or a split "
                             "file); only a split by fractions applies to another version")
        return cls(block_size=blocks.block_size, rate_hz=blocks.rate_hz, split=dict(blocks.split),
                   seed=blocks.seed, input_kind=blocks.input, shard_rows=blocks.shard_rows)


@dataclass(frozen=True)
class PreprocessResult:
    """What ``preprocess`` made (``status`` created) or found (``exists``); ``stale``: where a
    folder of the same name but of other trials (a version re-created after its catalog was
    rebuilt) was moved aside before this one was made."""

    dataset: str
    folder: Path
    config_hash: str  # first 12 hex digits
    status: str
    splits: dict[str, dict[str, int]] = field(default_factory=dict)  # split -> trials, blocks
    stale: Path | None = None
    warning: str | None = None  # the trials could not follow the split's fractions
    chosen: dict[str, str] = field(default_factory=dict)  # option -> what was chosen from the data, why


def _set_aside_if_stale(final: Path, ids: list[str]) -> tuple[bool, Path | None]:
    """(reusable, where a folder that cannot be reused went). A folder is named by its config,
    which names the version but not its trials: a version re-created with other trials (after
    the catalog was rebuilt) would find the old blocks; and a damaged folder (a shard or stats.json
    that no longer matches its manifest's hash) would serve wrong blocks. Either is moved aside
    (kept: never deleted) and rebuilt."""
    if not Manifest.exists_in(final):
        return False, None
    kind = "stale"
    try:
        if sorted(verify_preprocessing(final).trials) == ids:
            return True, None
    except InputError:
        kind = "damaged"  # a shard, stats.json or the manifest itself changed: rebuild it
    # Hidden, so that nothing that lists pre-* folders sees it.
    aside = final.with_name(f".{kind}-{final.name}-{id_stamp()}")
    final.rename(aside)
    return False, aside


def clean_stale(version_dir: Path) -> None:
    """Remove ``.pre-*.<pid>.part`` folders of processes that no longer run."""
    for p in version_dir.glob(".pre-*.part"):
        try:
            pid = int(p.name.rsplit(".", 2)[1])
        except (IndexError, ValueError):
            continue
        if pid != os.getpid() and not pid_alive(pid):
            shutil.rmtree(p, ignore_errors=True)


def _check_config(cfg: PreprocessConfig) -> None:
    if not 1 <= cfg.block_size <= 10_000:
        raise ConfigError("preprocess.block_size", f" = {cfg.block_size}: must be from 1 to 10000")
    if cfg.rate_hz is not None and not (np.isfinite(cfg.rate_hz) and 0 < cfg.rate_hz <= 100_000):
        raise ConfigError("preprocess.rate_hz", f" = {cfg.rate_hz}: must be a number of Hz in (0, 100000]")
    if not 0 <= cfg.seed < 2**32:  # numpy's seeds
        raise ConfigError("preprocess.seed", f" = {cfg.seed}: must be from 0 to 2**32 - 1")
    if cfg.input_kind is not None and cfg.input_kind not in INPUT_KINDS:
        raise ConfigError("preprocess.input_kind", f" = {cfg.input_kind!r}: expected one of "
                          f"{', '.join(INPUT_KINDS)}")
    if cfg.shard_rows < 1:
        raise ConfigError("preprocess.shard_rows", f" = {cfg.shard_rows}: must be at least 1")
    given = [x for x in ("split", "split_file", "folds") if getattr(cfg, x) is not None]
    if len(given) > 1:
        raise ConfigError(f"preprocess.{given[0]}", f": excludes preprocess.{given[1]}; give one of "
                          "split, split_file and folds")


def _assignment(cfg: PreprocessConfig, dataset: str, objects: dict[str, str]
                ) -> tuple[BlocksConfig, dict[str, str], dict[str, int]]:
    """(config, trial -> split, trial -> fold)."""
    base = {"dataset": dataset, "block_size": cfg.block_size, "rate_hz": float(cfg.rate_hz),
            "input": cfg.input_kind, "seed": cfg.seed, "shard_rows": cfg.shard_rows}
    if cfg.folds is not None:
        folds = splits_mod.assign_folds(objects, cfg.folds, cfg.seed)
        return BlocksConfig(**base, folds=cfg.folds), dict.fromkeys(folds, "all"), folds
    if cfg.split_file is not None:
        mapping = splits_mod.read_split_file(cfg.split_file, sorted(objects))
        digest = hashlib.sha256(json.dumps(mapping, sort_keys=True).encode()).hexdigest()
        return BlocksConfig(**base, split_file_sha256=digest), mapping, dict.fromkeys(mapping, -1)
    fractions = splits_mod.check_split(cfg.split or DEFAULT_SPLIT)
    mapping = splits_mod.assign_splits(objects, fractions, cfg.seed)
    return BlocksConfig(**base, split=fractions), mapping, dict.fromkeys(mapping, -1)


def _scale(train_state: np.ndarray, train_input: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) of the 9 channels from StandardScalers fitted on the (float32) train values."""
    from sklearn.preprocessing import StandardScaler

    means, stds = [], []
    for vals in (train_state[..., :3], train_state[..., 3:], train_input):
        sc = StandardScaler().fit(vals.reshape(-1, 3).astype(np.float64))
        means.append(sc.mean_)
        stds.append(sc.scale_)
    return np.concatenate(means), np.concatenate(stds)


def preprocess(store: TrialStore, ref: str, cfg: PreprocessConfig,
               progress: Progress | None = None) -> PreprocessResult:
    """Preprocess ``ref`` (``NAME`` or ``NAME@vK``); an existing folder of the same config is reused."""
    _check_config(cfg)
    name, version = resolve_version(store, ref)
    dataset = f"{name}@v{version}"
    ids = sorted(store.catalog.version_trials(name, version))
    rows = {t: store.catalog.trial(t) for t in ids}
    rate_hz, input_kind, chosen = resolve_defaults(cfg.rate_hz, cfg.input_kind, rows)
    cfg = dataclasses.replace(cfg, rate_hz=rate_hz, input_kind=input_kind)
    objects = store.catalog.version_objects(name, version)  # labels as the version was made
    config, split_of, fold_of = _assignment(cfg, dataset, objects)
    warning = (splits_mod.split_warning(split_of, config.split)
               if config.split is not None and cfg.folds is None and cfg.split_file is None else None)
    digest = config.digest()
    vdir = store.home.version_dir(name, version)
    final = folder_of(vdir, digest)
    reusable, stale = _set_aside_if_stale(final, ids)
    if reusable:
        return PreprocessResult(dataset, final, digest[:12], "exists", Manifest.load(final).counts(),
                                warning=warning, chosen=chosen)

    m, rate = cfg.block_size, cfg.rate_hz
    logs, resampled = {}, {}
    for i, t in enumerate(ids):
        logs[t] = read_log(store.path_of(t))
        logs[t].require_pose(f"trial {t}", f"preprocessing (blocks are positions and forces; leave it out "
                             f"of the dataset: `cutlab dataset create ... --exclude {t[:12]}`)")
        tell(progress, "reading trials", i + 1, len(ids))
    # Validate everything before computing anything else.
    slow_id = min(ids, key=lambda t: min(logs[t].series[r].rate_hz for r in ("ee_pose", "wrench")))
    slowest = min(logs[slow_id].series[r].rate_hz for r in ("ee_pose", "wrench"))
    if rate > slowest * (1 + _RATE_TOL):
        raise ConfigError("preprocess.rate_hz", f" = {rate:g} Hz: above what trial {slow_id} supports "
                          f"(its slowest of ee_pose and wrench is sampled at {slowest:.3f} Hz)")
    if cfg.input_kind == "reference_force":
        lacking = [t for t in ids if len(logs[t].series.get("reference_force") or ()) < 2]
        if lacking:
            raise ConfigError("preprocess.input_kind", f" = 'reference_force': trial {lacking[0]} has no "
                              f"logged reference force ({len(lacking)} of {len(ids)} trials lack it)")
    lengths = {t: grid_samples(*overlap(logs[t]), rate) for t in ids}
    if all(n < m for n in lengths.values()):
        longest = max(ids, key=lambda t: lengths[t])
        raise ConfigError("preprocess.block_size", f" = {m}: larger than every trial (the longest, "
                          f"{longest}, has {lengths[longest]} samples at {rate:g} Hz)")
    short = [t for t in ids if lengths[t] // m < 2]
    if short:
        t = short[0]
        raise InputError(f"trial {t}: {lengths[t]} samples at {rate:g} Hz ({(lengths[t] - 1) / rate:.3f} s "
                         f"of overlapping ee_pose and wrench) is shorter than 2 blocks of {m} "
                         f"({len(short)} such trials)")

    blocks: dict[str, TrialBlocks] = {}
    for t in ids:
        resampled[t] = resample(logs[t], rate)
        blocks[t] = cut_blocks(resampled[t], m, cfg.input_kind)
    logs.clear()

    split_names = sorted(set(split_of.values()), key=split_order)
    fit_ids = ids if cfg.folds is not None else [t for t in ids if split_of[t] == "train"]
    mean, std = _scale(np.concatenate([blocks[t].state for t in fit_ids]),
                       np.concatenate([blocks[t].input for t in fit_ids]))
    fit_vals = np.concatenate([np.concatenate([blocks[t].state, blocks[t].input], axis=2).reshape(-1, 9)
                               for t in fit_ids]).astype(np.float64)
    stats = Stats(fitted_on="all" if cfg.folds is not None else "train",
                  channels=channel_stats(fit_vals, mean, std))
    del fit_vals

    clean_stale(vdir)
    tmp = vdir / f".{final.name}.{os.getpid()}.part"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        shards: list[Shard] = []
        for s in split_names:
            sids = [t for t in ids if split_of[t] == s]
            cols = _columns(sids, blocks, objects, s, fold_of, mean, std)
            shards += write_shards(tmp, s, block_table(cols), cfg.shard_rows)
        trials = {t: TrialEntry(object=objects[t], split=split_of[t], fold=fold_of[t],
                                samples=len(resampled[t]), blocks=len(blocks[t]),
                                t0_ns=int(resampled[t].t_ns[0]), source=rows[t].source) for t in ids}
        manifest = Manifest(
            config=config, config_hash=digest, dataset=dataset,
            splits={s: tuple(t for t in ids if split_of[t] == s) for s in split_names},
            trials=trials, shards=tuple(shards), stats_sha256=stats.save(tmp),
            columns={"state": f"{m} x 6 float32, normalised (relative position xyz, force xyz)",
                     "input": f"{m} x 3 float32, normalised ({cfg.input_kind} during the block)",
                     "state_raw": "as state, physical units (m, N)", "input_raw": "as input, N"},
            conventions={
                "grid": "t_k = t0 + round(k*1e9/rate) ns, k < floor((t1-t0)*rate/1e9)+1, t0/t1 = overlap "
                        "of ee_pose and wrench; linear interpolation",
                "blocks": "floor(samples / block_size) per trial; trailing samples dropped",
                "relative_position": "block b: p - p[last step of block b-1]; block 0: p - p[sample 0]",
                "input": "row b holds v_b (the input during block b); the model pairs x_b with v_{b+1}",
                # What the command chose from the data where it was not told (cutlab.preprocess.defaults).
                **{f"chosen_{k}": v for k, v in chosen.items()},
            },
            versions=library_versions("numpy", "pyarrow", "scikit-learn"),
            folds=(tuple(tuple(t for t in ids if fold_of[t] == k) for k in range(cfg.folds))
                   if cfg.folds is not None else None))
        manifest.save(tmp)
        try:
            rename_into_place(tmp, final)
        except OSError:
            if not Manifest.exists_in(final):
                raise
            return PreprocessResult(dataset, final, digest[:12], "exists", manifest.counts(), stale, warning,
                                    chosen)
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp, ignore_errors=True)
    return PreprocessResult(dataset, final, digest[:12], "created", manifest.counts(), stale, warning, chosen)


def _columns(sids: list[str], blocks: dict[str, TrialBlocks], objects: dict[str, str], split: str,
             fold_of: dict[str, int], mean: np.ndarray, std: np.ndarray) -> dict[str, np.ndarray]:
    counts = [len(blocks[t]) for t in sids]
    state_raw = np.concatenate([blocks[t].state for t in sids])
    input_raw = np.concatenate([blocks[t].input for t in sids])
    return {
        "trial_id": np.repeat(np.array(sids, dtype=object), counts),
        "block_index": np.concatenate([np.arange(c) for c in counts]),
        "start_time_ns": np.concatenate([blocks[t].start_time_ns for t in sids]),
        "object": np.repeat(np.array([objects[t] for t in sids], dtype=object), counts),
        "split": np.repeat(np.array([split] * len(sids), dtype=object), counts),
        "fold": np.repeat(np.array([fold_of[t] for t in sids], dtype=np.int32), counts),
        "state": ((state_raw - mean[:6]) / std[:6]).astype(np.float32),
        "input": ((input_raw - mean[6:]) / std[6:]).astype(np.float32),
        "state_raw": state_raw, "input_raw": input_raw,
    }



def preprocess_stored(home: Home, ref: str, cfg: PreprocessConfig, progress: Progress | None = None
                      ) -> PreprocessResult:
    """:func:`preprocess` of a version in ``home``'s store (which must exist)."""
    from cutlab.store.trials import require_store

    with TrialStore(require_store(home)) as store:
        return preprocess(store, ref, cfg, progress)
