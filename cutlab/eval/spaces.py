"""What the tuner searches: each tuned controller's parameters and their ranges.

The ranges are what the rig's arm can follow, not what a first guess suggests (docs/evaluation.md,
"Tuning"): compliance ``K_a`` from 0.0005 m/(s N) to 0.04, where the 100 Hz admittance loop against
the holder's 2500 N/m reaches ``K_a k T = 1`` and turns unstable (docs/rig.md); the baseline's
commanded descent ``z_decrement / stroke_duration`` up to 0.2 m/s, about the arm's 0.25 m/s speed
limit; its stiffness ``K_p`` from 0.1 to 10 1/s around the 1 1/s the real runs used. A draw is
log-uniform for scale parameters, uniform otherwise; a categorical parameter draws one of its
choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cutlab.config import with_overrides


@dataclass(frozen=True)
class Param:
    """One tuned parameter.

    Attributes:
        key: its name in the tuning documents (``k_a``, ``weights.c_saw``, ``kp``).
        low, high: its range (a number parameter).
        log: drawn log-uniform (and at-bound checks measured on the log scale).
        choices: a categorical parameter's values instead of a range.
        targets: the config fields it sets (default: ``key``); ``kp`` sets ``kp_y`` and ``kp_z``.
    """

    key: str
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    choices: tuple[str, ...] = ()
    targets: tuple[str, ...] = ()

    @property
    def fields(self) -> tuple[str, ...]:
        return self.targets or (self.key,)

    def draw(self, rng: np.random.Generator) -> Any:
        """A random value (the random search's and successive halving's candidates)."""
        if self.choices:
            return self.choices[0] if rng.random() < 0.5 else self.choices[1]  # as the first searches drew
        u = rng.random()
        if self.log:
            return float(math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low))))
        return self.low + u * (self.high - self.low)

    def suggest(self, trial: Any) -> Any:
        """A value from an optuna trial (TPE's candidates)."""
        if self.choices:
            return trial.suggest_categorical(self.key, list(self.choices))
        return trial.suggest_float(self.key, self.low, self.high, log=self.log)

    def position(self, value: Any) -> float | None:
        """Where ``value`` lies in the range, 0 at ``low`` to 1 at ``high`` (None: categorical)."""
        if self.choices:
            return None
        if self.log:
            return (math.log(value) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (value - self.low) / (self.high - self.low)


@dataclass(frozen=True)
class Space:
    """A controller's tuned parameters."""

    params: tuple[Param, ...]

    def apply(self, base: Any, values: dict[str, Any]) -> Any:
        """``base`` (a config dataclass) with ``values`` (by parameter key) set on their fields."""
        return with_overrides(base, {f: values[p.key] for p in self.params for f in p.fields}, "tuning")

    def values_of(self, config: Any) -> dict[str, Any]:
        """The parameters' values in ``config`` (a parameter of several fields: its first field's)."""
        out = {}
        for p in self.params:
            node = config
            for part in p.fields[0].split("."):
                node = getattr(node, part)
            out[p.key] = node
        return out

    def param_keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.params)

    def without(self, keys: tuple[str, ...]) -> Space:
        """This space less the parameters named in ``keys`` (those not in it are ignored)."""
        return Space(tuple(p for p in self.params if p.key not in keys))

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        return {p.key: p.draw(rng) for p in self.params}

    def at_bounds(self, values: dict[str, Any], within: float = 0.05) -> tuple[str, ...]:
        """The parameters whose value lies within ``within`` of its range's width from a bound
        (``k_a=low``, ``weights.c_v=high``): a search that wants to go further than its box."""
        out = []
        for p in self.params:
            at = p.position(values[p.key])
            if at is None:
                continue
            if at <= within:
                out.append(f"{p.key}=low")
            elif at >= 1.0 - within:
                out.append(f"{p.key}=high")
        return tuple(out)


#: K_a from slow (0.0005 m/(s N)) to the admittance loop's stability limit against the holder.
_K_A = Param("k_a", 0.0005, 0.04, log=True)

BASELINE_SPACE = Space((
    _K_A,
    Param("kp", 0.1, 10.0, log=True, targets=("kp_y", "kp_z")),  # 1/s, stiffness on Y and Z
    Param("stroke_duration", 0.5, 4.0),  # s
    Param("sawing_range", 0.01, 0.08),  # m
    Param("z_decrement", 0.002, 0.1, log=True),  # m per stroke: descent up to 0.2 m/s
    Param("overshoot", 0.0, 0.04),  # m below the table: the final press
    Param("descent", choices=("stepped", "steady")),
))

MPC_SPACE = Space((
    _K_A,
    Param("weights.c_terminal", 0.01, 1000.0, log=True),
    Param("weights.c_saw", 0.001, 100.0, log=True),
    Param("weights.c_v", 1e-5, 1.0, log=True),
))


def push_space(force_bound: float) -> Space:
    """The push's: its gain, and its sawing wave's amplitude (up to the bound) and period."""
    return Space((_K_A, Param("saw_amplitude", 0.0, force_bound), Param("saw_period", 0.2, 4.0, log=True)))
