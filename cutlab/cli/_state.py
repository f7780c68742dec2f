"""Global CLI state (``--json``, ``--home``) and the helpers that print results."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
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
    #: Config sections set by the options of KEY=VALUE items or TOML files parsed so far, and the
    #: option (for error messages that name a key of them).
    sections: dict[str, str] = field(default_factory=dict)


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


def _option_for(ctx: typer.Context, key: str) -> str | None:
    """The option of this command line named after config key ``key`` (its last part, or the key
    with dots as underscores), if any."""
    wanted = {key.replace(".", "_"), key.rsplit(".", 1)[-1]}
    here: typer.Context | None = ctx
    while here is not None:
        for param in here.command.params:
            if param.name in wanted and param.param_type_name == "option":
                return max(param.opts, key=len)
        here = here.parent
    return None


def flag_of(ctx: typer.Context, key: str) -> str | None:
    """The option of this command line that sets config key ``key`` (``campaign.trials`` -> ``--trials``).

    An option sets the key its parameter is named after: the key's last part (``trials``), or the key
    with its dots as underscores (``tuning.candidates`` -> ``tuning_candidates``); an option of
    ``KEY=VALUE`` items or a TOML file sets the whole section it was parsed into
    (:func:`parse_params`, :func:`sets_section`), the longest such section that holds the key.
    """
    option = _option_for(ctx, key)
    if option is not None:
        return option
    sections = state(ctx).sections
    owner = max((s for s in sections if key == s or key.startswith(s + ".")), key=len, default=None)
    return sections[owner] if owner is not None else None


def sets_section(ctx: typer.Context, section: str, flag: str) -> None:
    """Note that ``flag`` sets config section ``section`` (for :func:`flag_of`)."""
    state(ctx).sections[section] = flag


def fail(ctx: typer.Context, error: CutlabError) -> None:
    """Report a failure on stderr (and as JSON on stdout with ``--json``) and exit. A config error
    speaks of the option that sets its key: in its place where one option is that key
    (``--trials = 0: ... (campaign.trials)``), beside the key where the key came in through an
    option of ``KEY=VALUE`` items or a file (``rig.time_limit = -1: ... (set by --param KEY=VALUE)``)."""
    if isinstance(error, ConfigError):
        if option := _option_for(ctx, error.key):
            error = type(error)(option, f"{error.problem} ({error.key})")
        elif flag := flag_of(ctx, error.key):
            error = type(error)(error.key, f"{error.problem} (set by {flag})")
    stderr.print(f"error: {error}", markup=False)
    if state(ctx).json:
        sys.stdout.write(json.dumps({"error": str(error), "exit_code": error.exit_code}) + "\n")
    raise typer.Exit(code=error.exit_code)


def parse_params(ctx: typer.Context, items: list[str] | None, flag: str = "--param", section: str = "rig"
                 ) -> dict[str, Any]:
    """``KEY=VALUE`` items (values TOML literals, else bare words) as a table of dotted keys, the
    config ``section`` they set (its errors name ``flag``)."""
    sets_section(ctx, section, f"{flag} KEY=VALUE")
    return parse_assignments(items or [], flag)


def csv_items(text: str | None) -> tuple[str, ...]:
    """``"a, b,,c"`` -> ``("a", "b", "c")``: a comma-separated option's items."""
    return tuple(x.strip() for x in (text or "").split(",") if x.strip())


def compile_notice() -> None:
    """Say so on stderr when the rig's compiled code is not on disk yet: the first trial after an
    install or an edit compiles for about half a minute, which must not look like a hang."""
    from cutlab.rig.compiled import COMPILE_SECONDS, rig_compiled

    if not rig_compiled():
        stderr.print(f"compiling the rig, once (about {COMPILE_SECONDS} s; later runs reuse it) ...")
