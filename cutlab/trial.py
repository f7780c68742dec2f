"""The in-memory form of one trial: time series at the control rate plus metadata.

A :class:`TrialRecord` is what the rig's runner produces and what the MCAP log writer and reader
exchange. All arrays share the first dimension ``N`` (samples). Units are SI; times are integer
nanoseconds from the trial's start (``t_ns[0]`` may be > 0 for logs that start mid-run).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cutlab.errors import InputError


def _table(value: Any) -> Mapping[str, Any]:
    return value if isinstance(value, Mapping) else {}


def _text(value: Any) -> str | None:
    return value if isinstance(value, str) else None


@dataclass(frozen=True)
class TrialInfo:
    """The named parts of a trial's ``cutlab.trial`` metadata record (docs/architecture.md,
    "Documents between the stages"), typed, for the stages that read a log's identity. The record
    itself stays an open JSON document: a real robot's log carries its own provenance, which is kept
    as recorded. Read leniently: a part that
    is missing, or of another type than the one named here, reads as None (or empty); ingest's
    validation (:mod:`cutlab.ingest.validate`) is what refuses a malformed record.

    Attributes:
        source: ``sim`` or ``real`` (None: not recorded).
        object: the object class.
        seed: the trial's seed (simulated trials; None for a real run).
        controller: the controller's name; ``controller_params``: its parameters (names as the
            controller's config, e.g. ``k_a`` in m/(s N)).
        run: a real run's id; ``provenance``: where a foreign log came from (source hash, name,
            topics, frames, ...).
        outcome: the rig's outcome metrics (:class:`cutlab.rig.runner.TrialOutcome` as JSON; empty
            for real runs).
        rig: the rig configuration the trial ran on (a table of :class:`cutlab.rig.config.RigConfig`).
        object_instance: the instance's parameters (class, jittered shape and material).
    """

    source: str | None
    object: str | None
    seed: int | None
    controller: str | None
    controller_params: Mapping[str, Any]
    run: str | None
    provenance: Mapping[str, Any]
    outcome: Mapping[str, Any]
    rig: Mapping[str, Any]
    object_instance: Mapping[str, Any]

    @classmethod
    def of(cls, metadata: Mapping[str, Any]) -> TrialInfo:
        """The typed view of a metadata record (as :func:`cutlab.logs.read_metadata` returns it)."""
        controller = metadata.get("controller")
        name = controller.get("name") if isinstance(controller, Mapping) else controller
        seed = metadata.get("seed")
        return cls(
            source=_text(metadata.get("source")),
            object=_text(metadata.get("object")),
            seed=seed if isinstance(seed, int) and not isinstance(seed, bool) else None,
            controller=_text(name),
            controller_params=_table(_table(controller).get("params")),
            run=_text(metadata.get("run")),
            provenance=_table(metadata.get("provenance")),
            outcome=_table(metadata.get("outcome")),
            rig=_table(metadata.get("rig")),
            object_instance=_table(metadata.get("object_instance")),
        )


@dataclass
class Plans:
    """The MPC's chosen plan at each planning step (``/cutlab/plan``).

    Attributes:
        t_ns: ``S`` int64 time of each plan (the trial's clock).
        positions: ``S x P x 3`` float64 predicted edge positions (m, world frame; NaN for a step
            that fell back).
        step_ns: time between predicted positions (ns): position ``i`` is for ``t + (i+1) step``.
    """

    t_ns: np.ndarray
    positions: np.ndarray
    step_ns: int


@dataclass
class TrialRecord:
    """One trial's signals.

    Attributes:
        t_ns: ``N`` int64, sample times in ns.
        position: ``N x 3`` float64, knife edge centre in the world frame (m).
        orientation: ``N x 4`` float64, knife orientation as a quaternion ``(x, y, z, w)``.
        force: ``N x 3`` float64, ``F_s`` (N): force of the environment on the knife, world frame,
            tared. Pressing down on an object gives ``+F_s,z``.
        torque: ``N x 3`` float64, wrist torque (N m), world frame, tared.
        reference_force: ``N x 3`` float64 ``F_r`` (N), or ``None`` when not logged.
        cmd_vel: ``N x 3`` float64 velocity command ``u`` (m/s), or ``None``.
        desired_position: ``N x 3`` float64 ``p_d`` (m), or ``None`` when no trajectory is followed.
        sim: simulator-only ground truth, name -> ``N`` or ``N x k`` float64 arrays (for example
            ``cut_depth`` in m); never a model input. Empty for real logs.
        metadata: JSON-serialisable trial metadata (object, controller, seed, rates, outcome, ...).
        aux: controller diagnostics on their own clock, name -> :class:`Series` of width 1 or 3
            (for example the MPC's per-step ``mpc_latency_s``, one sample per MPC step).
        plans: the MPC's chosen plans (:class:`Plans`), or None.
    """

    t_ns: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    reference_force: np.ndarray | None = None
    cmd_vel: np.ndarray | None = None
    desired_position: np.ndarray | None = None
    sim: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    aux: dict[str, Series] = field(default_factory=dict)
    plans: Plans | None = None

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def info(self) -> TrialInfo:
        """The typed view of :attr:`metadata`."""
        return TrialInfo.of(self.metadata)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample (s)."""
        if len(self) < 2:
            return 0.0
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9


#: Canonical roles of a trial log and the width of their values (see :class:`TrialLog`).
ROLE_WIDTHS: dict[str, int] = {
    "ee_pose": 7,  # position x, y, z (m), orientation quaternion x, y, z, w
    "wrench": 6,  # F_s x, y, z (N), torque x, y, z (N m)
    "reference_force": 3,  # F_r (N)
    "cmd_vel": 6,  # linear (m/s), angular (rad/s)
    "desired_pose": 7,  # p_d (m), orientation quaternion
}
#: Roles every stored trial has; the others are optional. A force-only trial (below) has the wrench.
REQUIRED_ROLES = ("wrench", "ee_pose")
#: The metadata key and value that mark a force-only trial: a log with a wrist wrench but no pose
#: (``cutlab ingest --force-only``). Still data for force models and for viewing; every command
#: that needs positions refuses it by name (:meth:`TrialLog.require_pose`).
POSE_KEY, POSE_NOT_RECORDED = "pose", "not recorded"


def required_roles(metadata: dict[str, Any]) -> tuple[str, ...]:
    """The roles a log with this metadata must have: a force-only one needs only the wrench."""
    return ("wrench",) if metadata.get(POSE_KEY) == POSE_NOT_RECORDED else REQUIRED_ROLES


@dataclass
class Series:
    """One signal on its own clock.

    Attributes:
        t_ns: ``N`` int64 sample times (ns), strictly increasing.
        values: ``N x k`` float64 values.
    """

    t_ns: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9 if len(self) > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        """Mean sample rate (Hz); 0 for fewer than two samples."""
        d = self.duration_s
        return (len(self) - 1) / d if d > 0 else 0.0


@dataclass
class TrialLog:
    """A trial as the store keeps it: each role on its own clock (real logs are unsynchronised).

    Attributes:
        series: role (a key of :data:`ROLE_WIDTHS`) -> :class:`Series` of that role's width.
        sim: simulator-only ground truth, name -> Series of width 1 or 3 (``/cutlab/sim/<name>``).
        aux: other recorded signals that are not canonical roles, name -> Series of width 1 or 3
            (``/cutlab/aux/<name>``; e.g. the desired sawing position of a real run).
        metadata: JSON-serialisable trial metadata (``cutlab.trial`` record).
        attachments: name -> (media type, bytes); e.g. the MJCF, or a foreign log's original files.
        plans: the MPC's chosen plans (``/cutlab/plan``), or None.
        frames: role -> the frame its messages were recorded in, where not ``world`` (a ROS 2 bag's
            ``base`` or ``ft_sensor``; ``""`` where its messages named none: unknown, kept so);
            the values are as recorded, no transform applied.
    """

    series: dict[str, Series]
    sim: dict[str, Series] = field(default_factory=dict)
    aux: dict[str, Series] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    attachments: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    plans: Plans | None = None
    frames: dict[str, str] = field(default_factory=dict)

    @property
    def info(self) -> TrialInfo:
        """The typed view of :attr:`metadata`."""
        return TrialInfo.of(self.metadata)

    @property
    def force_only(self) -> bool:
        """A wrench and no pose (:data:`POSE_NOT_RECORDED`)."""
        return self.metadata.get(POSE_KEY) == POSE_NOT_RECORDED

    def require_pose(self, name: str, needed_for: str) -> Series:
        """The ``ee_pose`` series, or the refusal of a force-only trial.

        Raises:
            InputError: ``"{name}: a force-only trial (no pose recorded): {needed_for} needs the
                knife's positions"``.
        """
        if "ee_pose" not in self.series:
            raise InputError(f"{name}: a force-only trial (no pose recorded): {needed_for} needs the "
                             "knife's positions")
        return self.series["ee_pose"]

    @property
    def duration_s(self) -> float:
        """Span of the required roles (s): from the earliest to the latest sample."""
        present = [self.series[r] for r in REQUIRED_ROLES if r in self.series and len(self.series[r])]
        if not present:
            return 0.0
        t0 = min(int(s.t_ns[0]) for s in present)
        t1 = max(int(s.t_ns[-1]) for s in present)
        return (t1 - t0) * 1e-9

    @property
    def samples(self) -> int:
        """Number of wrench samples (the sensor's clock)."""
        return len(self.series["wrench"]) if "wrench" in self.series else 0


def record_to_log(record: TrialRecord, mjcf: str | None = None) -> TrialLog:
    """The stored form of a rig trial: every role on the record's one clock."""
    t = record.t_ns
    series = {
        "ee_pose": Series(t, np.hstack([record.position, record.orientation])),
        "wrench": Series(t, np.hstack([record.force, record.torque])),
    }
    if record.reference_force is not None:
        series["reference_force"] = Series(t, record.reference_force)
    if record.cmd_vel is not None:
        series["cmd_vel"] = Series(t, np.hstack([record.cmd_vel, np.zeros_like(record.cmd_vel)]))
    if record.desired_position is not None:
        quat = np.tile([0.0, 0.0, 0.0, 1.0], (len(record), 1))
        series["desired_pose"] = Series(t, np.hstack([record.desired_position, quat]))
    sim = {k: Series(t, v.reshape(len(record), -1)) for k, v in record.sim.items()}
    attachments = {"rig.xml": ("application/xml", mjcf.encode())} if mjcf is not None else {}
    return TrialLog(series=series, sim=sim, aux=dict(record.aux), metadata=dict(record.metadata),
                    attachments=attachments, plans=record.plans)
