"""``cutlab view``: a trial log or a Rerun recording in the Rerun viewer, or saved as ``.rrd``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cutlab.atomic import atomic_path
from cutlab.errors import CutlabError, InputError
from cutlab.paths import Home
from cutlab.progress import Progress, tell
from cutlab.store.trials import trial_log
from cutlab.viz.recording import check_rrd_header, entry_for, rerun_executable, write_recording


@dataclass(frozen=True)
class ViewRequest:
    """What to show.

    Attributes:
        path: a trial log (.mcap; its MPC sidecar ``<stem>.mpc.npz`` is used when present), a
            stored trial's id (or id prefix), or a Rerun recording (.rrd).
        save: write the recording here (.rrd) instead of opening a viewer.
        sidecar: the MPC sidecar (.mpc.npz) of a trial log, if not beside it.
    """

    path: Path
    save: Path | None = None
    sidecar: Path | None = None


@dataclass(frozen=True)
class ViewResult:
    source: str
    recording: str
    saved: bool
    bytes: int
    viewer_pid: int | None


def _has_display() -> bool:
    """Whether a viewer window can open: always on macOS and Windows, else an X11 or Wayland display."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _copy_atomic(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` through a temporary beside ``dst`` (see :mod:`cutlab.atomic`)."""
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def view(home: Home, req: ViewRequest, progress: Progress | None = None) -> ViewResult:
    """Record ``req.path`` (a trial log) or take it as it is (a recording), then save it or open the
    viewer on it (a process of its own, left running); ``progress("recording", 0|1, 1)``.

    Raises:
        InputError: no such file or trial, no display to open the viewer on, a bad ``--save``.
    """
    path, save, sidecar = trial_log(home, req.path), req.save, req.sidecar
    if save is None and not _has_display():
        raise InputError(f"{path}: no display ($DISPLAY and $WAYLAND_DISPLAY are unset) to open "
                         "the viewer on; use --save OUT.rrd and open that file elsewhere")
    if save is not None and save.suffix != ".rrd":
        raise InputError(f"--save {save}: expected an .rrd path")
    if save is not None and not save.parent.is_dir():  # a typo must not create folders
        raise InputError(f"--save {save}: no folder {save.parent}")
    try:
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
            recording = save or Path(tempfile.gettempdir()) / "cutlab-view" / f"{path.stem}.rrd"
            phase = f"recording {entry.label} ({path})"
            tell(progress, phase, 0, 1)
            write_recording(recording, [entry])
            tell(progress, phase, 1, 1)
        else:
            raise InputError(f"{path}: not a trial log (.mcap) or a Rerun recording (.rrd)")
        pid = None
        if save is None:
            proc = subprocess.Popen([rerun_executable(), str(recording)], stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
            pid = proc.pid
        size = recording.stat().st_size
    except OSError as exc:
        raise CutlabError(f"{exc.filename or path}: {exc.strerror or exc}") from None
    return ViewResult(source=str(path), recording=str(recording), saved=save is not None, bytes=size,
                      viewer_pid=pid)
