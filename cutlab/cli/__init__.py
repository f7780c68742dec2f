"""The ``cutlab`` command line: parse arguments, call the library, print the result.

Results go to stdout (one JSON document with ``--json``), logs and progress to stderr. Exit codes:
0 ok, 1 failure, 2 bad usage or input.
"""

from __future__ import annotations

import json
import sqlite3
import sys
from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperGroup

from cutlab import __version__
from cutlab.cli import (
    _help,
    arm,
    calibrate,
    campaigns,
    demo,
    doctor,
    evaluate,
    export,
    improve,
    objects,
    preprocess,
    replay,
    rig,
    store,
    train,
    view,
)
from cutlab.cli._state import CliState
from cutlab.errors import (
    ignore_further_interrupts,
    interrupt_exit_code,
    interrupted_message,
    os_failure,
    raise_interrupted,
    resource_message,
)


class _CutlabGroup(TyperGroup):
    """The root command: an operating-system failure no command expected (a full disk, a folder
    made read-only, a file vanishing under a command) is a one-line message and exit 1, never a
    traceback. Writes are atomic, so what was there before is intact. So is the machine running
    short (memory, threads, an import failing under a memory limit): exit 1. Ctrl-C and SIGTERM
    end a command alike (:class:`cutlab.errors.Interrupted`): its clean-ups run, then one line
    and exit 130 or 143."""

    def invoke(self, ctx: typer.Context) -> object:
        code = 1
        try:
            return super().invoke(ctx)
        except OSError as exc:
            message = f"error: {os_failure(exc)}"
        except sqlite3.OperationalError as exc:  # "database or disk is full", "disk I/O error"
            message = f"error: the trial catalog: {exc}"
        except KeyboardInterrupt as exc:
            ignore_further_interrupts()
            message, code = interrupted_message(exc, ctx.invoked_subcommand), interrupt_exit_code(exc)
        except (typer.Exit, typer.Abort):
            raise  # a command's chosen exit code
        except Exception as exc:
            # MemoryError, an ImportError under a memory limit, a thread that could not start
            # (pyarrow's "Failed to launch worker thread" is an ArrowException)
            text = resource_message(exc, ctx.invoked_subcommand)
            if text is None:
                raise
            message = f"error: {text}"
        # plain write, not rich: under a memory limit rich's own imports fail while printing
        sys.stderr.write(message + "\n")
        sys.stderr.flush()
        if isinstance(ctx.obj, CliState) and ctx.obj.json:
            typer.echo(json.dumps({"error": message.removeprefix("error: "), "exit_code": code}))
        raise typer.Exit(code=code)


_help.install()
app = typer.Typer(
    cls=_CutlabGroup,
    name="cutlab",
    no_args_is_help=True,
    rich_markup_mode="rich",
    pretty_exceptions_show_locals=False,
    help="Learned-dynamics MPC for robotic food cutting: rig, trial store, training, evaluation.",
)


def _group(sub: typer.Typer, name: str, what: str) -> None:
    """Add a command group whose help lists its subcommands as registered (never a stale list)."""
    names = [c.name or (c.callback.__name__ if c.callback else "?") for c in sub.registered_commands]
    app.add_typer(sub, name=name, help=f"{what}: {', '.join(names)}.")


_group(objects.app, "objects", "The object classes the rig can cut")
_group(rig.app, "rig", "Trials on the simulated cutting rig")
app.command("collect")(store.collect_command)
app.command("ingest")(store.ingest_command)
_group(store.trials_app, "trials", "Stored trials")
_group(store.dataset_app, "dataset", "Immutable dataset versions NAME@vK")
app.command("calibrate")(calibrate.calibrate_command)
app.command("arm")(arm.arm_command)
app.command("preprocess")(preprocess.preprocess_command)
_group(preprocess.blocks_app, "blocks", "Preprocessed blocks")
app.command("train")(train.train_command)
_group(train.runs_app, "runs", "Training runs")
app.command("eval")(evaluate.eval_command)
_group(campaigns.app, "campaigns", "Evaluation campaigns")
app.command("improve")(improve.improve_command)
_group(export.app, "export", "Exports for other tools")
app.command("demo")(demo.demo_command)
app.command("doctor")(doctor.doctor_command)
app.command("view")(view.view_command)
app.command("replay")(replay.replay_command)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cutlab {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    ctx: typer.Context,
    json_output: Annotated[bool, typer.Option(
        "--json", help="Machine-readable result on stdout (logs and progress stay on stderr).")] = False,
    home: Annotated[Path, typer.Option(
        "--home", help="Folder holding datasets/, runs/ and reports/.", file_okay=False)] = Path("."),
    version: Annotated[bool | None, typer.Option(
        "--version", callback=_version, is_eager=True, help="Print the version and exit.")] = None,
) -> None:
    if home.exists() and not home.is_dir():  # /dev/null, a file: click's file_okay checks regular files only
        raise typer.BadParameter(f"{home} is not a folder", param_hint="--home")
    ctx.obj = CliState(json=json_output, home=home)


def main() -> None:
    """Console-script entry point: SIGTERM is handled as Ctrl-C is (see :class:`_CutlabGroup`)."""
    import signal

    signal.signal(signal.SIGTERM, raise_interrupted)
    app()
