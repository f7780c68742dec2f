"""``cutlab export lerobot`` and ``cutlab export rosbag2``: a dataset version in the formats other
tools read."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import emit, fail, state
from cutlab.errors import CutlabError
from cutlab.paths import Home

app = typer.Typer(no_args_is_help=True)
#: The version both exports read.
DatasetArgument = Annotated[str, typer.Argument(help="Dataset version NAME@vK (NAME: the latest).")]


@app.command("lerobot")
def export_lerobot_command(
    ctx: typer.Context,
    dataset: DatasetArgument,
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


@app.command("rosbag2")
def export_rosbag2_command(
    ctx: typer.Context,
    dataset: DatasetArgument,
    out: Annotated[Path, typer.Argument(help="The folder of bags to write (new, or empty).",
                                        file_okay=False)],
    storage: Annotated[str, typer.Option("--storage", help="The bags' storage: mcap or sqlite3.")] = "mcap",
) -> None:
    """One ROS 2 bag per trial: the standard messages on cutlab's topics and the knife on /tf, for
    ROS tools and as a real bag to start from (cutlab ingest reads them back); see docs/ros.md."""
    from cutlab.export.rosbag2 import Rosbag2ExportConfig, export_rosbag2

    try:
        with progress_bars(ctx) as tick:
            done = export_rosbag2(Home(state(ctx).home), Rosbag2ExportConfig(dataset, out, storage), tick)
    except CutlabError as exc:
        fail(ctx, exc)
    verb = "wrote" if done.status == "written" else "already there:"
    emit(ctx, done, f"{verb} {done.folder}: {done.dataset} as {len(done.bags)} rosbag2 bags "
         f"({done.storage}), {done.messages} messages")
