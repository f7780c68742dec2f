"""One Rerun recording (.rrd) of one or more trial logs, with a default blueprint.

Each trial lives under ``/trials/<object>/<controller>/s<seed>``::

    scene/table        Boxes3D, static: a thin slab whose top is the rig's table plane
    scene/object       the object's prism along X (Boxes3D, or Cylinders3D scaled to an ellipse)
    scene/cut          Boxes3D over time: the slot from the object's top down to the cut depth
    scene/knife        Transform3D over time (the edge centre) carrying the blade, a Boxes3D
    scene/edge_path    LineStrips3D, static: the whole edge trajectory
    scene/predicted    LineStrips3D at every MPC step: the chosen plan's edge positions
    forces/F_s         Scalars x, y, z (N)
    forces/F_r         Scalars y, z (N)
    motion/position    Scalars y, z (mm, edge centre)
    motion/cut_depth   Scalars (mm)
    mpc/cost           Scalars (the chosen plan's cost)
    mpc/latency_ms     Scalars (ms)
    summary            TextDocument (markdown) of the trial's outcome metrics

Time is the duration timeline ``trial_time``: seconds from the trial's first pose or wrench sample,
so trials overlay in the time-series views. Each signal keeps its own clock: a real robot's topics
are not synchronised, and a log from a real run or a ROS 2 bag shows as recorded. All temporal data
goes in with ``send_columns`` (one call per entity, no per-sample logging). A simulated trial is
``<object>/<controller>/s<seed>``; a real one, which has no seed, is named by its run or source.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from cutlab.atomic import atomic_path
from cutlab.errors import CutlabError, InputError
from cutlab.logs.trial_mcap import read_info, read_log
from cutlab.paths import sidecar_path
from cutlab.rig.config import KnifeConfig
from cutlab.rig.mjcf import OBJECT_LENGTH
from cutlab.trial import Series, TrialInfo, TrialLog

#: Name of the duration timeline every temporal entity is logged on.
TIMELINE = "trial_time"
#: First bytes of every .rrd file (Rerun's stream header FourCC).
RRD_MAGIC = b"RRF2"

_TABLE_HALF_SIZE = (0.15, 0.15, 0.005)  # m; smaller than the MJCF's table so the object fills the view
_COLOURS = {
    "table": (140, 115, 90, 255),
    "object": (217, 140, 51, 150),  # translucent: the cut slot inside stays visible
    "cut": (90, 20, 20, 255),
    "knife": (204, 209, 217, 255),
    "edge_path": (240, 200, 40, 255),
    "predicted": (40, 200, 230, 255),
}


@dataclass(frozen=True)
class TrialEntry:
    """One trial to record.

    Attributes:
        label: shown in series names and view titles, e.g. ``"carrot/mpc/s1001"``.
        mcap: the canonical trial log (``cutlab.logs.trial_mcap``).
        sidecar: the MPC sidecar ``<stem>.mpc.npz``, or None (baseline trials have none).
        model: which model the trial's controller ran (a campaign over several runs): the entity
            root becomes ``/trials/<object>/<controller>/<model>/s<seed>``; None: no such level.
    """

    label: str
    mcap: Path
    sidecar: Path | None = None
    model: str | None = None
    controller: str | None = None  # the name the entity root uses (default: the log's controller)


def entry_for(mcap: Path, sidecar: Path | None = None) -> TrialEntry:
    """A :class:`TrialEntry` for a log: the label from its metadata, the sidecar beside it if any.

    Raises:
        InputError: the log is missing or not a cutlab trial log.
    """
    mcap = Path(mcap)
    info = read_info(mcap)
    if sidecar is None and sidecar_path(mcap).is_file():
        sidecar = sidecar_path(mcap)
    return TrialEntry(label=trial_root(info).removeprefix("/trials/"), mcap=mcap, sidecar=sidecar)


def _part(value: Any, fallback: str) -> str:
    """One entity path part: characters other than letters, digits, ``_`` and ``-`` become ``_``."""
    text = re.sub(r"[^A-Za-z0-9_-]+", "_", str(value)).strip("_")
    return text or fallback


def trial_root(info: TrialInfo, controller_name: str | None = None) -> str:
    """The entity root of a trial, ``/trials/<object>/<controller>/s<seed>``, from its metadata
    (``controller_name``: the name a campaign gives the controller, e.g. ``baseline`` for the rig's
    ``fixed``); a trial without a seed (a real run) ends in its run id or source name instead."""
    name = controller_name or info.controller
    if info.seed is not None:
        last = f"s{info.seed}"
    else:
        last = _part(info.run or info.provenance.get("source_name"), "trial")
    return f"/trials/{_part(info.object, 'object')}/{_part(name, 'controller')}/{last}"


@dataclass(frozen=True)
class _Trial:
    """What the recording shows of one trial log, each signal on its own clock.

    Attributes:
        info: the log's metadata, typed.
        pose, force: ``ee_pose`` position (m) and ``wrench`` force (N), ``N x 3`` each with their times.
        reference_force: ``F_r`` (N), or None.
        depth: the simulator's cut depth (m, width 1), or None.
        aux: the log's aux series.
        t0: ns, the first pose or wrench sample: time zero of the timeline.
    """

    info: TrialInfo
    pose: Series
    force: Series
    reference_force: Series | None
    depth: Series | None
    aux: dict[str, Series]
    t0: int
    samples: int
    duration_s: float

    @classmethod
    def of(cls, log: TrialLog) -> _Trial:
        def xyz(role: str) -> Series | None:
            s = log.series.get(role)
            return None if s is None else Series(np.asarray(s.t_ns, np.int64), np.asarray(s.values)[:, :3])

        # A force-only trial has no pose: an empty one, so that only what needs it is left out.
        pose = xyz("ee_pose") or Series(np.empty(0, np.int64), np.empty((0, 3)))
        force = xyz("wrench")
        firsts = [int(s.t_ns[0]) for s in (pose, force) if s is not None and len(s)]
        return cls(log.info, pose, force, xyz("reference_force"), log.sim.get("cut_depth"),
                   dict(log.aux), min(firsts) if firsts else 0, log.samples, log.duration_s)


@dataclass(frozen=True)
class _Sidecar:
    """The MPC sidecar's arrays (contract: eval-contract.md, "MPC sidecar").

    Attributes:
        t_ns: ``S`` int64 time of each MPC step (record clock).
        predicted: ``S x P x 3`` predicted absolute edge positions (m).
        cost, latency_s: ``S`` float64.
    """

    t_ns: np.ndarray
    predicted: np.ndarray
    cost: np.ndarray
    latency_s: np.ndarray


def _load_sidecar(path: Path) -> _Sidecar:
    """Read and check an MPC sidecar; any problem is an :class:`InputError` naming the file."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: np.asarray(npz[k]) for k in ("t_ns", "predicted", "cost", "latency_s")
                      if k in npz.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: not a readable MPC sidecar (.npz): {exc or type(exc).__name__}") from None
    missing = sorted({"t_ns", "predicted", "cost", "latency_s"} - set(arrays))
    if missing:
        raise InputError(f"{path}: MPC sidecar lacks {', '.join(missing)}")
    t = arrays["t_ns"]
    s = t.shape[0] if t.ndim == 1 else -1
    pred = arrays["predicted"]
    if s < 0 or not np.issubdtype(t.dtype, np.integer):
        raise InputError(f"{path}: t_ns must be a 1-D integer array, got {t.dtype} {t.shape}")
    if pred.ndim != 3 or pred.shape[0] != s or pred.shape[2] != 3:
        raise InputError(f"{path}: predicted must have shape ({s}, P, 3), got {pred.shape}")
    for key in ("cost", "latency_s"):
        if arrays[key].shape != (s,):
            raise InputError(f"{path}: {key} must have shape ({s},), got {arrays[key].shape}")
    return _Sidecar(t.astype(np.int64), pred.astype(np.float32), arrays["cost"].astype(np.float64),
                    arrays["latency_s"].astype(np.float64))


