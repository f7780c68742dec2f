"""Sampling optimizers over per-block reference-force sequences ``u`` (H_b, 2) within ``±bound`` N.

Every optimizer draws at most ``samples`` candidates per solve, all scored in batches by one
``evaluate(u)`` call per batch (``u`` (n, H_b, 2) -> costs (n,)), so that at equal ``samples`` they
cost the same model evaluations:

- :class:`Shooting` — the paper's method: ``samples`` forces uniform in the box, each held
  constant over the horizon; the best is applied. With ``saw_fraction`` > 0 that share of the
  candidates are sawing-shaped instead (a square wave on Y about zero: amplitude uniform in
  ``(0, bound]``, a half-period of 1 to ``H_b - 1`` blocks, either sign first; Z held), at the same
  budget: constant forces cannot express a stroke that frees a resting blade.
- :class:`CEM` — cross-entropy method over per-block sequences: ``iterations`` rounds of
  ``samples / iterations`` Gaussian candidates clipped to the box, refit to the elite.
- :class:`MPPI` — model-predictive path integral: one batch of Gaussian perturbations of the
  nominal sequence, averaged with weights ``exp(-(C - C_min) / λ)``.

CEM and MPPI warm-start from the previous solution shifted by one block (the last block repeated).
Non-finite costs (a NaN from the model) never win: they are treated as infinitely bad, and a solve
in which no candidate is finite returns ``finite=False`` for the caller's fallback.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch

from cutlab.config import ConfigError
from cutlab.errors import InputError

Evaluate = Callable[[torch.Tensor], torch.Tensor]


@dataclass
class Solution:
    """A solve's result.

    Attributes:
        u: the chosen sequence (H_b, 2), N, within the bounds.
        cost: its cost (inf if unknown or non-finite).
        index: the row of the last ``evaluate`` batch that holds ``u`` (its prediction can be reused),
            or None when ``u`` was not evaluated as such (MPPI's weighted mean).
        finite: False when no candidate had a finite cost.
    """

    u: torch.Tensor
    cost: float
    index: int | None
    finite: bool = True


def _finite_costs(c: torch.Tensor) -> torch.Tensor:
    return torch.where(torch.isfinite(c), c, torch.full_like(c, float("inf")))


def sawing_candidates(n: int, horizon: int, bound: float, generator: torch.Generator) -> torch.Tensor:
    """``n`` sawing-shaped sequences (n, H_b, 2) within ``±bound``: Y a square wave about zero
    (amplitude uniform in (0, bound], half-period 1..H_b - 1 blocks so that it turns within the
    horizon, sign of the first half random), Z uniform in the box and held."""
    amp = (1.0 - torch.rand(n, generator=generator)) * bound
    half = torch.randint(1, max(2, horizon), (n,), generator=generator)
    sign = torch.where(torch.rand(n, generator=generator) < 0.5, -1.0, 1.0)
    blocks = torch.arange(horizon)
    wave = torch.where((blocks[None, :] // half[:, None]) % 2 == 0, 1.0, -1.0)
    z = (torch.rand(n, 1, generator=generator) * 2.0 - 1.0) * bound
    return torch.stack([(sign * amp)[:, None] * wave, z.expand(n, horizon)], dim=2)


class Shooting:
    """Uniform constant-force candidates (the paper's shooting method), a ``saw_fraction`` of them
    sawing-shaped instead."""

    def __init__(self, samples: int, horizon: int, bound: float, generator: torch.Generator,
                 saw_fraction: float = 0.0):
        self.samples, self.horizon, self.bound, self.gen = samples, horizon, bound, generator
        self.n_saw = min(samples - 1, round(saw_fraction * samples)) if saw_fraction > 0 else 0

    def reset(self) -> None:
        pass

    def solve(self, evaluate: Evaluate) -> Solution:
        n_const = self.samples - self.n_saw
        f = (torch.rand(n_const, 1, 2, generator=self.gen) * 2.0 - 1.0) * self.bound
        u = f.expand(n_const, self.horizon, 2)
        if self.n_saw:
            u = torch.cat([u, sawing_candidates(self.n_saw, self.horizon, self.bound, self.gen)])
        c = _finite_costs(evaluate(u))
        i = int(torch.argmin(c))
        return Solution(u[i].clone(), float(c[i]), i, bool(torch.isfinite(c[i])))


class _WarmStarted:
    """Nominal sequence kept between solves and shifted by one block each time."""

    def __init__(self, samples: int, horizon: int, bound: float, generator: torch.Generator,
                 init_std: float):
        self.samples, self.horizon, self.bound, self.gen = samples, horizon, bound, generator
        self.init_std = init_std
        self.mean = torch.zeros(horizon, 2)

    def reset(self) -> None:
        self.mean = torch.zeros(self.horizon, 2)

    def _shifted(self) -> torch.Tensor:
        return torch.cat([self.mean[1:], self.mean[-1:]], dim=0)

    def _gaussian(self, n: int, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
        eps = torch.randn(n, self.horizon, 2, generator=self.gen)
        return (mean + std * eps).clamp(-self.bound, self.bound)


class CEM(_WarmStarted):
    """Cross-entropy method; the current mean is candidate 0 of every batch."""

    def __init__(self, samples: int, horizon: int, bound: float, generator: torch.Generator,
                 iterations: int = 4, elite_fraction: float = 0.2, init_std: float = 4.0,
                 min_std: float = 0.3):
        super().__init__(samples, horizon, bound, generator, init_std)
        self.iterations = max(1, min(iterations, samples))
        self.elite_fraction, self.min_std = elite_fraction, min_std
        self.std = torch.full((horizon, 2), init_std)

    def reset(self) -> None:
        super().reset()
        self.std = torch.full((self.horizon, 2), self.init_std)

    def solve(self, evaluate: Evaluate) -> Solution:
        mean = self._shifted()
        # The spread is warm-started too (shifted; the new last block starts wide), so that a
        # plan keeps being refined across MPC steps rather than re-searched from scratch.
        std = torch.cat([self.std[1:], torch.full((1, 2), self.init_std)], dim=0).clamp_min(self.min_std)
        per = self.samples // self.iterations
        sizes = [per] * self.iterations
        sizes[-1] += self.samples - per * self.iterations
        best_u, best_c, best_it, best_i = mean, float("inf"), -1, None
        for it, n in enumerate(sizes):
            u = self._gaussian(n, mean, std)
            u[0] = best_u  # the best so far competes, so refinement is never lost to sampling
            c = _finite_costs(evaluate(u))
            n_elite = max(2, round(self.elite_fraction * n))
            order = torch.argsort(c)
            if float(c[order[0]]) < best_c:
                best_c, best_u, best_it, best_i = float(c[order[0]]), u[order[0]].clone(), it, int(order[0])
            elif it == len(sizes) - 1:
                best_it, best_i = it, 0  # candidate 0 of the last batch is the best so far
            if torch.isfinite(c[order[n_elite - 1]]):
                elite = u[order[:n_elite]]
                mean = elite.mean(dim=0)
                std = elite.std(dim=0).clamp_min(self.min_std)
        finite = best_c < float("inf")
        if finite:
            self.mean, self.std = best_u, std
        else:
            self.reset()
        index = best_i if best_it == len(sizes) - 1 else None
        return Solution(best_u, best_c, index, finite)


class MPPI(_WarmStarted):
    """MPPI with Gaussian exploration ``sigma`` (N) and temperature ``lam`` (cost units); the
    nominal sequence is candidate 0 so that a good plan is never lost to sampling noise."""

    def __init__(self, samples: int, horizon: int, bound: float, generator: torch.Generator,
                 sigma: float = 2.0, lam: float = 0.1, iterations: int = 1):
        super().__init__(samples, horizon, bound, generator, sigma)
        self.lam = lam
        self.iterations = max(1, min(iterations, samples))

    def solve(self, evaluate: Evaluate) -> Solution:
        mean = self._shifted()
        std = torch.full_like(mean, self.init_std)
        per = self.samples // self.iterations
        finite_any = False
        for it in range(self.iterations):
            n = per if it < self.iterations - 1 else self.samples - per * (self.iterations - 1)
            u = self._gaussian(n, mean, std)
            u[0] = mean
            c = _finite_costs(evaluate(u))
            c_min = torch.min(c)
            if not torch.isfinite(c_min):
                continue
            finite_any = True
            # The temperature is relative to the batch's cost spread, so one λ serves costs of any scale.
            spread = (torch.median(c[torch.isfinite(c)]) - c_min).clamp_min(1e-9)
            w = torch.softmax(-(c - c_min) / (self.lam * spread), dim=0)
            w = torch.nan_to_num(w, nan=0.0)
            mean = (w[:, None, None] * u).sum(dim=0).clamp(-self.bound, self.bound)
        self.mean = mean if finite_any else torch.zeros_like(mean)
        return Solution(self.mean.clone(), float("inf"), None, finite_any)


# -- the registry: one typed config per optimizer ------------------------------------------------

Optimizer = Shooting | CEM | MPPI
_REGISTRY: dict[str, type[OptimizerConfig]] = {}


def register(cls: type[OptimizerConfig]) -> type[OptimizerConfig]:
    """Class decorator: make an optimizer's config known by its ``name`` (docs/architecture.md,
    "Extension points": a new optimizer is a config with ``build`` and one ``@register``)."""
    name = cls.__dataclass_fields__["name"].default
    if name in _REGISTRY:
        raise ValueError(f"optimizer {name!r} registered twice")
    _REGISTRY[name] = cls
    return cls


def optimizer_names() -> tuple[str, ...]:
    """The registered optimizers, in registration order (the paper's shooting first)."""
    return tuple(_REGISTRY)


@dataclass(frozen=True)
class OptimizerConfig:
    """The settings of one optimizer; ``name`` says which (the registry's key, written with the
    settings). A table names its optimizer: ``"cem"`` (its defaults) or ``{"name": "cem",
    "iterations": 6}``; settings without a name are the paper's shooting's."""

    name: str = field(default="", init=False)

    def build(self, samples: int, horizon: int, bound: float, generator: torch.Generator) -> Optimizer:
        """The optimizer: ``samples`` candidates per solve over ``horizon`` blocks within ``±bound`` N."""
        raise NotImplementedError

    def validate(self) -> OptimizerConfig:
        return self

    @classmethod
    def subclass_for(cls, value: Any, key: str) -> tuple[type[OptimizerConfig], dict[str, Any]]:
        """(the config class, its settings) of a table or a bare name (:func:`cutlab.config.coerce`)."""
        table = {"name": value} if isinstance(value, str) else dict(value)
        name = table.pop("name", "shooting")  # settings alone: the paper's optimizer's
        if name not in _REGISTRY:
            raise ConfigError(f"{key}.name" if not isinstance(value, str) else key,
                              f" = {name!r}: expected one of {', '.join(_REGISTRY)}")
        return _REGISTRY[name], table


def _check_positive(where: str, cfg: OptimizerConfig, *keys: str) -> None:
    for key in keys:
        v = getattr(cfg, key)
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise InputError(f"{where}.{key} = {v!r}: must be a positive number")


@register
@dataclass(frozen=True)
class ShootingConfig(OptimizerConfig):
    """The paper's shooting: uniform constant forces; ``saw_fraction`` of them sawing-shaped instead
    (0: the paper's)."""

    name: str = field(default="shooting", init=False)
    saw_fraction: float = 0.0

    def build(self, samples: int, horizon: int, bound: float, generator: torch.Generator) -> Shooting:
        return Shooting(samples, horizon, bound, generator, saw_fraction=self.saw_fraction)

    def validate(self) -> ShootingConfig:
        if not 0.0 <= self.saw_fraction < 1.0:
            raise InputError(f"mpc.optimizer.saw_fraction = {self.saw_fraction!r}: must lie in [0, 1)")
        return self


@register
@dataclass(frozen=True)
class CemConfig(OptimizerConfig):
    """Cross-entropy method: ``iterations`` rounds, refit to the ``elite_fraction``, initial spread
    ``init_std`` (N)."""

    name: str = field(default="cem", init=False)
    iterations: int = 4
    elite_fraction: float = 0.2
    init_std: float = 4.0  # N

    def build(self, samples: int, horizon: int, bound: float, generator: torch.Generator) -> CEM:
        return CEM(samples, horizon, bound, generator, iterations=self.iterations,
                   elite_fraction=self.elite_fraction, init_std=self.init_std)

    def validate(self) -> CemConfig:
        _check_positive("mpc.optimizer", self, "iterations", "init_std")
        if not 0 < self.elite_fraction <= 1:
            raise InputError("mpc.optimizer.elite_fraction: must lie in (0, 1]")
        return self


@register
@dataclass(frozen=True)
class MppiConfig(OptimizerConfig):
    """MPPI: Gaussian exploration ``sigma`` (N), temperature ``lam`` relative to the batch's cost
    spread, ``iterations`` batches."""

    name: str = field(default="mppi", init=False)
    sigma: float = 2.0  # N
    lam: float = 0.1
    iterations: int = 1

    def build(self, samples: int, horizon: int, bound: float, generator: torch.Generator) -> MPPI:
        return MPPI(samples, horizon, bound, generator, sigma=self.sigma, lam=self.lam,
                    iterations=self.iterations)

    def validate(self) -> MppiConfig:
        _check_positive("mpc.optimizer", self, "sigma", "lam", "iterations")
        return self


def controller_name(optimizer: str) -> str:
    """The campaign controller of an optimizer's MPC: ``mpc`` for the paper's shooting, else
    ``mpc-<optimizer>``."""
    return "mpc" if optimizer == "shooting" else f"mpc-{optimizer}"


def optimizer_config(name: str) -> OptimizerConfig:
    """The default settings of the optimizer ``name``."""
    cls, _ = OptimizerConfig.subclass_for(name, "mpc.optimizer")
    return cls()
