"""Fit material parameters to real runs by replaying them on the rig: per class, or jointly.

The parameters are log-multipliers in two groups:

* **rig-wide** factors (:data:`RIG_FACTORS`: toughness, face pressure and friction of every
  class), which are properties of this blade and rig: they become ``RigConfig`` defaults and so
  reach the classes that have no real runs;
* **per-class** factors of each class's own values (:meth:`ObjectClass.material_parameters`:
  the toughness of each layer, the face pressure, static and kinetic friction, viscosity).

Bounds: a factor of three either way for the per-class factors (the spread of the literature
values, docs/materials.md), six for the face pressure (never measured directly) and for the
rig-wide factors. With both groups free, a rig-wide factor and the per-class ones it multiplies
are not separately identifiable; a Gaussian prior on the per-class factors (the literature
spread as two standard deviations) resolves it the hierarchical way: what all classes share goes
to the rig, what one class needs beyond it stays with the class.

Loss: the mean over fit runs of :func:`run_loss` (squared log ratios of the four figures plus
normalised trace RMS terms) plus that prior, scaled as a Gaussian likelihood with
:data:`RUN_SCATTER` per log ratio. The optimiser is CMA-ES (``cma``, Hansen's reference
implementation) in coordinates normalised by the bounds; each generation is evaluated in parallel
worker processes, and the result depends only on the seed and the budget. Every evaluated point
is kept with its per-run losses (the archive) for :mod:`cutlab.calibrate.spread`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cutlab.calibrate.rig_replay import METRICS, RealRun, compare, replay
from cutlab.parallel import Backend, run_ordered
from cutlab.rig.config import RigConfig
from cutlab.rig.objects import ObjectClass, scaled_class

#: Rig-wide factors: the RigConfig field each multiplies.
RIG_FACTORS = ("toughness_scale", "face_pressure_scale", "friction_scale")
#: Bound of each log-multiplier (see the module docstring).
LOG_BOUND = math.log(3.0)
LOG_BOUNDS = {"face_pressure": math.log(6.0)}
RIG_BOUND = 6.0  # each rig-wide factor's default bound, a multiplier either way
RIG_LOG_BOUND = math.log(RIG_BOUND)
#: Weight of the normalised trace RMS terms in the loss (the four ratio terms have weight 1).
RMS_WEIGHT = 0.25
#: Scatter (sd) of one run's log sim/real ratio that the material cannot explain, assumed; it
#: weighs the per-class prior against the data. After the adopted joint fit the measured per-run
#: scatter is 0.06-0.26 per class and figure, 0.20 pooled (docs/calibration/joint-fit.json), so
#: 0.3 errs towards the data.
RUN_SCATTER = 0.3
#: CMA-ES's initial step, in units of each bound. The rig-wide factors have no prior within
#: their bounds: they are what the data should teach.
CMA_SIGMA0 = 0.3


def run_loss(c: dict[str, float]) -> float:
    """One run's discrepancy: squared log ratios of the four figures plus normalised RMS terms."""
    loss = 0.0
    for k in METRICS:
        r = c[f"{k}_ratio"]
        loss += math.log(r) ** 2 if r > 0 and math.isfinite(r) else 25.0
    for k in ("fz", "fy"):
        loss += RMS_WEIGHT * (c[f"rms_{k}"] / (c[f"real_rms_{k}"] + 0.5)) ** 2
    return loss


def rig_with(config: RigConfig, multipliers: dict[str, float]) -> RigConfig:
    """``config`` with its rig-wide factors multiplied (names of :data:`RIG_FACTORS`)."""
    return dataclasses.replace(config, **{k: getattr(config, k) * m for k, m in multipliers.items()})


def evaluate(cls: ObjectClass, runs: list[RealRun], seed: int, config: RigConfig | None = None
             ) -> tuple[float, list[dict[str, float]]]:
    """Mean loss over the runs and each run's comparison."""
    comps = [compare(run, replay(run, cls, seed, config)) for run in runs]
    return float(np.mean([run_loss(c) for c in comps])), comps


@dataclass(frozen=True)
class ClassRuns:
    """One class of a fit: its starting values (the literature prior) and its fit runs."""

    prior: ObjectClass
    runs: tuple[RealRun, ...]


