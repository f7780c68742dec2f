"""Write simulated rig trials in the format of the real YuMi runs (``../shared/real-cutting``).

A run folder holds five ``rostopic echo -p`` CSV exports (ROS 1), one line per message, first
column ``%time`` (receive time, ns), numbers as ROS 1's Python 2 ``str()`` writes them (12
significant digits, ``0.0`` for zero):

====================  ============================  ===============================================
file                  ROS 1 type                    written from the :class:`TrialRecord`
====================  ============================  ===============================================
``positions.txt``     geometry_msgs/Vector3Stamped  ``position``
``forces.txt``        geometry_msgs/WrenchStamped   ``force``, ``torque``
``f_ref.txt``         geometry_msgs/Vector3Stamped  ``reference_force`` (skipped when ``None``)
``trajectory.txt``    std_msgs/Float64              ``desired_position[:, 1]`` (skipped when ``None``)
``velocities.txt``    std_msgs/Float64MultiArray    7 joint velocities, all zero
====================  ============================  ===============================================

Clocks: the stamped files carry ``field.header.stamp = t0_ns + t_ns`` (what cutlab's reader
uses) and a receive time ``%time`` a little later (``latency_ns``, as in the real files, about
0.1 ms); ``trajectory.txt`` has no header, so its ``%time`` is the stamp itself, on the same clock
as the other files. ``descriptions.csv`` is semicolon-separated with decimal commas and empty
cells for unknown numbers.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from cutlab.trial import TrialRecord

DEFAULT_T0_NS = 1_500_000_000_000_000_000
#: Receive time minus header stamp of the stamped topics (ns); the real runs show ~0.1 ms.
DEFAULT_LATENCY_NS = 105_000

_STAMPED = "%time,field.header.seq,field.header.stamp,field.header.frame_id"
HEADERS = {
    "positions.txt": f"{_STAMPED},field.vector.x,field.vector.y,field.vector.z",
    "f_ref.txt": f"{_STAMPED},field.vector.x,field.vector.y,field.vector.z",
    "forces.txt": (
        f"{_STAMPED},field.wrench.force.x,field.wrench.force.y,field.wrench.force.z,"
        "field.wrench.torque.x,field.wrench.torque.y,field.wrench.torque.z"
    ),
    "velocities.txt": (
        f"{_STAMPED},field.array.layout.data_offset,"
        + ",".join(f"field.array.data{i}" for i in range(7))
    ),
    "trajectory.txt": "%time,field.data",
}
DESCRIPTIONS_HEADER = "Folder name;Ka;Duration (s);Sawing range (m);Repetitions;Z decrements (m);Object"

DescriptionRow = tuple[str, float | None, float | None, float | None, int | None, float | None, str]


def ros_float(value: float) -> str:
    """A float as ROS 1 ``rostopic echo -p`` (Python 2 ``str``) prints it: 12 significant digits."""
    text = f"{float(value):.12g}"
    if math.isfinite(value) and not any(c in text for c in ".e"):
        text += ".0"
    return text


def _stamped_lines(stamps: np.ndarray, values: np.ndarray, latency_ns: int, seq0: int,
                   prefix: Sequence[str] = ()) -> Iterable[str]:
    for i, (stamp, row) in enumerate(zip(stamps.tolist(), values.tolist(), strict=True)):
        fields = [str(stamp + latency_ns), str(seq0 + i), str(stamp), "", *prefix]
        fields.extend(ros_float(v) for v in row)
        yield ",".join(fields)


def _write(path: Path, header: str, lines: Iterable[str]) -> None:
    body = "\n".join([header, *lines])
    path.write_text(body + "\n", encoding="utf-8", newline="")


def write_real_run(record: TrialRecord, folder: Path, t0_ns: int = DEFAULT_T0_NS, *,
                   latency_ns: int = DEFAULT_LATENCY_NS, seq0: int = 0) -> Path:
    """Write ``record`` as one real run folder (``<date>/<run>/``) and return the folder.

    Args:
        record: a rig trial (``run_trial(...).record``).
        folder: the run folder to create (parents too); existing files are overwritten.
        t0_ns: absolute time (ns) of the record's ``t_ns == 0`` (header stamps are
            ``t0_ns + t_ns``).
        latency_ns: receive time ``%time`` minus the header stamp, for the stamped files.
        seq0: first ``field.header.seq``.

    ``f_ref.txt`` and ``trajectory.txt`` are left out when the record has no reference force or
    no desired position (cutlab's reader treats both files as optional).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stamps = np.asarray(record.t_ns, dtype=np.int64) + np.int64(t0_ns)
    n = len(stamps)
    _write(folder / "positions.txt", HEADERS["positions.txt"],
           _stamped_lines(stamps, np.asarray(record.position), latency_ns, seq0))
    wrench = np.hstack([np.asarray(record.force), np.asarray(record.torque)])
    _write(folder / "forces.txt", HEADERS["forces.txt"], _stamped_lines(stamps, wrench, latency_ns, seq0))
    if record.reference_force is not None:
        _write(folder / "f_ref.txt", HEADERS["f_ref.txt"],
               _stamped_lines(stamps, np.asarray(record.reference_force), latency_ns, seq0))
    _write(folder / "velocities.txt", HEADERS["velocities.txt"],
           _stamped_lines(stamps, np.zeros((n, 7)), latency_ns, seq0, prefix=("0",)))
    if record.desired_position is not None:
        desired_y = np.asarray(record.desired_position)[:, 1].tolist()
        _write(folder / "trajectory.txt", HEADERS["trajectory.txt"],
               (f"{t},{ros_float(y)}" for t, y in zip(stamps.tolist(), desired_y, strict=True)))
    return folder


def _decimal_comma(value: float | int | None) -> str:
    if value is None:
        return ""
    if isinstance(value, int):
        return str(value)
    return f"{float(value):.12g}".replace(".", ",")


def write_descriptions(path: Path, rows: list[DescriptionRow]) -> Path:
    """Write ``descriptions.csv``: ``Folder name;Ka;Duration (s);Sawing range (m);Repetitions;
    Z decrements (m);Object``, decimal commas, an empty cell for each ``None``.

    Args:
        path: the file to write (parents created).
        rows: ``(folder "06_05/01", Ka, stroke duration s, sawing range m, repetitions,
            Z decrement m, object)`` per run.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [DESCRIPTIONS_HEADER]
    for folder, ka, duration, sawing, reps, z_dec, obj in rows:
        cells = [_decimal_comma(v) for v in (ka, duration, sawing)]
        cells.append("" if reps is None else str(int(reps)))
        cells.append(_decimal_comma(z_dec))
        lines.append(";".join([folder, *cells, obj]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="")
    return path


def short_trial(object_name: str = "potato", k_a: float = 0.005, seed: int = 0, time_limit: float = 4.0,
                **controller: float | int | str) -> TrialRecord:
    """A few seconds of the rig's fixed-trajectory controller on a built-in object class."""
    from cutlab.rig.config import RigConfig
    from cutlab.rig.controllers import make_controller
    from cutlab.rig.objects import builtin_objects
    from cutlab.rig.runner import run_trial

    ctrl = make_controller("fixed", {"k_a": k_a, **controller})
    config = dataclasses.replace(RigConfig(), time_limit=time_limit)
    return run_trial(builtin_objects()[object_name], ctrl, seed, config).record
