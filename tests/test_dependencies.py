"""Every package cutlab imports is declared (issue 31 item 1): `pip install -e .` alone must run the
CLI, so nothing may arrive only through the dev extras. Extras (ray, gym, track) are imported only
where their feature is used, and `constraints.txt` pins every direct dependency."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].strip().lower().replace("_", "-")


def _imports() -> dict[str, set[str]]:
    """Top-level third-party module -> the cutlab files importing it."""
    out: dict[str, set[str]] = {}
    for f in (ROOT / "cutlab").rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.module and not node.level
                     else [])
            for n in names:
                top = n.split(".")[0]
                if top != "cutlab" and top not in sys.stdlib_module_names:
                    out.setdefault(top, set()).add(str(f.relative_to(ROOT)))
    return out


def test_every_imported_package_is_declared():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {_name(r) for r in project["dependencies"]}
    extras = {_name(r) for k, reqs in project["optional-dependencies"].items() if k != "dev" for r in reqs}
    dists = packages_distributions()
    undeclared = {}
    for module, files in _imports().items():
        names = {d.lower().replace("_", "-") for d in dists.get(module, [module])}
        if not names & (core | extras):
            undeclared[module] = sorted(files)
    assert not undeclared, f"imported but not in pyproject's dependencies: {undeclared}"


def test_constraints_pin_every_direct_dependency():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    direct = {_name(r) for r in project["dependencies"]}
    direct |= {_name(r) for reqs in project["optional-dependencies"].values() for r in reqs
               if not _name(r).startswith("cutlab")}
    pinned = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pinned[_name(name)] = version.strip()
    assert direct <= set(pinned), f"not pinned in constraints.txt: {sorted(direct - set(pinned))}"
    assert all(re.fullmatch(r"[0-9][0-9A-Za-z.+]*", v) for v in pinned.values()), pinned
