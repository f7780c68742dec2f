"""Progress bars on stderr for the long commands: one bar per phase of the library's
``progress(phase, done, total)`` callback (:mod:`cutlab.progress`)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeRemainingColumn

from cutlab.cli._state import state, stderr
from cutlab.progress import Progress as ProgressCallback


@contextlib.contextmanager
def progress_bars(ctx: typer.Context, prefix: str = "") -> Iterator[ProgressCallback]:
    """A ``progress(phase, done, total)`` callback drawing one bar per phase (its label ``prefix +
    phase``) on stderr while the block runs; with ``--json``, none (a machine reads the result)."""
    if state(ctx).json:
        yield lambda phase, done, total: None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=stderr, transient=False) as bar:
        tasks: dict[str, TaskID] = {}

        def tick(phase: str, done: int, total: int) -> None:
            if phase not in tasks:
                tasks[phase] = bar.add_task(prefix + phase, total=total)
            bar.update(tasks[phase], completed=done, total=total)

        yield tick
