"""A collection policy in the MPC's own action space: bounded random reference-force sequences.

The fixed-trajectory controller's data shows the model what a sawing trajectory does; the MPC,
though, acts by choosing a reference force ``F_r`` (Y, Z) per block and applying it through the
admittance law ``u = K_a (F_s − F_r)``. This controller does the same with ``F_r`` drawn, so that
the model sees the consequences of the actions it will be asked to rank: like the MPC it starts
with the data-collection controller until contact (``|F_s|`` above ``contact_force``), then, per
block of ``block_steps`` control steps, applies a sequence of segments, each
``segment_min``–``segment_max`` s long, of one of these shapes:

- ``hold``: constant forces (Y uniform in ±``force_bound``, Z in ``z_range``);
- ``ramp``: linear, per block, from the previous segment's forces to new ones;
- ``saw``: a square wave on Y of amplitude 0.2–1 × ``force_bound`` and period ``period_range``
  (s, whole blocks) about a held Z (the sawing the MPC must learn to choose);
- ``pause``: ``F_r = clip(F_s, ±force_bound)``, so ``u = 0`` on Y and Z unless the measured force
  exceeds the bound (the MPC's own fallback): the blade rests, and the next segment shows what
  frees it.

Every value is within the bounds (``|F_r,y| <= force_bound``, ``F_r,z`` in ``z_range`` ⊂
``±force_bound``) and the sequence follows ``seed`` alone; the trial's metadata records the
configuration (``controller.params``) and the log the applied ``F_r``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cutlab.errors import InputError
from cutlab.rig import admittance
from cutlab.rig.controllers import FixedTrajectoryConfig, FixedTrajectoryController
from cutlab.rig.interface import Action, Observation, TaskContext

SHAPES = ("hold", "ramp", "saw", "pause")


@dataclass(frozen=True)
class ReferenceForceConfig:
    """The random reference-force policy (module docstring).

    Attributes:
        k_a: m/(s N), compliance of the admittance law on Y and Z (and of the start-up).
        kp_x: 1/s, X set-point stiffness.
        force_bound: N, the MPC's bound on |F_r| (Y and Z).
        z_range: N, the range F_r,z is drawn from (positive presses down).
        block_steps: control steps per block: F_r changes only at block boundaries, as the MPC's.
        segment_min / segment_max: s, a segment's duration.
        period_range: s, the sawing wave's period.
        weights: relative frequencies of hold, ramp, saw and pause.
        contact_force: N, |F_s| at which the policy takes over from the start-up.
        seed: draws the sequence (collect sets one per trial).
    """

    k_a: float = admittance.K_A
    kp_x: float = admittance.KP_X
    force_bound: float = 8.0
    z_range: tuple[float, float] = (-2.0, 8.0)
    block_steps: int = 10
    segment_min: float = 0.3
    segment_max: float = 2.0
    period_range: tuple[float, float] = (0.2, 2.6)
    weights: tuple[float, float, float, float] = (0.3, 0.2, 0.35, 0.15)
    contact_force: float = 0.5
    seed: int = 0

    def validate(self) -> ReferenceForceConfig:
        def bad(key: str, problem: str) -> InputError:
            return InputError(f"controller.{key}: {problem}")

        if not (self.k_a > 0 and self.force_bound > 0 and self.contact_force > 0):
            raise bad("k_a", "k_a, force_bound and contact_force must be positive")
        lo, hi = self.z_range
        if not -self.force_bound <= lo <= hi <= self.force_bound:
            raise bad("z_range", f"{list(self.z_range)} must lie within ±force_bound "
                                 f"({self.force_bound:g} N)")
        if self.block_steps < 1:
            raise bad("block_steps", "must be at least 1")
        if not 0 < self.segment_min <= self.segment_max:
            raise bad("segment_min", "expected 0 < segment_min <= segment_max")
        if not 0 < self.period_range[0] <= self.period_range[1]:
            raise bad("period_range", "expected 0 < low <= high")
        if len(self.weights) != len(SHAPES) or min(self.weights) < 0 or sum(self.weights) <= 0:
            raise bad("weights", f"expected {len(SHAPES)} non-negative weights ({', '.join(SHAPES)})")
        return self


@dataclass(frozen=True)
class Segment:
    """One segment of the sequence, in blocks: its shape, length, and the forces it moves between
    (Y, Z; N); ``period`` is the sawing wave's (blocks), ``amplitude`` its Y amplitude (N)."""

    shape: str
    blocks: int
    start: tuple[float, float]
    end: tuple[float, float]
    period: int = 0
    amplitude: float = 0.0

    def force(self, i: int) -> tuple[float, float] | None:
        """(F_r,y, F_r,z) in the segment's block ``i``; None for a pause (F_r = F_s)."""
        if self.shape == "pause":
            return None
        if self.shape == "hold":
            return self.end
        if self.shape == "ramp":
            w = (i + 1) / self.blocks
            return (self.start[0] + w * (self.end[0] - self.start[0]),
                    self.start[1] + w * (self.end[1] - self.start[1]))
        half = max(1, self.period // 2)
        sign = 1.0 if (i // half) % 2 == 0 else -1.0
        return (self.end[0] + sign * self.amplitude, self.end[1])


def draw_segments(cfg: ReferenceForceConfig, rng: np.random.Generator, seconds: float,
                  block_s: float) -> list[Segment]:
    """Segments covering at least ``seconds``, for blocks of ``block_s`` seconds."""
    b = cfg.force_bound
    p = np.asarray(cfg.weights, dtype=float) / sum(cfg.weights)
    out: list[Segment] = []
    prev = (0.0, 0.5 * (cfg.z_range[0] + cfg.z_range[1]))
    covered = 0.0
    while covered < seconds:
        shape = SHAPES[int(rng.choice(len(SHAPES), p=p))]
        blocks = max(1, round(rng.uniform(cfg.segment_min, cfg.segment_max) / block_s))
        target = (float(rng.uniform(-b, b)), float(rng.uniform(*cfg.z_range)))
        period, amplitude = 0, 0.0
        if shape == "saw":
            period = max(2, round(rng.uniform(*cfg.period_range) / block_s))
            amplitude = float(rng.uniform(0.2, 1.0)) * b
            # The wave's centre keeps it within the bound: |centre| + amplitude <= bound.
            target = (float(rng.uniform(-1.0, 1.0)) * (b - amplitude), target[1])
        out.append(Segment(shape, blocks, prev, target, period, amplitude))
        if shape != "pause":
            prev = target
        covered += blocks * block_s
    return out


class ReferenceForceController:
    """Random bounded reference forces through the admittance law, after a fixed-trajectory start."""

    name = "reference"

    def __init__(self, config: ReferenceForceConfig | None = None):
        self.config = c = (config or ReferenceForceConfig()).validate()
        self.startup = FixedTrajectoryController(FixedTrajectoryConfig(k_a=c.k_a))
        self.segments: list[Segment] = []
        self._blocks: list[tuple[float, float] | None] = []

    def start_offset(self) -> np.ndarray:
        return self.startup.start_offset()

    def params(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self.config).items()}

    def reset(self, obs: Observation, context: TaskContext) -> None:
        c = self.config
        self.startup.reset(obs, context)
        self.x0 = float(obs.position[0])
        self.takeover: int | None = None
        self.k = 0
        # Enough blocks for any trial (the sequence depends on the seed alone, not the length).
        self.segments = draw_segments(c, np.random.default_rng([c.seed, 7]), 120.0,
                                      c.block_steps * context.control_dt)
        self._blocks = [s.force(i) for s in self.segments for i in range(s.blocks)]

    def act(self, obs: Observation) -> Action:
        c = self.config
        k, self.k = self.k, self.k + 1
        if self.takeover is None:
            if float(np.linalg.norm(obs.force)) <= c.contact_force:
                return self.startup.act(obs)
            self.takeover = k
        block = (k - self.takeover) // c.block_steps
        f = self._blocks[min(block, len(self._blocks) - 1)]
        f_r = np.zeros(3)
        if f is None:  # pause: the arm rests on Y and Z (within the bound)
            f_r[1:] = np.clip(obs.force[1:], -c.force_bound, c.force_bound)
        else:
            f_r[1], f_r[2] = f
        action = admittance.reference_action(obs, f_r, self.x0, c.k_a, c.kp_x)
        if not math.isfinite(action.cmd_vel[1] + action.cmd_vel[2]):
            action.cmd_vel[1:] = 0.0
        return action
