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


#: The layers, lowest first (docs/architecture.md, "Layers"): a part imports only parts of its own
#: layer or lower ones (and no circle, above). Foundations, the trial log format, the rig and the
#: store, what reads into the store and makes blocks of it, the model, the planner, what evaluates
#: and shows, the workflows, the CLI.
LAYERS = (
    {"errors", "config", "atomic", "documents", "paths", "progress", "timestamps", "versions", "memory",
     "trial", "gains"},
    {"logs"},
    {"rig", "store"},
    {"ingest", "preprocess"},
    {"data"},
    {"model"},
    {"mpc", "parallel"},
    {"eval", "calibrate", "viz", "export", "doctor", "envs"},
    {"workflows"},
    {"cli"},
    {"entry", "__main__"},
)


def test_every_part_imports_only_lower_layers():
    layer = {part: i for i, parts in enumerate(LAYERS) for part in parts}
    graph = _imports()
    assert set(graph) | {d for deps in graph.values() for d in deps} <= set(layer), "a part with no layer"
    upward = sorted(f"{a} -> {b}" for a, deps in graph.items() for b in deps if layer[b] > layer[a])
    assert not upward, upward


def _modules() -> dict[str, Path]:
    """Module name -> file, for every module of cutlab (packages by their __init__)."""
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _module_imports() -> dict[str, set[str]]:
    """Module -> the cutlab modules it imports (at module level or inside functions; ``from pkg
    import mod`` counts as importing ``pkg.mod``, ``from mod import name`` as importing ``mod``)."""
    modules = _modules()

    def resolve(name: str) -> str | None:
        bits = name.split(".")
        for i in range(len(bits), 0, -1):
            if ".".join(bits[:i]) in modules:
                return ".".join(bits[:i])
        return None

    graph: dict[str, set[str]] = {}
    for me, path in modules.items():
        deps = graph.setdefault(me, set())
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            else:
                continue
            for name in names:
                target = resolve(name) if name.startswith("cutlab") else None
                # A package's own __init__ importing its submodules is how a package is made.
                if target and target != me and not target.startswith(me + "."):
                    deps.add(target)
    return graph


def test_no_import_cycle_between_modules():
    """Not even inside one package: the modules of a package form a one-way graph too."""
    assert _cycle(_module_imports()) is None, _cycle(_module_imports())


def test_no_module_over_600_lines_but_the_cutting_kernel():
    long = {str(p.relative_to(ROOT.parent)): n for p in ROOT.rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 600}
    assert set(long) <= {"cutlab/rig/cutting.py"}, long


def test_workflows_live_in_their_package():
    """The top level holds the foundations (errors, config, paths, documents, the trial's data model,
    ...), the gym entry point and the console entry point; every workflow is in cutlab/workflows/."""
    top = sorted(p.stem for p in ROOT.glob("*.py"))
    assert top == ["__init__", "__main__", "atomic", "config", "documents", "entry", "envs", "errors",
                   "gains", "memory", "parallel", "paths", "progress", "timestamps", "trial", "versions"], top
    assert {p.stem for p in (ROOT / "workflows").glob("*.py")} >= {
        "steps", "collect", "demo", "improve", "replay", "campaign", "train"}


#: What a CLI command may call of the library besides its one call: parsers of its options into
#: typed values, and readers of the result it prints.
_CLI_PARSERS = {"parse_params", "parse_split", "parse_stages", "parse_seeds", "parse_controllers",
                "parse_frames", "read_descriptions", "rig_config", "tracking_of", "backend_of", "csv_items",
                "to_table", "format_table", "flatten", "failed"}


def _library_calls(fn: ast.FunctionDef, imported: dict[str, str]) -> list[str]:
    """The calls a CLI command makes to functions imported from cutlab outside the CLI: ``name(...)``
    of a lower-case name, or ``Name.method(...)`` of an imported class that is not a config (configs,
    ``*Config``, and constants are the CLI's to build and read)."""
    calls = []
    for node in ast.walk(fn):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id in imported and f.id[0].islower():
            calls.append(f.id)
        elif (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in imported
              and not f.value.id.endswith("Config") and not f.value.id.isupper()):
            calls.append(f"{f.value.id}.{f.attr}")
    return [c for c in calls if c not in _CLI_PARSERS]


def test_every_cli_command_is_one_library_call():
    """parse -> typed config -> one library call -> print: a command holds no logic of its own. A
    command is a public function whose first argument is the typer context."""
    for path in sorted((ROOT / "cli").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        module_level = {a.asname or a.name for n in tree.body if isinstance(n, ast.ImportFrom)
                        and (n.module or "").startswith("cutlab") and not n.module.startswith("cutlab.cli")
                        for a in n.names}
        for fn in tree.body:
            if not (isinstance(fn, ast.FunctionDef) and not fn.name.startswith("_") and fn.args.args
                    and fn.args.args[0].arg == "ctx" and fn.name not in ("state", "emit", "fail", "flag_of",
                                                                         "sets_section", "parse_params",
                                                                         "progress_bars")):
                continue
            local = {a.asname or a.name for n in ast.walk(fn) if isinstance(n, ast.ImportFrom)
                     and (n.module or "").startswith("cutlab") and not n.module.startswith("cutlab.cli")
                     for a in n.names}
            calls = _library_calls(fn, {**dict.fromkeys(module_level, ""), **dict.fromkeys(local, "")})
            assert len(calls) <= 1, f"{path.name}:{fn.name} calls {calls}"