def _time(t_ns: np.ndarray, t0: int) -> rr.TimeColumn:
    """The ``trial_time`` column of sample times ``t_ns`` (ns) relative to ``t0`` (ns)."""
    return rr.TimeColumn(TIMELINE, duration=(np.asarray(t_ns, np.int64) - t0).astype("timedelta64[ns]"))


def _scalars(rec: rr.RecordingStream, path: str, t: rr.TimeColumn, values: np.ndarray,
             names: list[str]) -> None:
    """``N x k`` values as ``k`` named series at ``path``, in one ``send_columns`` call."""
    rec.log(path, rr.SeriesLines(names=names), static=True)
    rec.send_columns(path, indexes=[t], columns=rr.Scalars.columns(
        scalars=np.asarray(values, np.float64).reshape(len(values), -1)))


def _log_scene(rec: rr.RecordingStream, root: str, trial: _Trial, sidecar: _Sidecar | None) -> None:
    """The table, the object, the cut slot, the knife and the MPC's plans of one trial."""
    info, t0 = trial.info, trial.t0
    rig = info.rig
    table_z = float(rig.get("table_height", 0.0))
    knife_md = rig.get("knife") if isinstance(rig.get("knife"), dict) else {}
    knife = KnifeConfig(**{k: float(v) for k, v in knife_md.items()
                           if k in ("blade_length", "blade_height", "blade_thickness")})
    scene = f"{root}/scene"
    tx, ty, tz = _TABLE_HALF_SIZE
    rec.log(f"{scene}/table", rr.Boxes3D(half_sizes=[[tx, ty, tz]], centers=[[0.0, 0.0, table_z - tz]],
                                         colors=[_COLOURS["table"]], fill_mode="solid"), static=True)

    inst = info.object_instance
    shape = (inst.get("instance") or {}).get("shape") if isinstance(inst.get("instance"), dict) else None
    if isinstance(shape, dict) and "width" in shape and "height" in shape:
        width, height = float(shape["width"]), float(shape["height"])
        length = float(shape.get("length", OBJECT_LENGTH))
        y0 = float(inst.get("y_offset_m", 0.0))
        centre = [0.0, y0, table_z + 0.5 * height]
        if shape.get("kind") in ("circle", "ellipse"):
            # A unit-diameter cylinder along X, scaled to the cross-section's width and height.
            rec.log(f"{scene}/object", rr.Transform3D(translation=centre, scale=[1.0, width, height]),
                    rr.Cylinders3D(lengths=[length], radii=[0.5], colors=[_COLOURS["object"]],
                                   rotation_axis_angles=[rr.RotationAxisAngle([0, 1, 0], degrees=90)],
                                   fill_mode="solid"), static=True)
        else:
            rec.log(f"{scene}/object", rr.Boxes3D(half_sizes=[[0.5 * length, 0.5 * width, 0.5 * height]],
                                                  centers=[centre], colors=[_COLOURS["object"]],
                                                  fill_mode="solid"), static=True)
        depth = trial.depth
        if depth is not None and len(depth):
            d = np.clip(np.asarray(depth.values, np.float64).reshape(-1), 0.0, height)
            n = len(d)
            top = table_z + height
            rec.log(f"{scene}/cut", rr.Boxes3D.from_fields(colors=[_COLOURS["cut"]], fill_mode="solid"),
                    static=True)
            rec.send_columns(f"{scene}/cut", indexes=[_time(depth.t_ns, t0)], columns=rr.Boxes3D.columns(
                half_sizes=np.column_stack([np.full(n, 0.75 * knife.blade_thickness),
                                            np.full(n, 0.5 * width + 1e-4), 0.5 * d]),
                centers=np.column_stack([np.zeros(n), np.full(n, y0), top - 0.5 * d])))

    # The knife frame is the edge centre; the blade rises blade_height above it, its edge along Y.
    rec.log(f"{scene}/knife", rr.Boxes3D(
        half_sizes=[[0.5 * knife.blade_thickness, 0.5 * knife.blade_length, 0.5 * knife.blade_height]],
        centers=[[0.0, 0.0, 0.5 * knife.blade_height]], colors=[_COLOURS["knife"]], fill_mode="solid"),
        static=True)
    if len(trial.pose):
        path = np.asarray(trial.pose.values, np.float64)
        rec.send_columns(f"{scene}/knife", indexes=[_time(trial.pose.t_ns, t0)],
                         columns=rr.Transform3D.columns(translation=path))
        rec.log(f"{scene}/edge_path", rr.LineStrips3D([np.asarray(trial.pose.values, np.float32)],
                                                      colors=[_COLOURS["edge_path"]], radii=[2e-4]),
                static=True)
    if sidecar is not None and len(sidecar.t_ns):
        rec.log(f"{scene}/predicted", rr.LineStrips3D.from_fields(colors=[_COLOURS["predicted"]],
                                                                  radii=[3e-4]), static=True)
        rec.send_columns(f"{scene}/predicted", indexes=[_time(sidecar.t_ns, t0)],
                         columns=rr.LineStrips3D.columns(strips=list(sidecar.predicted)))


