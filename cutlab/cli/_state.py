"""Global CLI state (``--json``, ``--home``) and the helpers that print results."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer
from rich.console import Console

from cutlab.config import ConfigError, parse_assignments, to_table
from cutlab.errors import CutlabError

# soft_wrap: one message stays one line however narrow the terminal (scripts parse them).
stderr = Console(stderr=True, highlight=False, soft_wrap=True)


@dataclass
class CliState:
    """Options of the root command, available to every subcommand through ``ctx.obj``."""

    json: bool = False
    home: Path = Path(".")


def state(ctx: typer.Context) -> CliState:
    """The root command's state (defaults when a subcommand is invoked on its own)."""
    root = ctx.find_root()
    if not isinstance(root.obj, CliState):
        root.obj = CliState()
    return root.obj


def emit(ctx: typer.Context, result: Any, human: str | None = None) -> None:
    """Print a command's result (a typed result, or JSON data): JSON on stdout with ``--json``,
    else the human text."""
    if state(ctx).json:
        sys.stdout.write(json.dumps(to_table(result), indent=2, sort_keys=False, default=_json_default)
                         + "\n")
    elif human is not None:
        typer.echo(human)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


#: The flag that sets a config key, for keys whose flag is not ``--`` + the key's last part.
_FLAGS = {"preprocess.rate_hz": "--rate", "preprocess.input_kind": "--input",
          "tuning.candidates": "--tuning-candidates", "tuning.seeds": "--tuning-seeds",
          "tuning.method": "--tuning-method", "tuning.eta": "--tuning-eta",
          "train.stages": "--stages", "dataset.source": "--source", "preprocessing": "--pre HASH",
          "campaign.runs": "--run", "tracking.backend": "--track", "tracking.uri": "--track-uri",
          "export.fps": "--fps",
          "export.skip_no_action": "--skip-no-action", "train.seeds": "--seeds", "ingest.tf": "--tf",
          "train.cv": "--cv", "home": "--home",
          "backend": "--backend", "workers": "--workers", "address": "--address"}
#: Config sections set by KEY=VALUE options.
_ASSIGNED = {"rig": "--param KEY=VALUE", "controller": "--param controller.KEY=VALUE",
             "mpc": "--mpc KEY=VALUE or --mpc-config", "model": "--config [model]",
             "train": "--config [train]"}


def flag_of(key: str) -> str | None:
    """The option a config key comes from (``campaign.trials`` -> ``--trials``)."""
    if key in _FLAGS:
        return _FLAGS[key]
    section, _, rest = key.partition(".")
    if section in _ASSIGNED:
        return _ASSIGNED[section]
    if section in ("preprocess", "campaign", "collect", "flywheel") and rest:
        return "--" + rest.split(".")[0].replace("_", "-")
    return None


def fail(ctx: typer.Context, error: CutlabError) -> None:
    """Report a failure on stderr (and as JSON on stdout with ``--json``) and exit. A config error
    also names the option that sets its key."""
    if isinstance(error, ConfigError) and (flag := flag_of(error.key)):
        error = type(error)(error.key, f"{error.problem} (set by {flag})")
    stderr.print(f"error: {error}", markup=False)
    if state(ctx).json:
        sys.stdout.write(json.dumps({"error": str(error), "exit_code": error.exit_code}) + "\n")
    raise typer.Exit(code=error.exit_code)


def parse_params(items: list[str] | None, flag: str = "--param") -> dict[str, Any]:
    """``KEY=VALUE`` items (values TOML literals, else bare words) as a table of dotted keys."""
    return parse_assignments(items or [], flag)


def csv_items(text: str | None) -> tuple[str, ...]:
    """``"a, b,,c"`` -> ``("a", "b", "c")``: a comma-separated option's items."""
    return tuple(x.strip() for x in (text or "").split(",") if x.strip())
