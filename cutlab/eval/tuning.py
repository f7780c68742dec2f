"""Tuning on seeds kept apart from the evaluation seeds, with the same budget for every controller.

A search (:class:`Search`) tunes one controller's parameters (:mod:`cutlab.eval.spaces`) on its tuning
classes: the baseline and the bounded baseline per object class, as the paper tuned its baseline; the
MPC variants and the push once for every class, on the run's training classes (unseen classes stay
unseen). Candidate 0 is the controller's default, so tuning never makes it worse on the tuning seeds.

Methods (``TuningConfig.method``):

- ``random``: every candidate drawn at once and run on every tuning seed (the paper's protocol);
- ``halving``: successive halving, every candidate on the first seed, then the best ``1/eta`` of them
  (and always the default) on ``eta`` seeds, ``eta**2``, ... up to all of them; the winner is the best
  of those that reached every seed;
- ``tpe``: optuna's tree-structured Parzen estimator proposes ``batch`` candidates a round from the
  results so far, each run on every tuning seed, until the budget (``candidates``) is spent or the
  best has reached a plateau: after at least ``min_candidates``, the best so far improved its mean
  rate by less than ``plateau`` (relative) over the last quarter of the candidates, completions and
  depth equal.

A candidate's score is (completed trials, mean fraction of the height cut, mean cutting rate) over
its tuning trials, compared in that order: a faster controller that fails to cut through does not
win, and where nothing cuts through (a carrot's core) the deepest cut wins, not the quickest
protective stop. Each document records the best so far after each candidate (the plateau plot), the
parameters the winner left within 5 % of a bound, and the simulated seconds its trials took (the
budget two searches are compared on). Results, with every tuning row, are cached by a hash of
everything that decides the trials, so a second campaign reuses them; finished tuning trials are
journalled, so a killed tuning resumes (TPE proposes the same candidates again: its sampler is
seeded and told the same results in the same order).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cutlab import __version__
from cutlab.config import LATER, ConfigError, digest
from cutlab.documents import Document
from cutlab.errors import InputError
from cutlab.eval.jobs import JobRow, TrialJob, run_jobs
from cutlab.eval.spaces import Space
from cutlab.eval.specs import ControllerConfig, ControllerSpec
from cutlab.model.arx import LinearArx
from cutlab.parallel import Backend
from cutlab.progress import Progress, tell
from cutlab.rig.config import RigConfig

#: Layout of the cached tuning documents; part of the cache key, so an older layout is recomputed.
TUNING_FORMAT = 5
TUNING_METHODS = ("random", "halving", "tpe")
#: Evaluation and tuning seeds never overlap: evaluation seeds count from 10 000, tuning from 20 000.
TUNING_SEED_BASE = 20_000
#: A tuned parameter this close to a bound (share of its range; log scale for scale parameters) is
#: reported: the search wanted to go further than its box.
AT_BOUND = 0.05


@dataclass(frozen=True)
class TuningConfig:
    """The tuning protocol (defaults: 32 candidates x 3 seeds per class, every candidate on every seed).

    Attributes:
        candidates: candidates per search (the budget; candidate 0 is the default).
        seeds: tuning seeds per class.
        seed: draws (or seeds the proposal of) the candidates.
        method: "random", "halving" or "tpe" (module docstring).
        eta: halving's ratio: the best ``1/eta`` go on to ``eta`` times the seeds.
        batch: TPE's candidates per round (run in parallel).
        plateau: TPE stops once the best improved by less than this share over the last quarter.
        min_candidates: TPE does not stop on a plateau before this many candidates.
        hold: parameters (by key, ``weights.c_saw``) left out of every search that has them: they
            keep the value of the controller's configuration before tuning (an ablation of one
            design choice under the same protocol for the rest).
    """

    candidates: int = 32
    seeds: int = 3
    seed: int = 0
    method: str = "random"
    eta: int = 3
    batch: int = 8
    plateau: float = 0.02
    min_candidates: int = 16
    hold: tuple[str, ...] = field(default=(), metadata=LATER)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hold", tuple(sorted(set(self.hold))))
        for key in ("candidates", "seeds", "batch", "min_candidates"):
            if getattr(self, key) < 1:
                raise ConfigError(f"tuning.{key}", f" = {getattr(self, key)}: must be at least 1")
        if self.method not in TUNING_METHODS:
            raise ConfigError("tuning.method", f" = {self.method!r}: not one of {', '.join(TUNING_METHODS)}")
        if self.eta < 2:
            raise ConfigError("tuning.eta", f" = {self.eta}: must be at least 2")
        if not (math.isfinite(self.plateau) and 0 <= self.plateau < 1):
            raise ConfigError("tuning.plateau", f" = {self.plateau}: must lie in [0, 1)")

    def seed_list(self) -> list[int]:
        return [TUNING_SEED_BASE + i for i in range(self.seeds)]

    def rungs(self) -> tuple[int, ...]:
        """How many of the seeds each round has run by its end: ``(seeds,)`` for a random or TPE
        search; ``1, eta, eta**2, ...`` up to ``seeds`` for halving."""
        if self.method != "halving":
            return (self.seeds,)
        out, n = [], 1
        while n < self.seeds:
            out.append(n)
            n *= self.eta
        return (*out, self.seeds)


def optional_float(x: Any) -> float | None:
    """A number of a results row, None where it is missing (None or NaN: a baseline's MPC latency)."""
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


@dataclass(frozen=True)
class TuningRow:
    """One tuning trial's outcome (a subset of the campaign's results row)."""

    object: str
    seed: int
    outcome: str
    completed: bool
    cutting_rate_mm_s: float
    cut_depth_mm: float
    object_height_mm: float
    peak_force_n: float
    protective_stops: int
    mpc_latency_p50_ms: float | None = None
    mpc_latency_p99_ms: float | None = None
    sim_time_s: float = 0.0  # simulated seconds the trial ran (to its stall stop, if it had one)

    @classmethod
    def of(cls, row: dict[str, Any]) -> TuningRow:
        return cls(object=row["object"], seed=int(row["seed"]), outcome=str(row["outcome"]),
                   completed=bool(row["completed"]), cutting_rate_mm_s=float(row["cutting_rate_mm_s"]),
                   cut_depth_mm=float(row["cut_depth_mm"]), object_height_mm=float(row["object_height_mm"]),
                   peak_force_n=float(row["peak_force_n"]), protective_stops=int(row["protective_stops"]),
                   mpc_latency_p50_ms=optional_float(row.get("mpc_latency_p50_ms")),
                   mpc_latency_p99_ms=optional_float(row.get("mpc_latency_p99_ms")),
                   sim_time_s=float(row.get("sim_time_s", 0.0)))


@dataclass(frozen=True)
class CandidateResult:
    """A candidate's score over its tuning trials: completions, mean fraction of the height cut, mean
    cutting rate (mm/s), protective stops; ``values``: its tuned parameters."""

    candidate: int
    params: ControllerConfig
    trials: int
    completed: int
    depth_fraction: float
    mean_rate_mm_s: float
    protective_stops: int
    rows: tuple[TuningRow, ...] = ()
    values: dict[str, Any] = field(default_factory=dict)

    def rank_key(self) -> tuple[int, float, float, int]:
        """Higher is better (ties: the earlier candidate)."""
        return self.completed, round(self.depth_fraction, 6), self.mean_rate_mm_s, -self.candidate

    def objective(self) -> float:
        """The score as one number in the rank's order (the TPE sampler compares only orders):
        completions first, then depth, then rate (rates stay below 10 m/s)."""
        return self.completed * 1e7 + round(self.depth_fraction, 6) * 1e4 + self.mean_rate_mm_s


def score(candidate: int, params: ControllerConfig, rows: list[TuningRow],
          values: dict[str, Any] | None = None) -> CandidateResult:
    if not rows:
        return CandidateResult(candidate, params, 0, 0, 0.0, 0.0, 0, values=values or {})
    depth = [min(1.0, r.cut_depth_mm / r.object_height_mm) for r in rows]
    return CandidateResult(candidate=candidate, params=params, trials=len(rows),
                           completed=sum(r.completed for r in rows), depth_fraction=float(np.mean(depth)),
                           mean_rate_mm_s=float(np.mean([r.cutting_rate_mm_s for r in rows])),
                           protective_stops=int(sum(r.protective_stops for r in rows)), rows=tuple(rows),
                           values=values or {})


def best_so_far(table: list[CandidateResult]) -> tuple[float, ...]:
    """The mean rate (mm/s) of the best candidate after each candidate, in their order."""
    out, best = [], None
    for c in table:
        if best is None or c.rank_key() > best.rank_key():
            best = c
        out.append(best.mean_rate_mm_s)
    return tuple(out)


def reached_plateau(table: list[CandidateResult], within: float) -> bool:
    """Whether the best improved by less than ``within`` (relative mean rate; completions and depth
    the same) over the last quarter of ``table`` (candidates in their order)."""
    n = len(table)
    head = table[:n - math.ceil(n / 4)]
    if not head:
        return False
    old, new = max(head, key=CandidateResult.rank_key), max(table, key=CandidateResult.rank_key)
    if old.rank_key()[:2] != new.rank_key()[:2]:
        return False
    return new.mean_rate_mm_s <= old.mean_rate_mm_s * (1.0 + within) + 1e-12


@dataclass(frozen=True)
class TuningDoc(Document):
    """A cached tuning search: ``reports/tuning/<kind>-<group>-<key>.json``.

    Attributes:
        best_so_far: the best's mean rate (mm/s) after each candidate (random and TPE searches).
        plateau: TPE: stopped on a plateau (False: the budget ran out first); random: whether the last
            quarter of the candidates left the best within the plateau; None: halving.
        at_bounds: the winner's parameters within 5 % of a bound (``k_a=low``).
    """

    FILE = "tuning.json"  # the cache names each file by its key (:func:`_cache_path`)
    FORMAT = TUNING_FORMAT

    kind: str  # the controller: baseline | baseline-bounded | push | an MPC variant
    group: str  # the object class (tuned per class) or the unit's key
    objects: tuple[str, ...]
    seeds: tuple[int, ...]
    best: CandidateResult
    default: CandidateResult
    candidates: tuple[CandidateResult, ...]
    method: str = "random"
    trials: int = 0  # tuning trials run (every candidate's)
    sim_time_s: float = 0.0  # their simulated seconds: the search's budget
    best_so_far: tuple[float, ...] = ()
    plateau: bool | None = None
    at_bounds: tuple[str, ...] = ()
    format: int = TUNING_FORMAT

    def summary(self) -> TuningSummary:
        b, d = self.best, self.default
        return TuningSummary(params=b.params, candidate=b.candidate, completed=b.completed, trials=b.trials,
                             depth_fraction=b.depth_fraction, mean_rate_mm_s=b.mean_rate_mm_s,
                             default_completed=d.completed, default_mean_rate_mm_s=d.mean_rate_mm_s,
                             objects=self.objects, seeds=self.seeds, candidates=len(self.candidates),
                             method=self.method, search_trials=self.trials, sim_time_s=self.sim_time_s,
                             best_so_far=self.best_so_far, plateau=self.plateau, at_bounds=self.at_bounds)


@dataclass(frozen=True)
class TuningSummary:
    """What a campaign records of a tuning: the winner, the default it was measured against, and how
    the search converged."""

    params: ControllerConfig
    candidate: int
    completed: int
    trials: int
    depth_fraction: float
    mean_rate_mm_s: float
    default_completed: int
    default_mean_rate_mm_s: float
    objects: tuple[str, ...]
    seeds: tuple[int, ...]
    candidates: int
    method: str = "random"
    search_trials: int = 0
    sim_time_s: float = 0.0
    best_so_far: tuple[float, ...] = ()
    plateau: bool | None = None
    at_bounds: tuple[str, ...] = ()


class _Journal:
    """Finished tuning rows, one JSON line each; a torn last line (a kill mid-write) is ignored."""

    def __init__(self, path: Path):
        self.path = path
        self.rows: dict[str, dict[str, Any]] = {}
        if path.exists():
            for line in path.read_text(encoding="utf-8").splitlines():
                try:
                    row = json.loads(line)
                except ValueError:
                    continue
                self.rows[row["key"]] = row

    def add(self, row: dict[str, Any]) -> None:
        self.rows[row["key"]] = row
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(json.dumps(row, default=float) + "\n")
            f.flush()


@dataclass(frozen=True)
class TuningRun:
    """Where and how tuning trials run: the cache folder, the backend, the rig, extra object files."""

    cache_dir: Path
    backend: Backend = field(default_factory=Backend)
    rig: RigConfig = field(default_factory=RigConfig)
    objects_files: tuple[str, ...] = ()


@dataclass(frozen=True)
class Search:
    """One search: a controller's parameters over ``space`` from ``base`` (candidate 0), on
    ``objects`` x the tuning seeds.

    Attributes:
        kind: the controller (its spec's name).
        group: the search's name, unique among the searches tuned together (a class or a unit's key).
        space: the tuned parameters.
        base: the controller's configuration before tuning.
        objects: the tuning classes.
        id: what else decides the trials (the class, the model), for the cache key.
        model_dir: the model package (MPC variants).
        stream: the random stream of its drawn candidates (searches of one stream draw the same).
        arx: the fitted ARX of an ``mpc-arx`` search.
        ensemble: the other members' model folders of an ``mpc-ensemble`` search.
    """

    kind: str
    group: str
    space: Space
    base: ControllerConfig
    objects: tuple[str, ...]
    id: dict[str, str] = field(default_factory=dict)
    model_dir: str | None = None
    stream: int = 0
    arx: LinearArx | None = None
    ensemble: tuple[str, ...] = ()

    def spec(self, config: ControllerConfig) -> ControllerSpec:
        return ControllerSpec.of(self.kind, config, self.model_dir, self.arx, self.ensemble)


def _cache_path(s: Search, seeds: tuple[int, ...], run: TuningRun, cfg: TuningConfig) -> Path:
    key = digest({"kind": s.kind, "id": s.id, "space": s.space, "base": s.base, "objects": s.objects,
                  "seeds": seeds, "rig": run.rig, "version": __version__, "format": TUNING_FORMAT,
                  "tuning": cfg, "stream": s.stream})[:16]
    return run.cache_dir / f"{s.kind}-{s.group}-{key}.json"


def _survivors(table: list[CandidateResult], eta: int) -> list[int]:
    """The best ``ceil(n / eta)`` candidates of a rung, and the default (candidate 0) always: the
    winner is then never worse than the default on the tuning seeds."""
    ranked = sorted(table, key=CandidateResult.rank_key, reverse=True)
    keep = {r.candidate for r in ranked[:max(1, math.ceil(len(table) / eta))]} | {0}
    return sorted(keep)


def drawn_candidates(space: Space, base: ControllerConfig, cfg: TuningConfig, stream: int = 0
                     ) -> list[tuple[dict[str, Any], ControllerConfig]]:
    """The candidates of a random or halving search: the default first, then ``cfg.candidates - 1``
    draws from ``space`` (seeded by ``cfg.seed`` and ``stream``), as (parameter values, config)."""
    rng = np.random.default_rng([cfg.seed, stream])
    out = [(space.values_of(base), base)]
    for _ in range(cfg.candidates - 1):
        v = space.draw(rng)
        out.append((v, space.apply(base, v)))
    return out


class _Proposer:
    """A search's candidates: all drawn up front (random, halving), or proposed by TPE a round at a
    time from what the earlier rounds scored."""

    def __init__(self, s: Search, cfg: TuningConfig):
        self.s, self.cfg = s, cfg
        self.done = False
        self._asked: list[Any] = []
        if cfg.method != "tpe":
            drawn = drawn_candidates(s.space, s.base, cfg, s.stream)
            self.values = [v for v, _ in drawn]
            self.configs: list[ControllerConfig] = [c for _, c in drawn]
            return
        import warnings

        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # constant_liar's ExperimentalWarning
            sampler = optuna.samplers.TPESampler(seed=cfg.seed * 1000 + s.stream, constant_liar=True,
                                                 n_startup_trials=min(cfg.batch, 10))
        self.study = optuna.create_study(direction="maximize", sampler=sampler)
        self.study.enqueue_trial(s.space.values_of(s.base))
        self.values, self.configs = [], []

    def propose(self) -> list[int]:
        """The candidates of the next round (indices); none when the search is done."""
        if self.cfg.method != "tpe":
            if self.done:
                return []
            self.done = True
            return list(range(len(self.configs)))
        n = min(self.cfg.batch, self.cfg.candidates - len(self.configs))
        if self.done or n <= 0:
            return []
        new = []
        for _ in range(n):
            trial = self.study.ask()  # the first is the enqueued default
            values = {p.key: p.suggest(trial) for p in self.s.space.params}
            self._asked.append(trial)
            self.values.append(values)
            self.configs.append(self.s.space.apply(self.s.base, values) if self.configs else self.s.base)
            new.append(len(self.configs) - 1)
        return new

    def told(self, table: list[CandidateResult]) -> None:
        """The round's candidates scored (``table``: every candidate so far, in order)."""
        if self.cfg.method != "tpe":
            return
        for trial, res in zip(self._asked, table[-len(self._asked):], strict=True):
            self.study.tell(trial, res.objective())
        self._asked = []
        n = len(table)
        self.done = n >= self.cfg.candidates or (n >= self.cfg.min_candidates
                                                 and reached_plateau(table, self.cfg.plateau))


def tune(phase: str, searches: list[Search], cfg: TuningConfig, run: TuningRun,
         progress: Progress | None = None) -> dict[str, TuningDoc]:
    """Run the searches together (their trials share the backend), cached searches read back;
    ``progress(phase, done, total)``; returns each search's document by its group."""
    seeds = tuple(cfg.seed_list())
    results: dict[str, TuningDoc] = {}
    pending: dict[str, tuple[Path, _Journal, Search, _Proposer]] = {}
    if len({s.group for s in searches}) != len(searches):
        raise ValueError("tune: search groups must be unique")
    for s in searches:
        path = _cache_path(s, seeds, run, cfg)
        if path.exists():
            try:
                results[s.group] = TuningDoc.load(path.parent, path.name)
                continue
            except InputError:
                path.unlink(missing_ok=True)  # our writes are atomic: a damaged cache is recomputed
        pending[s.group] = (path, _Journal(path.with_suffix(".partial.jsonl")), s, _Proposer(s, cfg))
    if not pending:
        return results
    rungs = cfg.rungs()
    active: dict[str, list[int]] = {}
    tables: dict[str, list[CandidateResult]] = {g: [] for g in pending}

    def key(group: str, ci: int, obj: str, seed: int) -> str:
        return f"{group}/{ci}/{obj}/{seed}"

    def rows_of(group: str, ci: int, upto: int) -> list[TuningRow]:
        journal, s = pending[group][1], pending[group][2]
        return [TuningRow.of(journal.rows[k]) for o in s.objects for sd in seeds[:upto]
                if (k := key(group, ci, o, sd)) in journal.rows]

    done = total = 0

    def finished(row: JobRow) -> None:
        nonlocal done
        pending[row.key.split("/")[0]][1].add(row.record())
        done += 1
        tell(progress, phase, done, total)

    def run_round(members: dict[str, list[int]], prev: int, upto: int) -> None:
        """Run ``members``' candidates (group -> indices) on seeds ``prev:upto``."""
        nonlocal done, total
        jobs = []
        for group, cands in members.items():
            _, journal, s, prop = pending[group]
            for ci in cands:
                spec = s.spec(prop.configs[ci])
                for obj in s.objects:
                    for sd in seeds[prev:upto]:
                        total += 1
                        if (k := key(group, ci, obj, sd)) in journal.rows:
                            done += 1
                            continue
                        jobs.append(TrialJob(obj, sd, spec, None, run.rig, run.objects_files, k))
        tell(progress, phase, done, total)
        run_jobs(jobs, run.backend, finished)

    # Proposal rounds (one for random and halving, as many as TPE needs), each candidate on the
    # rungs' seeds (halving cuts the candidates between rungs).
    while True:
        proposed = {g: p.propose() for g, (_, _, _, p) in pending.items()}
        proposed = {g: c for g, c in proposed.items() if c}
        if not proposed:
            break
        for g, cands in proposed.items():
            active[g] = list(cands)
        for r, upto in enumerate(rungs):
            prev = rungs[r - 1] if r else 0
            run_round({g: active[g] for g in proposed}, prev, upto)
            if r + 1 < len(rungs):
                for g in proposed:
                    prop = pending[g][3]
                    table = [score(ci, prop.configs[ci], rows_of(g, ci, upto)) for ci in active[g]]
                    active[g] = _survivors(table, cfg.eta)
        for g in proposed:
            prop = pending[g][3]
            tables[g] = [score(ci, prop.configs[ci], rows_of(g, ci, len(seeds)), prop.values[ci])
                         for ci in range(len(prop.configs))]
            prop.told(tables[g])
    for g, (path, journal, s, prop) in pending.items():
        table = tables[g]
        eligible = [table[ci] for ci in active[g]] if cfg.method == "halving" else table
        best = max(eligible, key=CandidateResult.rank_key)
        rows = [TuningRow.of(row) for row in journal.rows.values()]
        plateau = (None if cfg.method == "halving" else
                   bool(prop.done and reached_plateau(table, cfg.plateau)) if cfg.method == "tpe" else
                   reached_plateau(table, cfg.plateau))
        doc = TuningDoc(kind=s.kind, group=g, objects=s.objects, seeds=seeds, best=best, default=table[0],
                        candidates=tuple(table), method=cfg.method, trials=len(rows),
                        sim_time_s=float(sum(x.sim_time_s for x in rows)),
                        best_so_far=() if cfg.method == "halving" else best_so_far(table), plateau=plateau,
                        at_bounds=s.space.at_bounds(best.values, AT_BOUND))
        doc.save(path.parent, path.name)
        journal.path.unlink(missing_ok=True)
        results[g] = doc
    return results
