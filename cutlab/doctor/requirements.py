"""cutlab's own requirements (from its installed metadata, else the source tree's pyproject.toml)
and whether an installed version is in range, read by ``packaging`` as pip reads them."""

from __future__ import annotations

import importlib.metadata
import tomllib
from pathlib import Path

from packaging.requirements import InvalidRequirement, Requirement
from packaging.specifiers import InvalidSpecifier, SpecifierSet
from packaging.utils import canonicalize_name
from packaging.version import InvalidVersion, Version

_PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"


def _cutlab_metadata() -> tuple[list[str], str]:
    """(requirement lines, Requires-Python) of the installed cutlab, else of the source tree's
    pyproject.toml."""
    try:
        meta = importlib.metadata.metadata("cutlab")
        return importlib.metadata.requires("cutlab") or [], meta.get("Requires-Python") or ""
    except importlib.metadata.PackageNotFoundError:
        pass
    try:
        project = tomllib.loads(_PYPROJECT.read_text(encoding="utf-8")).get("project", {})
    except (OSError, tomllib.TOMLDecodeError):
        return [], ""
    return list(project.get("dependencies", [])), str(project.get("requires-python", ""))


def _lower_first(spec: SpecifierSet) -> str:
    """A range as doctor writes it, lower bounds first: ``">=3.2,<5"`` (the metadata's ``"<5,>=3.2"``)."""
    return ",".join(sorted((str(s) for s in spec), key=lambda c: (c.startswith("<"), c)))


def requirements() -> dict[str, str]:
    """cutlab's runtime requirements: normalised distribution name -> specifier (``">=3.2,<5"``)."""
    out: dict[str, str] = {}
    for line in _cutlab_metadata()[0]:
        try:
            req = Requirement(line)
        except InvalidRequirement:
            continue
        if req.marker is None or "extra" not in str(req.marker):
            out[canonicalize_name(req.name)] = _lower_first(req.specifier)
    return out


def requires_python() -> str:
    """The Pythons cutlab runs on (``">=3.11,<3.14"``); ``">=3.10"`` where none is recorded."""
    text = _cutlab_metadata()[1]
    try:
        return _lower_first(SpecifierSet(text)) or ">=3.10"
    except InvalidSpecifier:
        return text  # no version satisfies it: the python check fails naming it


def satisfies(version: str, spec: str) -> bool:
    """Whether an installed ``version`` is in the range ``spec``, as pip reads it (pre-releases
    included: one is installed); False where either is not PEP 440."""
    try:
        return SpecifierSet(spec).contains(Version(version), prereleases=True)
    except (InvalidSpecifier, InvalidVersion):
        return False
