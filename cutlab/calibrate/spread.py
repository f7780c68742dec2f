"""The spread of a fit: which parameters fit within the runs' own variability.

One fit gives one optimum; a different draw of real runs of the same class would give another.
The spread is estimated by the bootstrap over runs (Efron 1979) on the fit's archive: resample the
fit runs of each class with replacement, and take the archived point that minimises the
resampled objective (mean per-run loss plus the same prior). The members of that ensemble are
parameter vectors the data cannot tell apart; their 5th-95th percentiles give each parameter's
range, and the members themselves are what a calibrated class draws its instances from.
No rig evaluation is added: the archive already holds every point's per-run losses. Its limit:
the archive is dense only where CMA-ES searched, so directions the search left early are
represented by fewer points (the spread there is a lower bound).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from cutlab.calibrate.fit import RIG_FACTORS, FitResult, Problem

#: Bootstrap resamples (members of the ensemble).
RESAMPLES = 32


@dataclass(frozen=True)
class ParameterSpread:
    """One parameter's multiplier: the best fit and the ensemble's 5th, 50th and 95th percentiles."""

    best: float
    p05: float
    p50: float
    p95: float


@dataclass(frozen=True)
class Ensemble:
    """The bootstrap ensemble of a fit.

    Attributes:
        members: log-multipliers of the ensemble members, ``RESAMPLES x len(names)``.
        spread: per parameter name.
    """

    names: tuple[str, ...]
    members: np.ndarray
    spread: dict[str, ParameterSpread]

    def class_samples(self, problem: Problem, best: np.ndarray, name: str
                      ) -> tuple[tuple[str, ...], list[list[float]]]:
        """Each member as log-multipliers of class ``name``'s fitted values: the member's class
        factors minus the best ones, plus the member's rig-wide deviations on the quantities they
        multiply (toughness of every layer, face pressure, both friction coefficients)."""
        cls = problem.classes[name].prior
        params = cls.material_parameters()
        idx = [self.names.index(f"{name}.{p}") for p in params]
        rig_dev = {k: (self.members[:, self.names.index(f"rig.{k}")] - best[self.names.index(f"rig.{k}")])
                   if k in problem.rig_factors else np.zeros(len(self.members)) for k in RIG_FACTORS}
        out = self.members[:, idx] - best[idx]
        for j, p in enumerate(params):
            if p.startswith("toughness."):
                out[:, j] += rig_dev["toughness_scale"]
            elif p == "face_pressure":
                out[:, j] += rig_dev["face_pressure_scale"]
            elif p in ("static_friction", "kinetic_friction"):
                out[:, j] += rig_dev["friction_scale"]
        return params, [[round(float(v), 6) for v in row] for row in out]


def bootstrap(fit: FitResult, problem: Problem, seed: int, resamples: int = RESAMPLES) -> Ensemble:
    """The bootstrap ensemble of ``fit`` over its archive (see the module docstring)."""
    rng = np.random.default_rng([seed, 0xB007])
    runs_per_class = [len(cr.runs) for cr in problem.classes.values()]
    starts = np.cumsum([0, *runs_per_class])
    picks = []
    for _ in range(resamples):
        idx = np.concatenate([rng.integers(a, b, size=b - a) for a, b in itertools.pairwise(starts)])
        objective = fit.archive_runs[:, idx].mean(axis=1) + fit.archive_penalty
        picks.append(int(np.argmin(objective)))
    members = fit.archive_x[picks]
    spread = {}
    for j, name in enumerate(fit.names):
        q = np.exp(np.percentile(members[:, j], [5, 50, 95]))
        spread[name] = ParameterSpread(float(math.exp(fit.x[j])), float(q[0]), float(q[1]), float(q[2]))
    return Ensemble(fit.names, members, spread)
