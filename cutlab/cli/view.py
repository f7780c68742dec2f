"""``cutlab view``: open a trial log or a Rerun recording in the Rerun viewer, or save it as .rrd."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Annotated

import typer

from cutlab.atomic import atomic_path
from cutlab.cli._state import emit, fail, state, stderr
from cutlab.errors import CutlabError, InputError
from cutlab.paths import Home
from cutlab.store.trials import trial_log
from cutlab.viz.recording import (
    check_rrd_header,
    entry_for,
    rerun_executable,
    write_recording,
)


def _has_display() -> bool:
    """Whether a viewer window can open: always on macOS and Windows, else an X11 or Wayland display."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _copy_atomic(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` through a temporary beside ``dst`` (see :mod:`cutlab.atomic`)."""
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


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
    try:
        path = trial_log(Home(state(ctx).home), path)
        if save is None and not _has_display():
            raise InputError(f"{path}: no display ($DISPLAY and $WAYLAND_DISPLAY are unset) to open "
                             "the viewer on; use --save OUT.rrd and open that file elsewhere")
        if save is not None and save.suffix != ".rrd":
            raise InputError(f"--save {save}: expected an .rrd path")
        if save is not None and not save.parent.is_dir():  # a typo must not create folders
            raise InputError(f"--save {save}: no folder {save.parent}")
        suffix = path.suffix.lower()
        if suffix == ".rrd":
            if sidecar is not None:
                raise InputError(f"--sidecar {sidecar}: only for a trial log (.mcap), not {path}")
            check_rrd_header(path)
            recording = path
            if save is not None and not (save.exists() and save.samefile(path)):
                _copy_atomic(path, save)
                recording = save
        elif suffix == ".mcap":
            if sidecar is not None and not sidecar.is_file():
                raise InputError(f"--sidecar {sidecar}: no such file")
            entry = entry_for(path, sidecar)
            if save is not None:
                recording = save
            else:
                folder = Path(tempfile.gettempdir()) / "cutlab-view"
                recording = folder / f"{path.stem}.rrd"
            stderr.print(f"recording {entry.label} ({path}) ...")
            write_recording(recording, [entry])
        else:
            raise InputError(f"{path}: not a trial log (.mcap) or a Rerun recording (.rrd)")
        pid = None
        if save is None:
            proc = subprocess.Popen([rerun_executable(), str(recording)], stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
            pid = proc.pid
    except CutlabError as exc:
        fail(ctx, exc)
    except OSError as exc:
        fail(ctx, CutlabError(f"{exc.filename or path}: {exc.strerror or exc}"))
    result = {"source": str(path), "recording": str(recording), "saved": save is not None,
              "bytes": recording.stat().st_size, "viewer_pid": pid}
    human = str(recording) if save is not None else f"{recording}  (viewer pid {pid})"
    emit(ctx, result, human)
