"""The package's layering: no import cycle between cutlab's parts, counting imports inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "cutlab"


def _part(module: str) -> str:
    """``cutlab.eval.report.write`` -> ``eval``; top-level modules (``cutlab.config``) are their own part."""
    bits = module.split(".")
    return bits[1] if len(bits) > 1 else bits[0]


def _imports() -> dict[str, set[str]]:
    """Part -> parts it imports (at module level or inside functions)."""
    graph: dict[str, set[str]] = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        me = _part(".".join(p for p in rel.parts if p != "__init__"))
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            else:
                names = []
            for name in names:
                if name.startswith("cutlab.") and _part(name) != me:
                    graph.setdefault(me, set()).add(_part(name))
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}

    def visit(n: str, path: list[str]) -> list[str] | None:
        state[n] = 1
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return [*path, n, m]
            if m not in state and (found := visit(m, [*path, n])):
                return found
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n, [])):
            return found
    return None


def test_no_import_cycle_between_parts():
    assert _cycle(_imports()) is None, _cycle(_imports())


def test_lower_parts_never_import_upper_ones():
    graph = _imports()
    for low, high in (("rig", "model"), ("rig", "mpc"), ("rig", "eval"), ("viz", "eval"), ("model", "eval"),
                      ("mpc", "eval"), ("preprocess", "model")):
        assert high not in graph.get(low, set()), f"{low} imports {high}"
    # Only the CLI and the console entry point (cutlab/__main__.py) import the CLI.
    assert not any("cli" in deps for part, deps in graph.items() if part not in ("cli", "__main__"))
