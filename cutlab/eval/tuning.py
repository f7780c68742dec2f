"""Tuning on seeds kept apart from the evaluation seeds, with the same budget for both controllers.

- The baseline (the fixed-trajectory controller), per object class, as the paper tuned it: a random
  search over its stiffness, compliance and trajectory (stroke duration, sawing range, descent);
  candidate 0 is the data-collection default, so tuning never makes the baseline worse on the
  tuning seeds.
- The MPC: one ``K_a`` and one set of cost weights for every class, chosen by the same search over
  the run's seen classes (unseen classes stay unseen), candidate 0 the configured default.

The search either runs every candidate on every tuning seed (``method = "random"``, the paper's
protocol) or by successive halving (``"halving"``): every candidate on the first seed, then the best
``1/eta`` of them (and always the default) on ``eta`` seeds, ``eta**2``, ... up to all of them; the
winner is the best of those that reached every seed. Each document records the simulated seconds
its trials took, the budget two searches are compared on.

A candidate's score is (completed trials, mean fraction of the height cut, mean cutting rate) over
its tuning trials, compared in that order: a faster controller that fails to cut through does not
win, and where nothing cuts through (a carrot's core) the deepest cut wins, not the quickest
protective stop (whose depth over its short contact time is a high "rate"). Results, with every
tuning row, are cached by a hash of everything that decides the trials (kind, class, candidate
list, seeds, rig, model), so a second campaign reuses them; finished tuning trials are journalled,
so a killed tuning resumes.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cutlab import __version__
from cutlab.config import ConfigError, digest, with_overrides
from cutlab.documents import Document
from cutlab.errors import InputError
from cutlab.eval.jobs import JobRow, TrialJob, run_jobs
from cutlab.eval.specs import ControllerSpec
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.progress import Progress, tell
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryConfig

#: Layout of the cached tuning documents; part of the cache key, so an older layout is recomputed.
TUNING_FORMAT = 4
TUNING_METHODS = ("random", "halving")
#: Evaluation and tuning seeds never overlap: evaluation seeds count from 10 000, tuning from 20 000.
TUNING_SEED_BASE = 20_000

# name: (low, high, log-uniform); drawn independently per candidate.
BASELINE_SPACE: dict[str, tuple[float, float, bool]] = {
    "k_a": (0.001, 0.02, True),  # m/(s N), compliance
    "kp": (0.3, 3.0, True),  # 1/s, stiffness on Y and Z
    "stroke_duration": (1.0, 4.0, False),  # s
    "sawing_range": (0.02, 0.06, False),  # m
    "z_decrement": (0.002, 0.02, True),  # m per stroke (the descent rate)
    "overshoot": (0.0, 0.04, False),  # m below the table: the final press
}
MPC_SPACE: dict[str, tuple[float, float, bool]] = {
    "k_a": (0.001, 0.02, True),
    "weights.c_terminal": (0.1, 100.0, True),
    "weights.c_saw": (0.01, 10.0, True),
    "weights.c_v": (0.001, 1.0, True),
}


@dataclass(frozen=True)
class TuningConfig:
    """The tuning protocol (defaults: the issue's 32 candidates x 3 seeds per class, every candidate
    on every seed).

    Attributes:
        candidates: candidates per search (candidate 0 is the default).
        seeds: tuning seeds per class.
        seed: draws the candidates.
        method: "random" (every candidate on every seed) or "halving" (successive halving).
        eta: halving's ratio: the best ``1/eta`` go on to ``eta`` times the seeds.
    """

    candidates: int = 32
    seeds: int = 3
    seed: int = 0
    method: str = "random"
    eta: int = 3

    def __post_init__(self) -> None:
        for key in ("candidates", "seeds"):
            if getattr(self, key) < 1:
                raise ConfigError(f"tuning.{key}", f" = {getattr(self, key)}: must be at least 1")
        if self.method not in TUNING_METHODS:
            raise ConfigError("tuning.method", f" = {self.method!r}: not one of {', '.join(TUNING_METHODS)}")
        if self.eta < 2:
            raise ConfigError("tuning.eta", f" = {self.eta}: must be at least 2")

    def seed_list(self) -> list[int]:
        return [TUNING_SEED_BASE + i for i in range(self.seeds)]

    def rungs(self) -> tuple[int, ...]:
        """How many of the seeds each round has run by its end: ``(seeds,)`` for a random search;
        ``1, eta, eta**2, ...`` up to ``seeds`` for halving."""
        if self.method == "random":
            return (self.seeds,)
        out, n = [], 1
        while n < self.seeds:
            out.append(n)
            n *= self.eta
        return (*out, self.seeds)


def _draw(space: dict[str, tuple[float, float, bool]], rng: np.random.Generator) -> dict[str, float]:
    out = {}
    for name, (lo, hi, log) in space.items():
        u = rng.random()
        out[name] = float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))) if log
                          else lo + u * (hi - lo))
    return out


def baseline_candidates(cfg: TuningConfig, base: FixedTrajectoryConfig | None = None
                        ) -> list[FixedTrajectoryConfig]:
    """Candidate parameter sets of the fixed-trajectory controller; candidate 0 is the default
    (``base``: the data-collection default, or with a force bound), the others ``base`` with drawn
    gains and trajectory."""
    base = base or FixedTrajectoryConfig()
    rng = np.random.default_rng([cfg.seed, 1])
    out = [base]
    for _ in range(cfg.candidates - 1):
        d: dict[str, Any] = _draw(BASELINE_SPACE, rng)
        kp = d.pop("kp")
        d.update(kp_y=kp, kp_z=kp, descent="stepped" if rng.random() < 0.5 else "steady")
        out.append(dataclasses.replace(base, **d))
    return out


def mpc_candidates(cfg: TuningConfig, base: MpcConfig) -> list[MpcConfig]:
    """Candidate MPC configurations (``K_a`` and cost weights drawn, the rest from ``base``)."""
    rng = np.random.default_rng([cfg.seed, 2])
    out = [base]
    for _ in range(cfg.candidates - 1):
        out.append(with_overrides(base, _draw(MPC_SPACE, rng), "mpc"))
    return out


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
    cutting rate (mm/s), protective stops."""

    candidate: int
    params: FixedTrajectoryConfig | MpcConfig
    trials: int
    completed: int
    depth_fraction: float
    mean_rate_mm_s: float
    protective_stops: int
    rows: tuple[TuningRow, ...] = ()

    def rank_key(self) -> tuple[int, float, float, int]:
        """Higher is better (ties: the earlier candidate)."""
        return self.completed, round(self.depth_fraction, 6), self.mean_rate_mm_s, -self.candidate