@dataclass(frozen=True)
class Problem:
    """The parameter vector's layout: rig-wide factors (if free), then each class's block."""

    classes: dict[str, ClassRuns]
    rig_factors: tuple[str, ...]  # the free rig-wide factors (names of RIG_FACTORS; () for none)
    config: RigConfig
    seed: int
    # Bound of each rig-wide factor, as a multiplier either way of ``config``'s value.
    rig_bound: float = RIG_BOUND

    @property
    def fit_rig(self) -> bool:
        return bool(self.rig_factors)

    @property
    def names(self) -> tuple[str, ...]:
        rig = tuple(f"rig.{k}" for k in self.rig_factors)
        per = (f"{c}.{p}" for c, cr in self.classes.items() for p in cr.prior.material_parameters())
        return rig + tuple(per)

    def bounds(self) -> np.ndarray:
        rig = math.log(self.rig_bound)
        return np.array([rig if n.startswith("rig.") else
                         LOG_BOUNDS.get(n.split(".", 1)[1], LOG_BOUND) for n in self.names])

    def split(self, x: np.ndarray) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """(rig-wide multipliers, per-class log-multipliers) of a parameter vector."""
        x = np.asarray(x, dtype=float)
        i = len(self.rig_factors)
        rig = {k: float(math.exp(v)) for k, v in zip(self.rig_factors, x[:i], strict=True)}
        per: dict[str, np.ndarray] = {}
        for c, cr in self.classes.items():
            n = len(cr.prior.material_parameters())
            per[c] = x[i:i + n]
            i += n
        return rig, per

    def fitted(self, x: np.ndarray) -> tuple[RigConfig, dict[str, ObjectClass]]:
        rig, per = self.split(x)
        classes = {c: scaled_class(cr.prior, per[c]) for c, cr in self.classes.items()}
        return rig_with(self.config, rig), classes

    @property
    def n_runs(self) -> int:
        return sum(len(cr.runs) for cr in self.classes.values())

    def penalty(self, x: np.ndarray) -> float:
        """The per-class prior: (s^2 / n) sum (x / (bound / 2))^2, the likelihood's scale."""
        _, per = self.split(x)
        b = self.bounds()[len(self.rig_factors):]
        z = np.concatenate(list(per.values())) / (0.5 * b)
        return RUN_SCATTER ** 2 / max(self.n_runs, 1) * float(z @ z)

    def run_losses(self, x: np.ndarray) -> np.ndarray:
        """Each fit run's loss at ``x`` (all classes, in order), ``n_runs``."""
        config, classes = self.fitted(x)
        return np.array([run_loss(compare(run, replay(run, classes[c], self.seed, config)))
                         for c, cr in self.classes.items() for run in cr.runs])


def _point(x: np.ndarray, problem: Problem) -> np.ndarray:
    return problem.run_losses(x)


@dataclass
class FitResult:
    """The best point, its loss and the archive of every evaluated point.

    Attributes:
        names: the parameter names (``Problem.names``).
        x: best log-multipliers, ``len(names)``.
        loss / prior_loss: objective at ``x`` and at the prior (all multipliers 1).
        archive_x: every evaluated point, ``evaluations x len(names)``.
        archive_runs: their per-run losses, ``evaluations x n_runs``.
        archive_penalty: their prior terms, ``evaluations``.
    """

    names: tuple[str, ...]
    x: np.ndarray
    loss: float
    prior_loss: float
    evaluations: int
    history: list[tuple[int, float]] = field(default_factory=list)  # (evaluation, best loss)
    archive_x: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    archive_runs: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    archive_penalty: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def multipliers(self) -> dict[str, float]:
        return {k: float(math.exp(v)) for k, v in zip(self.names, self.x, strict=True)}


def fit(problem: Problem, budget: int, backend: Backend | None = None,
        progress: Callable[[int, int, float], None] | None = None) -> FitResult:
    """Minimise the objective with CMA-ES over at most ``budget`` evaluations (module doc); each
    generation's points are evaluated on ``backend`` (default: in this process)."""
    import cma

    names, bound = problem.names, problem.bounds()
    dim = len(names)
    budget = max(int(budget), 1)
    backend = backend or Backend(workers=1)
    xs: list[np.ndarray] = []
    runs: list[np.ndarray] = []
    pens: list[float] = []

    def run_batch(points: list[np.ndarray]) -> list[float]:
        out = run_ordered(_point, points, backend, shared=problem)
        values = []
        for p, r in zip(points, out, strict=True):
            pen = problem.penalty(p)
            xs.append(p)
            runs.append(r)
            pens.append(pen)
            values.append(float(r.mean()) + pen)
        return values

    x0 = np.zeros(dim)
    prior = run_batch([x0])[0]
    best_x, best = x0, prior
    history = [(1, best)]
    if progress:
        progress(1, budget, best)
    popsize = min(4 + int(3 * math.log(dim)), max(budget - 1, 2))
    # cma's seed 0 means "from the clock": shift by one to stay deterministic for seed 0.
    es = cma.CMAEvolutionStrategy(np.zeros(dim), CMA_SIGMA0, {
        "bounds": [-1.0, 1.0], "popsize": popsize, "seed": problem.seed + 1, "verbose": -9,
        "CMA_diagonal": False})
    while len(xs) + popsize <= budget:
        zs = es.ask()
        values = run_batch([np.asarray(z) * bound for z in zs])
        es.tell(zs, values)
        i = int(np.argmin(values))
        if values[i] < best:
            best_x, best = np.asarray(zs[i]) * bound, values[i]
        history.append((len(xs), best))
        if progress:
            progress(len(xs), budget, best)
    return FitResult(names, np.asarray(best_x), float(best), float(prior), len(xs), history,
                     np.array(xs), np.array(runs), np.array(pens))


def split_runs(run_ids: list[str], fit_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Seeded split of run ids into (fit, check); at least one of each when there are two."""
    ids = sorted(run_ids)
    order = np.random.default_rng(seed).permutation(len(ids))
    n_fit = round(fit_fraction * len(ids))
    if len(ids) >= 2:
        n_fit = min(max(n_fit, 1), len(ids) - 1)
    fit_ids = sorted(ids[i] for i in order[:n_fit])
    check_ids = sorted(ids[i] for i in order[n_fit:])
    return fit_ids, check_ids