def _log_signals(rec: rr.RecordingStream, root: str, label: str, trial: _Trial,
                 sidecar: _Sidecar | None) -> bool:
    """The time series of one trial, each on its own clock; returns whether it has MPC cost/latency
    series."""
    t0 = trial.t0
    _scalars(rec, f"{root}/forces/F_s", _time(trial.force.t_ns, t0), trial.force.values,
             [f"{label} F_s {a}" for a in "xyz"])
    if trial.reference_force is not None:
        _scalars(rec, f"{root}/forces/F_r", _time(trial.reference_force.t_ns, t0),
                 np.asarray(trial.reference_force.values)[:, 1:3], [f"{label} F_r {a}" for a in "yz"])
    if len(trial.pose):
        _scalars(rec, f"{root}/motion/position", _time(trial.pose.t_ns, t0),
                 1e3 * np.asarray(trial.pose.values)[:, 1:3], [f"{label} p {a} (mm)" for a in "yz"])
    if trial.depth is not None and len(trial.depth):
        _scalars(rec, f"{root}/motion/cut_depth", _time(trial.depth.t_ns, t0),
                 1e3 * np.asarray(trial.depth.values).reshape(-1, 1), [f"{label} cut depth (mm)"])

    # The log's aux series (one sample per MPC step) come first; the sidecar holds the same.
    aux = trial.aux
    sources = {"cost": ("mpc_cost", 1.0, "cost", "MPC cost"),
               "latency_ms": ("mpc_latency_s", 1e3, "latency_s", "MPC latency (ms)")}
    has_mpc = False
    for entity, (aux_name, scale, side_key, title) in sources.items():
        if aux_name in aux and len(aux[aux_name]):
            times, values = aux[aux_name].t_ns, np.asarray(aux[aux_name].values)[:, :1]
        elif sidecar is not None and len(sidecar.t_ns):
            times, values = sidecar.t_ns, getattr(sidecar, side_key).reshape(-1, 1)
        else:
            continue
        _scalars(rec, f"{root}/mpc/{entity}", _time(times, t0), scale * values, [f"{label} {title}"])
        has_mpc = True
    return has_mpc


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return "NaN" if math.isnan(value) else f"{value:.4g}"
    if isinstance(value, dict | list):
        return "`" + str(value) + "`"
    return str(value)