def score(candidate: int, params: FixedTrajectoryConfig | MpcConfig, rows: list[TuningRow]
          ) -> CandidateResult:
    if not rows:
        return CandidateResult(candidate, params, 0, 0, 0.0, 0.0, 0)
    depth = [min(1.0, r.cut_depth_mm / r.object_height_mm) for r in rows]
    return CandidateResult(candidate=candidate, params=params, trials=len(rows),
                           completed=sum(r.completed for r in rows), depth_fraction=float(np.mean(depth)),
                           mean_rate_mm_s=float(np.mean([r.cutting_rate_mm_s for r in rows])),
                           protective_stops=int(sum(r.protective_stops for r in rows)), rows=tuple(rows))


@dataclass(frozen=True)
class TuningDoc(Document):
    """A cached tuning search: ``reports/tuning/<kind>-<group>-<key>.json``."""

    FILE = "tuning.json"  # the cache names each file by its key (:func:`_cache_path`)
    FORMAT = TUNING_FORMAT

    kind: str  # baseline | mpc
    group: str  # the object class (baseline) or the MPC variant
    objects: tuple[str, ...]
    seeds: tuple[int, ...]
    best: CandidateResult
    default: CandidateResult
    candidates: tuple[CandidateResult, ...]
    method: str = "random"
    trials: int = 0  # tuning trials run (every candidate's)
    sim_time_s: float = 0.0  # their simulated seconds: the search's budget
    format: int = TUNING_FORMAT

    def summary(self) -> TuningSummary:
        b, d = self.best, self.default
        return TuningSummary(params=b.params, candidate=b.candidate, completed=b.completed, trials=b.trials,
                             depth_fraction=b.depth_fraction, mean_rate_mm_s=b.mean_rate_mm_s,
                             default_completed=d.completed, default_mean_rate_mm_s=d.mean_rate_mm_s,
                             objects=self.objects, seeds=self.seeds, candidates=len(self.candidates),
                             method=self.method, search_trials=self.trials, sim_time_s=self.sim_time_s)


@dataclass(frozen=True)
class TuningSummary:
    """What a campaign records of a tuning: the winner and the default it was measured against."""

    params: FixedTrajectoryConfig | MpcConfig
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


def _hash(doc: Any) -> str:
    return digest(doc)[:16]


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
class _Group:
    """One search: candidates x objects x seeds, cached under a key that includes ``id``."""

    candidates: tuple[ControllerSpec, ...]
    objects: tuple[str, ...]
    seeds: tuple[int, ...]
    id: dict[str, str]


def _cache_path(kind: str, gname: str, g: _Group, run: TuningRun, cfg: TuningConfig) -> Path:
    key = _hash({"kind": kind, "id": g.id, "candidates": [[c.name, c.config] for c in g.candidates],
                 "objects": g.objects, "seeds": g.seeds, "rig": run.rig, "version": __version__,
                 "format": TUNING_FORMAT, "method": cfg.method, "rungs": cfg.rungs()})
    return run.cache_dir / f"{kind}-{gname}-{key}.json"


def _survivors(table: list[CandidateResult], eta: int) -> list[int]:
    """The best ``ceil(n / eta)`` candidates of a rung, and the default (candidate 0) always: the
    winner is then never worse than the default on the tuning seeds."""
    ranked = sorted(table, key=CandidateResult.rank_key, reverse=True)
    keep = {r.candidate for r in ranked[:max(1, math.ceil(len(table) / eta))]} | {0}
    return sorted(keep)


