"""The controller interface of the rig: what a controller sees, what it returns, what it may know.

A controller is reset once with the first observation and the task's context, then asked for one
:class:`Action` per control step (docs/architecture.md, "Extension points": a new controller).
The velocity-controlled arm takes ``u``; ``F_r`` and ``p_d`` are logged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Observation:
    """What the controller sees at a control step.

    Attributes:
        t: time since the trial's start (s).
        position: knife edge centre, world (m), 3.
        force: ``F_s`` (N), tared, world, 3.
        torque: wrist torque (N m), 3.
    """

    t: float
    position: np.ndarray
    force: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True)
class Action:
    """One control step's output: ``u`` (m/s, 3), ``F_r`` (N, 3), and ``p_d`` (m, 3) or None."""

    cmd_vel: np.ndarray
    reference_force: np.ndarray
    desired_position: np.ndarray | None = None


@dataclass(frozen=True)
class TaskContext:
    """What a controller may know about the task (not the object's hidden parameters).

    Attributes:
        table_height: world z of the table (m).
        saw_centre_y: nominal Y of the object's centre (m), the sawing centre.
        object_top: nominal z of the object's top (m).
        control_dt: control period (s).
    """

    table_height: float
    saw_centre_y: float
    object_top: float
    control_dt: float


class Controller(Protocol):
    """The controller interface shared by the fixed-trajectory controller and the MPC."""

    name: str

    def start_offset(self) -> np.ndarray:
        """Where the edge starts relative to (saw centre, object top + clearance), m, 3."""
        ...

    def params(self) -> dict[str, Any]:
        """The controller's parameters, for the trial's metadata."""
        ...

    def reset(self, obs: Observation, context: TaskContext) -> None: ...

    def act(self, obs: Observation) -> Action: ...