def _summary(entry: TrialEntry, trial: _Trial) -> str:
    """Markdown: the trial's identity and its outcome metrics as a table."""
    outcome = trial.info.outcome
    lines = [f"## {entry.label}", "", f"log `{entry.mcap.name}`"
             + (f", MPC sidecar `{entry.sidecar.name}`" if entry.sidecar else ""),
             f"{trial.samples} samples over {trial.duration_s:.2f} s", ""]
    if outcome:
        lines += ["| metric | value |", "|---|---|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in outcome.items()]
    else:
        lines.append("_no outcome recorded_")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class _Logged:
    """What the blueprint needs to know about a logged trial."""

    label: str
    root: str
    object: str
    has_mpc: bool


def _blueprint(trials: list[_Logged]) -> rrb.Blueprint:
    """3D scene and outcome of the first trial on the left; per object, the overlaid time series of
    all its trials on the right (one tab per object when there are several)."""
    first = trials[0]
    left = rrb.Vertical(
        rrb.Spatial3DView(origin=f"{first.root}/scene", name=f"3D: {first.label}"),
        rrb.TextDocumentView(origin=f"{first.root}/summary", name=f"outcome: {first.label}"),
        row_shares=[3, 1],
    )
    by_object: dict[str, list[_Logged]] = {}
    for tr in trials:
        by_object.setdefault(tr.object, []).append(tr)
    columns = []
    for obj, group in by_object.items():
        views = [
            rrb.TimeSeriesView(name=f"{obj}: forces (N)", contents=[f"{g.root}/forces/**" for g in group]),
            rrb.TimeSeriesView(name=f"{obj}: position, cut depth (mm)",
                               contents=[f"{g.root}/motion/**" for g in group]),
        ]
        mpc = [g for g in group if g.has_mpc]
        if mpc:
            views += [
                rrb.TimeSeriesView(name=f"{obj}: MPC cost", contents=[f"{g.root}/mpc/cost" for g in mpc]),
                rrb.TimeSeriesView(name=f"{obj}: MPC latency (ms)",
                                   contents=[f"{g.root}/mpc/latency_ms" for g in mpc]),
            ]
        columns.append(rrb.Vertical(*views, name=obj))
    right = columns[0] if len(columns) == 1 else rrb.Tabs(*columns)
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE),
    )