def _search(kind: str, groups: dict[str, _Group], cfg: TuningConfig, run: TuningRun,
            progress: Progress | None) -> dict[str, TuningDoc]:
    """Run every group's search, rung by rung (cached groups are read back), and pick each group's
    best among the candidates that ran on every seed."""
    results: dict[str, TuningDoc] = {}
    pending: dict[str, tuple[Path, _Journal, _Group]] = {}
    for gname, g in groups.items():
        path = _cache_path(kind, gname, g, run, cfg)
        if path.exists():
            try:
                results[gname] = TuningDoc.load(path.parent, path.name)
                continue
            except InputError:
                path.unlink(missing_ok=True)  # our writes are atomic: a damaged cache is recomputed
        pending[gname] = (path, _Journal(path.with_suffix(".partial.jsonl")), g)
    if not pending:
        return results
    rungs = cfg.rungs()
    phase = f"tuning {kind}"
    active = {gname: list(range(len(g.candidates))) for gname, (_, _, g) in pending.items()}

    def key(gname: str, ci: int, obj: str, seed: int) -> str:
        return f"{gname}/{ci}/{obj}/{seed}"

    def later(r: int) -> int:
        """Trials of the rungs after ``r`` (their sizes as halving will cut them, at most)."""
        n = 0
        for gname, (_, _, g) in pending.items():
            size = len(active[gname])
            for prev, upto in zip(rungs[r:], rungs[r + 1:], strict=False):
                size = min(size, math.ceil(size / cfg.eta) + 1)
                n += size * len(g.objects) * (upto - prev)
        return n

    done = total = 0

    def finished(row: JobRow) -> None:
        nonlocal done
        pending[row.key.split("/")[0]][1].add(row.record())
        done += 1
        tell(progress, phase, done, total)

    finished_before = 0  # trials of the rungs already done
    for r, upto in enumerate(rungs):
        prev = rungs[r - 1] if r else 0
        jobs: list[TrialJob] = []
        rung_trials = 0
        for gname, (_, journal, g) in pending.items():
            rung_trials += len(active[gname]) * len(g.objects) * (upto - prev)
            for ci in active[gname]:
                spec = g.candidates[ci]
                for obj in g.objects:
                    for seed in g.seeds[:upto]:
                        if (jkey := key(gname, ci, obj, seed)) in journal.rows:
                            continue
                        jobs.append(TrialJob(obj, seed, spec, None, run.rig, run.objects_files, jkey))
        total = finished_before + rung_trials + later(r)
        done = finished_before + rung_trials - len(jobs)
        tell(progress, phase, done, total)
        run_jobs(jobs, run.backend, finished)
        finished_before += rung_trials
        if r + 1 < len(rungs):
            for gname, (_, journal, g) in pending.items():
                table = [score(ci, g.candidates[ci].config,
                               [TuningRow.of(journal.rows[key(gname, ci, o, s)])
                                for o in g.objects for s in g.seeds[:upto]]) for ci in active[gname]]
                active[gname] = _survivors(table, cfg.eta)
    for gname, (path, journal, g) in pending.items():
        table = [score(ci, spec.config, [TuningRow.of(journal.rows[k]) for o in g.objects for s in g.seeds
                                         if (k := key(gname, ci, o, s)) in journal.rows])
                 for ci, spec in enumerate(g.candidates)]
        rows = [TuningRow.of(row) for row in journal.rows.values()]
        doc = TuningDoc(kind=kind, group=gname, objects=g.objects, seeds=g.seeds,
                        best=max((table[ci] for ci in active[gname]), key=CandidateResult.rank_key),
                        default=table[0], candidates=tuple(table), method=cfg.method, trials=len(rows),
                        sim_time_s=float(sum(x.sim_time_s for x in rows)))
        doc.save(path.parent, path.name)
        journal.path.unlink(missing_ok=True)
        results[gname] = doc
    return results


def tune_baseline(objects: list[str], cfg: TuningConfig, run: TuningRun,
                  progress: Progress | None = None, base: FixedTrajectoryConfig | None = None
                  ) -> dict[str, TuningDoc]:
    """Per class: the tuning search and its best fixed-trajectory parameters (``.best.params``)."""
    cands = tuple(ControllerSpec.baseline(p) for p in baseline_candidates(cfg, base))
    groups = {o: _Group(cands, (o,), tuple(cfg.seed_list()), {"object": o}) for o in objects}
    return _search("baseline", groups, cfg, run, progress)


def tune_mpc(name: str, objects: list[str], model_dir: Path, model_id: str, base: MpcConfig,
             cfg: TuningConfig, run: TuningRun, progress: Progress | None = None) -> TuningDoc:
    """One MPC configuration for every class: the tuning search and its best (``.best.params``).

    The budget per class equals the baseline's: ``candidates x seeds`` trials on each tuning class.
    """
    cands = tuple(ControllerSpec.mpc(name, p, str(model_dir)) for p in mpc_candidates(cfg, base))
    groups = {name: _Group(cands, tuple(objects), tuple(cfg.seed_list()), {"model": model_id})}
    return _search("mpc", groups, cfg, run, progress)[name]
