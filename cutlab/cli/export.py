"""``cutlab export lerobot``: a dataset version in the formats other tools read."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import emit, fail, state
from cutlab.errors import CutlabError
from cutlab.paths import Home

app = typer.Typer(no_args_is_help=True)


@app.command("lerobot")
def export_lerobot_command(
    ctx: typer.Context,
    dataset: Annotated[str, typer.Argument(help="Dataset version NAME@vK (NAME: the latest).")],
    out: Annotated[Path, typer.Argument(help="The LeRobot dataset folder to write (new, or empty).",
                                        file_okay=False)],
    fps: Annotated[int, typer.Option("--fps", help="Frames per second: every trial resampled onto this "
                                     "grid, as preprocessing does (Hz, a whole number).")] = 100,
    skip_no_action: Annotated[bool, typer.Option(
        "--skip-no-action", help="Leave out trials without a logged reference force (no action), "
        "naming them, instead of refusing the version.")] = False,
) -> None:
    """One LeRobot v3.0 episode per trial (observation.state: position m and wrist force N;
    action: the reference force N), the object class as the task; see docs/lerobot.md."""
    from cutlab.export.lerobot import LeRobotExportConfig, export_lerobot
    try:
        home = Home(state(ctx).home)
        with progress_bars(ctx) as tick:
            cfg = LeRobotExportConfig(dataset=dataset, out=out, fps=fps, skip_no_action=skip_no_action)
            done = export_lerobot(home, cfg, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    verb = "wrote" if done.status == "written" else "already there:"
    emit(ctx, done, f"{verb} {done.folder}: {done.dataset} as LeRobot v3.0, {done.episodes} episodes, "
         f"{done.frames} frames at {done.fps} fps in {done.data_files} data file"
         f"{'s' if done.data_files != 1 else ''}; tasks: {', '.join(done.tasks)}"
         + "".join(f"\nleft out trial {t[:12]}: no logged reference force" for t in done.skipped))
