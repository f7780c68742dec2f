"""Where things live under ``--home``: one module for every path template (as LeRobot keeps them).

Names that reach a path (dataset names) are validated identifiers; nothing read from a user's
file ever chooses where something is written.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cutlab.errors import InputError

# \Z, not $: "$" also matches before a trailing newline ("nl\n" would pass).
_NAME_RE = re.compile(r"[a-z0-9][a-z0-9_\-]{0,63}\Z")
_TRIAL_ID_RE = re.compile(r"[0-9a-f]{64}\Z")
_REF_RE = re.compile(r"(?P<name>[^@]+)(?:@v(?P<version>[0-9]+))?\Z")


def slug(name: str) -> str:
    """``name`` as one file-name component: every run of other characters than letters, digits,
    ``_`` and ``-`` becomes ``_`` (``real@v1`` -> ``real_v1``); for names already validated."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name) or "_"


def check_name(name: str, what: str = "dataset name") -> str:
    """A dataset (or run) name: lowercase letters, digits, '_' and '-', at most 64 characters."""
    if not _NAME_RE.match(name):
        raise InputError(f"{what} {name!r}: use lowercase letters, digits, '_' and '-' "
                         "(start with a letter or digit, at most 64 characters)")
    return name


def check_object_name(name: str) -> str:
    """An object class name (``carrot``, ``my_apple``): the same rule as dataset names, so that it
    can name a file, a table column and a plot label; a label from a log, a descriptions file or
    ``--object`` is checked before anything is stored."""
    if not isinstance(name, str):
        raise InputError(f"object name {name!r} is not a string")
    return check_name(name, "object name")


@dataclass(frozen=True)
class DatasetRef:
    name: str
    version: int | None  # None: the latest

    def __str__(self) -> str:
        return f"{self.name}@v{self.version}" if self.version else self.name


def parse_ref(text: str) -> DatasetRef:
    """``NAME`` or ``NAME@vK``, exactly as typed (a name with a trailing newline is not the name)."""
    m = _REF_RE.match(text)
    if not m:
        raise InputError(f"dataset {text!r}: expected NAME or NAME@vK")
    name = check_name(m.group("name"))
    v = m.group("version")
    if v is not None and int(v) < 1:
        raise InputError(f"dataset {text!r}: versions start at v1")
    return DatasetRef(name, int(v) if v is not None else None)


def sidecar_path(log_path: str | Path) -> Path:
    """Where the MPC sidecar of a trial log lives: ``trials/<stem>.mcap`` -> ``trials/<stem>.mpc.npz``."""
    p = Path(log_path)
    return p.with_name(p.stem + ".mpc.npz")


def is_trial_id(text: str) -> bool:
    return bool(_TRIAL_ID_RE.match(text))


@dataclass(frozen=True)
class Home:
    """The folder layout under ``--home`` (docs/architecture.md, "Documents between the stages")."""

    root: Path

    @property
    def datasets(self) -> Path:
        return self.root / "datasets"

    @property
    def catalog(self) -> Path:
        return self.datasets / "catalog.sqlite"

    @property
    def trials(self) -> Path:
        return self.datasets / "trials"

    @property
    def labels(self) -> Path:
        """Every relabelling of a stored trial, one JSON line each (``cutlab trials relabel``)."""
        return self.datasets / "labels.jsonl"

    @property
    def tmp(self) -> Path:
        """Scratch space on the store's filesystem, so that renames into place are atomic."""
        return self.trials / ".tmp"

    def trial_path(self, trial_id: str) -> Path:
        """``datasets/trials/<aa>/<sha256>.mcap``; ``trial_id`` must be a sha256 hex digest."""
        if not is_trial_id(trial_id):
            raise InputError(f"not a trial id: {trial_id!r}")
        return self.trials / trial_id[:2] / f"{trial_id}.mcap"

    def version_dir(self, name: str, version: int) -> Path:
        return self.datasets / check_name(name) / f"v{int(version)}"

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    @property
    def reports(self) -> Path:
        return self.root / "reports"


# -- one rule for every id a command takes (issue 31): the whole id, or any prefix that only one id
# begins with. Runs, campaigns, trials and dataset names all resolve through resolve_prefix; an
# ambiguous prefix is answered with how many characters tell the candidates apart.
_LISTED = 6


def distinguishing_length(ids: Sequence[str]) -> int:
    """The fewest leading characters that tell every id of ``ids`` apart (their longest common
    prefix between neighbours, plus one; at most the longest id)."""
    ordered = sorted(set(ids))
    need = 1
    for a, b in itertools.pairwise(ordered):
        common = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), min(len(a), len(b)))
        need = max(need, common + 1)
    return min(need, max((len(i) for i in ordered), default=1))


def resolve_prefix(kind: str, given: str, known: Sequence[str], where: str) -> str:
    """The id of ``known`` that ``given`` names: itself, or the one id it is a prefix of.

    Raises:
        InputError: no id begins with ``given`` (the latest few are listed), or several do (they
            are listed, with the number of characters that tells them apart).
    """
    if given in known:
        return given
    matches = sorted(k for k in known if k.startswith(given))
    if len(matches) == 1:
        return matches[0]
    if matches:
        shown = ", ".join(matches[:_LISTED]) + (", ..." if len(matches) > _LISTED else "")
        raise InputError(f"{kind} {given!r}: {len(matches)} {kind}s begin so ({shown}); give at least "
                         f"{distinguishing_length(matches)} characters of one")
    latest = sorted(known)[-5:]
    raise InputError(f"{kind} {given!r}: no such {kind} {where} "
                     f"({f'{kind}s: ' + ', '.join(latest) if latest else f'no {kind}s yet'})")
