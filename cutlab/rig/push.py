"""The push: the MPC's model-free control with the same force budget.

After the MPC's start-up (:mod:`cutlab.rig.startup`, the same takeover rule), the reference force is
fixed by hand instead of planned: ``F_r,z`` at the force bound (pressing down, as hard as the MPC may)
and ``F_r,y`` a square wave of ``±saw_amplitude`` with ``saw_period`` (sawing), applied through the
same admittance law (:mod:`cutlab.rig.admittance`, the reference form). Whatever an MPC gains over
it at the same bound is what planning adds to pressing and sawing (docs/evaluation.md, "Controls").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cutlab.errors import InputError
from cutlab.rig import admittance
from cutlab.rig.interface import Action, Observation, TaskContext
from cutlab.rig.startup import Startup


@dataclass(frozen=True)
class PushConfig:
    """The push's parameters (tuned per campaign as the MPC is: ``k_a``, the wave's amplitude and period).

    Attributes:
        force_bound: N, the MPC's bound on |F_r| (Y and Z); ``F_r,z`` sits at it.
        saw_amplitude: N, the square wave's amplitude on Y (at most the bound).
        saw_period: s, the wave's full period (out and back).
        k_a: m/(s N), compliance of the admittance law on Y and Z.
        kp_x: 1/s, X set-point stiffness.
        block, contact_force, touch_force: the start-up's takeover rule, as the MPC's (the block: the
            MPC's ``M``).
    """

    force_bound: float = 8.0
    saw_amplitude: float = 8.0
    saw_period: float = 1.0
    k_a: float = admittance.K_A
    kp_x: float = admittance.KP_X
    block: int = 10
    contact_force: float = 0.5
    touch_force: float = 0.1

    def validate(self) -> PushConfig:
        for key in ("force_bound", "saw_period", "k_a", "contact_force", "touch_force"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"push.{key} = {v!r}: must be a positive number")
        if not 0.0 <= self.saw_amplitude <= self.force_bound:
            raise InputError(f"push.saw_amplitude = {self.saw_amplitude!r}: must lie in [0, force_bound]")
        if self.block < 1:
            raise InputError(f"push.block = {self.block}: must be at least 1")
        return self


class PushController:
    """The push (module docstring); the controller interface of :mod:`cutlab.rig.interface`."""

    name = "push"

    def __init__(self, config: PushConfig | None = None):
        self.config = c = (config or PushConfig()).validate()
        self.startup = Startup(c.block, c.contact_force, c.touch_force)
        self.takeover_index: int | None = None

    def start_offset(self) -> np.ndarray:
        return self.startup.start_offset()

    def params(self) -> dict[str, Any]:
        return dataclasses.asdict(self.config)

    def reset(self, obs: Observation, context: TaskContext) -> None:
        self.startup.reset(obs, context)
        self.x0 = float(obs.position[0])
        self.dt = context.control_dt
        self.k = 0
        self.takeover_index = None
        self.control_index: int | None = None  # the step the push took over at (None: never)

    def act(self, obs: Observation) -> Action:
        c = self.config
        k, self.k = self.k, self.k + 1
        if self.takeover_index is None:
            if not self.startup.step(k, obs):
                return self.startup.act(obs)
            self.takeover_index, self.control_index = self.startup.takeover_index, k
        # The wave starts at the takeover, pushing +Y first; its half period in whole control steps.
        half = max(1, round(0.5 * c.saw_period / self.dt))
        sign = 1.0 if ((k - self.takeover_index) // half) % 2 == 0 else -1.0
        f_r = np.array([0.0, sign * c.saw_amplitude, c.force_bound])
        return admittance.reference_action(obs, f_r, self.x0, c.k_a, c.kp_x)
