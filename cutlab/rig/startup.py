"""The start-up before a planner takes over, as the paper's: the data-collection controller (the fixed
trajectory, its default gains) moves the knife until it is in contact and one full block has been
measured since; then the MPC (or a model-free control of it) takes over.

Contact is detected from the measured force alone, never from the class's nominal geometry (an
instance larger than nominal must not wait under the start-up controller): the knife is in contact
once ``|F_s|`` exceeds ``contact_force``, or once the force averaged over the last block exceeds
``touch_force`` (it touched). The rig's sensor noise (0.05 N a sample) averages to 0.016 N over a
block of 10 samples and its drift adds at most ~0.03 N over a trial, so 0.1 N is well above free
air (its largest block mean over the built-in classes' first seconds is 0.08 N), while the classes
press more than that within 0.1-0.3 s of touching, long before a soft class reaches 0.5 N
(docs/mpc.md, "Taking over at contact").
"""

from __future__ import annotations

import math

import numpy as np

from cutlab.rig.controllers import FixedTrajectoryConfig, FixedTrajectoryController
from cutlab.rig.interface import Action, Observation, TaskContext


class Startup:
    """The start-up controller and the takeover rule (module docstring).

    Args:
        block: samples per block (the planner's ``M``); the takeover comes once a whole block has
            been measured since contact.
        contact_force: N, ``|F_s|`` that is contact at once.
        touch_force: N, ``|mean F_s|`` over the last block that is contact too (a touch).
        config: the start-up controller's parameters (default: data collection's).
    """

    def __init__(self, block: int, contact_force: float, touch_force: float,
                 config: FixedTrajectoryConfig | None = None):
        self.block, self.contact_force, self.touch_force = block, contact_force, touch_force
        self.controller = FixedTrajectoryController(config)

    def reset(self, obs: Observation, context: TaskContext) -> None:
        self.controller.reset(obs, context)
        self._forces = np.zeros((self.block, 3))  # the last block's forces, a ring
        self._seen = 0
        #: The step of contact and of the takeover (None: not yet).
        self.contact_index: int | None = None
        self.takeover_index: int | None = None

    def step(self, k: int, obs: Observation) -> bool:
        """Account for observation ``k`` (the trial's ``k``-th control step); True once taken over:
        ``takeover_index`` is then the first sample of the block measured since contact."""
        if self.takeover_index is not None:
            return True
        force = np.asarray(obs.force, dtype=float)
        self._forces[self._seen % self.block] = force
        self._seen += 1
        if self.contact_index is None:
            pressed = float(np.linalg.norm(force)) > self.contact_force
            mean = self._forces.mean(axis=0)
            touched = self._seen >= self.block and math.sqrt(float(mean @ mean)) > self.touch_force
            if pressed or touched:
                self.contact_index = k
        # Take over once a full block has been measured since contact (and a recurrent model can be
        # fed whole blocks aligned with the takeover).
        if self.contact_index is not None and k - self.contact_index + 1 >= self.block:
            self.takeover_index = k + 1 - self.block
            return True
        return False

    def act(self, obs: Observation) -> Action:
        """The start-up controller's action."""
        return self.controller.act(obs)

    def start_offset(self) -> np.ndarray:
        return self.controller.start_offset()
