"""``cutlab view``: open a trial log or a Rerun recording in the Rerun viewer, or save it as .rrd."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import emit, fail, state
from cutlab.errors import CutlabError
from cutlab.paths import Home


def view_command(
    ctx: typer.Context,
    path: Annotated[Path, typer.Argument(
        help="A trial log (.mcap; its MPC sidecar <stem>.mpc.npz is used when present), "
             "a stored trial's id (or id prefix), or a Rerun recording (.rrd).", dir_okay=False)],
    save: Annotated[Path | None, typer.Option(
        "--save", help="Write the recording here (.rrd) instead of opening a viewer "
                       "(for machines without a display).", dir_okay=False)] = None,
    sidecar: Annotated[Path | None, typer.Option(
        "--sidecar", help="MPC sidecar (.mpc.npz) of the trial log, if not beside it.",
        dir_okay=False)] = None,
) -> None:
    """Show a trial in the Rerun viewer: the rig in 3D, forces, motion and the MPC's plans."""
    from cutlab.viz.view import ViewRequest, view

    try:
        with progress_bars(ctx) as tick:
            result = view(Home(state(ctx).home), ViewRequest(path=path, save=save, sidecar=sidecar), tick)
    except CutlabError as exc:
        fail(ctx, exc)
    human = result.recording if result.saved else f"{result.recording}  (viewer pid {result.viewer_pid})"
    emit(ctx, result, human)
