"""Assigning trials (never blocks) to splits or folds, stratified by object class, seeded.

Within each object class (in sorted order) the class's trials, sorted by id, are shuffled with one
``numpy.random.default_rng(seed)`` and dealt out: split counts by the largest-remainder rule, so that
every split with a positive fraction gets at least one trial of the class. A class with fewer
trials than there are (positive-fraction) splits goes to train whole. Folds: the shuffled trials
of each class are dealt round-robin into ``K`` folds, continuing where the previous class stopped.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cutlab.config import ConfigError

SPLITS = ("train", "val", "test")


def parse_split(text: str) -> dict[str, float]:
    """``train=0.8,val=0.1,test=0.1`` -> fractions, checked by :func:`check_split`."""
    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.strip().partition("=")
        name = name.strip()
        try:
            frac = float(value)
        except ValueError:
            frac = float("nan")
        if not sep or name in out:
            raise ConfigError("preprocess.split", f" = {text!r}: {_EXPECTED}")
        out[name] = frac
    return check_split(out, repr(text))


_EXPECTED = (f"expected NAME=FRACTION,... with names from {', '.join(SPLITS)} (each once) and fractions "
             ">= 0, e.g. train=0.8,val=0.1,test=0.1")


def check_split(fractions: dict[str, float], shown: str | None = None) -> dict[str, float]:
    """Split fractions checked (names from SPLITS, fractions >= 0, train above 0, sum 1), in SPLITS
    order; errors show ``shown`` (default the fractions)."""
    shown = shown or ",".join(f"{k}={v:g}" for k, v in fractions.items())
    for name, frac in fractions.items():
        if name not in SPLITS or not isinstance(frac, int | float) or not math.isfinite(frac) or frac < 0:
            raise ConfigError("preprocess.split", f" = {shown}: {_EXPECTED}")
    if fractions.get("train", 0.0) <= 0:
        raise ConfigError("preprocess.split",
                          f" = {shown}: needs a train fraction above 0 (the scalers fit on train)")
    total = sum(fractions.values())
    if abs(total - 1.0) > 1e-6:
        raise ConfigError("preprocess.split", f" = {shown}: fractions sum to {total:g}, not 1")
    return {k: float(fractions[k]) for k in SPLITS if k in fractions}


def _counts(n: int, fractions: dict[str, float]) -> dict[str, int]:
    names = [k for k, f in fractions.items() if f > 0]
    if n < len(names):
        return {k: (n if k == "train" else 0) for k in fractions}
    raw = {k: fractions[k] * n for k in names}
    counts = {k: math.floor(raw[k] + 1e-9) for k in names}
    left = n - sum(counts.values())
    for k in sorted(names, key=lambda k: (-(raw[k] - counts[k]), names.index(k)))[:left]:
        counts[k] += 1
    for k in names:  # every positive split gets one trial of the class
        if counts[k] == 0:
            donor = max(names, key=lambda d: (counts[d], -names.index(d)))
            counts[donor] -= 1
            counts[k] = 1
    return {k: counts.get(k, 0) for k in fractions}


def _by_class(objects: dict[str, str], seed: int) -> list[tuple[str, list[str]]]:
    rng = np.random.default_rng(seed)
    out = []
    for obj in sorted(set(objects.values())):
        ids = sorted(t for t, o in objects.items() if o == obj)
        out.append((obj, [ids[i] for i in rng.permutation(len(ids))]))
    return out


def assign_splits(objects: dict[str, str], fractions: dict[str, float], seed: int) -> dict[str, str]:
    """trial id -> split name, from trial id -> object class."""
    out: dict[str, str] = {}
    for _, ids in _by_class(objects, seed):
        counts = _counts(len(ids), fractions)
        i = 0
        for name, c in counts.items():
            for t in ids[i : i + c]:
                out[t] = name
            i += c
    return dict(sorted(out.items()))


def assign_folds(objects: dict[str, str], k: int, seed: int) -> dict[str, int]:
    """trial id -> fold index in ``0 .. k-1`` (grouped by trial, stratified by class)."""
    if k < 2:
        raise ConfigError("preprocess.folds", f" = {k}: need at least 2 folds")
    if k > len(objects):
        raise ConfigError("preprocess.folds", f" = {k}: more folds than trials ({len(objects)})")
    out: dict[str, int] = {}
    nxt = 0
    for _, ids in _by_class(objects, seed):
        for t in ids:
            out[t] = nxt % k
            nxt += 1
    return dict(sorted(out.items()))


def read_split_file(path: Path, trial_ids: list[str]) -> dict[str, str]:
    """``{trial_id: split}`` JSON covering exactly the version's trials (full ids)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("preprocess.split_file", f" = {path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError("preprocess.split_file", f" = {path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
        raise ConfigError("preprocess.split_file", f" = {path}: expected an object {{trial_id: split}}")
    bad = sorted({v for v in data.values() if v not in SPLITS})
    if bad:
        raise ConfigError("preprocess.split_file",
                          f" = {path}: unknown split {bad[0]!r} (splits: {', '.join(SPLITS)})")
    unknown = sorted(set(data) - set(trial_ids))
    if unknown:
        raise ConfigError("preprocess.split_file",
                          f" = {path}: trial {unknown[0]} is not in the dataset version")
    missing = sorted(set(trial_ids) - set(data))
    if missing:
        raise ConfigError("preprocess.split_file", f" = {path}: no split for trial {missing[0]} "
                         f"({len(missing)} trials missing)")
    if "train" not in data.values():
        raise ConfigError("preprocess.split_file", f" = {path}: no trial in train (the scalers fit on train)")
    return dict(sorted(data.items()))


#: How far (as a share of all trials) a split may end up from its fraction before it is said.
SPLIT_TOLERANCE = 0.15


def split_warning(split_of: dict[str, str], fractions: dict[str, float]) -> str | None:
    """A sentence when the trials could not follow the fractions (few trials per class: each class
    is split on its own, so 80/10/10 of two trials a class is 1/1/0): a split that ended up more than
    :data:`SPLIT_TOLERANCE` away from its share, or a held-out split larger than train."""
    n = len(split_of)
    if not n:
        return None
    got = {name: sum(1 for s in split_of.values() if s == name) for name in fractions}
    off = [name for name, want in fractions.items() if abs(got[name] / n - want) > SPLIT_TOLERANCE]
    bigger = [name for name in got if name != "train" and got[name] > got.get("train", 0)]
    if not off and not bigger:
        return None
    asked = "/".join(f"{round(100 * f)}" for f in fractions.values())
    have = ", ".join(f"{name} {c}" for name, c in got.items())
    return (f"the split could not follow {'/'.join(fractions)} = {asked} %: {have} of {n} trials "
            "(each object class is split on its own; with few trials a class, use --split-file or "
            "--folds K)")