def write_recording(out: Path, trials: list[TrialEntry], *, application_id: str = "cutlab",
                    recording_name: str | None = None) -> Path:
    """Write one .rrd holding ``trials`` (see the module docstring), a footer and a blueprint.

    The file is written beside ``out`` and renamed over it when complete, so ``out`` is either the
    old file or the whole new one.

    Returns:
        ``out``.

    Raises:
        InputError: no trials, a log or sidecar is unreadable or invalid, or two trials share an
            entity root (the same object, controller and seed).
        CutlabError: Rerun logging is disabled (``RERUN=off``).
    """
    out = Path(out)
    if not trials:
        raise InputError(f"{out}: no trials to record")
    rec = rr.RecordingStream(application_id)
    if not rec.is_enabled():
        raise CutlabError("Rerun logging is disabled (is RERUN=off set?); no recording written")
    try:
        with atomic_path(out) as tmp:
            rec.save(tmp)
            name = recording_name or (trials[0].label if len(trials) == 1 else f"{len(trials)} trials")
            rec.send_recording_name(name)
            logged: list[_Logged] = []
            seen: dict[str, TrialEntry] = {}
            for entry in trials:
                trial = _Trial.of(read_log(entry.mcap))
                root = trial_root(trial.info, entry.controller)
                if entry.model is not None:
                    head, _, tail = root.rpartition("/")
                    root = f"{head}/{_part(entry.model, 'model')}/{tail}"
                if root in seen:
                    raise InputError(f"{entry.mcap}: trial {root} is also {seen[root].mcap}")
                seen[root] = entry
                sidecar = _load_sidecar(Path(entry.sidecar)) if entry.sidecar is not None else None
                _log_scene(rec, root, trial, sidecar)
                has_mpc = _log_signals(rec, root, entry.label, trial, sidecar)
                summary = rr.TextDocument(_summary(entry, trial), media_type="text/markdown")
                rec.log(f"{root}/summary", summary, static=True)
                logged.append(_Logged(entry.label, root, root.split("/")[2], has_mpc))
            rec.send_blueprint(_blueprint(logged), make_active=True, make_default=True)
            rec.flush()
            rec.disconnect()  # closes the file sink: writes the footer
    finally:
        with contextlib.suppress(Exception):
            rec.disconnect()
    return out


def check_rrd_header(path: Path) -> None:
    """Raise :class:`InputError` unless ``path`` is a file starting with Rerun's .rrd header."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(RRD_MAGIC))
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if head != RRD_MAGIC:
        raise InputError(f"{path}: not a Rerun recording (.rrd)")


def rerun_executable() -> str:
    """The ``rerun`` CLI bundled with the SDK: next to the interpreter first, else on PATH."""
    beside = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if beside.is_file():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise CutlabError("the rerun executable was not found (install rerun-sdk)")
    return found


def verify_recording(path: Path) -> None:
    """Check an .rrd with ``rerun rrd verify --check-footers=true``: it loads and has its footer.

    Raises:
        InputError: the file is missing, not an .rrd, or fails verification (with rerun's output).
    """
    check_rrd_header(path)
    proc = subprocess.run([rerun_executable(), "rrd", "verify", "--check-footers=true", str(path)],
                          capture_output=True, text=True, stdin=subprocess.DEVNULL, check=False)
    if proc.returncode != 0:
        detail = (proc.stderr.strip() or proc.stdout.strip()).splitlines()
        raise InputError(f"{path}: rerun rrd verify failed: {' | '.join(detail[-5:])}")
