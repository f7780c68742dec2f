"""Tuning on seeds kept apart from the evaluation seeds, with the same budget for both controllers.

- The baseline (the fixed-trajectory controller), per object class, as the paper tuned it: a random
  search over its stiffness, compliance and trajectory (stroke duration, sawing range, descent);
  candidate 0 is the data-collection default, so tuning never makes the baseline worse on the
  tuning seeds.
- The MPC: one ``K_a`` and one set of cost weights for every class, chosen by the same search over
  the run's seen classes (unseen classes stay unseen), candidate 0 the configured default.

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
import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cutlab import __version__
from cutlab.atomic import write_text_atomic
from cutlab.eval.controllers import BASELINE, ControllerSpec
from cutlab.eval.jobs import TrialJob, run_jobs
from cutlab.rig.controllers import FixedTrajectoryConfig

#: Layout of the cached tuning documents; part of the cache key, so an older layout is recomputed.
TUNING_FORMAT = 2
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
    "c_terminal": (0.1, 100.0, True),
    "c_saw": (0.01, 10.0, True),
    "c_v": (0.001, 1.0, True),
}


@dataclass(frozen=True)
class TuningConfig:
    """The tuning protocol (defaults: the issue's 32 candidates x 3 seeds per class)."""

    candidates: int = 32
    seeds: int = 3
    seed: int = 0  # draws the candidates

    def seed_list(self) -> list[int]:
        return [TUNING_SEED_BASE + i for i in range(self.seeds)]


def _draw(space: dict[str, tuple[float, float, bool]], rng: np.random.Generator) -> dict[str, float]:
    out = {}
    for name, (lo, hi, log) in space.items():
        u = rng.random()
        out[name] = float(math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))) if log
                          else lo + u * (hi - lo))
    return out


def baseline_candidates(cfg: TuningConfig) -> list[dict[str, Any]]:
    """Candidate parameter sets of the fixed-trajectory controller; candidate 0 is the default."""
    rng = np.random.default_rng([cfg.seed, 1])
    out = [dataclasses.asdict(FixedTrajectoryConfig())]
    for _ in range(cfg.candidates - 1):
        d = _draw(BASELINE_SPACE, rng)
        kp = d.pop("kp")
        d.update(kp_y=kp, kp_z=kp, descent="stepped" if rng.random() < 0.5 else "steady")
        out.append(dataclasses.asdict(FixedTrajectoryConfig(**d)))
    return out


def mpc_candidates(cfg: TuningConfig, base: dict[str, Any]) -> list[dict[str, Any]]:
    """Candidate MPC tables (``K_a`` and cost weights drawn, the rest from ``base``)."""
    rng = np.random.default_rng([cfg.seed, 2])
    out = [dict(base)]
    for _ in range(cfg.candidates - 1):
        out.append({**base, **_draw(MPC_SPACE, rng)})
    return out


def score(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Completed trials, mean fraction of the height cut and mean cutting rate (mm/s) of a
    candidate's tuning trials, and its protective stops."""
    if not rows:
        return {"completed": 0, "depth_fraction": 0.0, "mean_rate_mm_s": 0.0, "protective_stops": 0}
    depth = [min(1.0, float(r["cut_depth_mm"]) / float(r["object_height_mm"])) for r in rows]
    return {"completed": sum(bool(r["completed"]) for r in rows), "depth_fraction": float(np.mean(depth)),
            "mean_rate_mm_s": float(np.mean([float(r["cutting_rate_mm_s"]) for r in rows])),
            "protective_stops": int(sum(int(r["protective_stops"]) for r in rows))}


def rank_key(entry: dict[str, Any]) -> tuple[int, float, float, int]:
    """Sort key of a tuning table entry: higher is better (ties: the earlier candidate)."""
    return entry["completed"], round(entry["depth_fraction"], 6), entry["mean_rate_mm_s"], -entry["candidate"]


_ROW_KEYS = ("object", "seed", "outcome", "completed", "cutting_rate_mm_s", "cut_depth_mm",
             "object_height_mm", "peak_force_n", "protective_stops", "mpc_latency_p50_ms",
             "mpc_latency_p99_ms")


def _hash(doc: Any) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:16]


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


def _search(kind: str, groups: dict[str, dict[str, Any]], cache_dir: Path, workers: int,
            rig_overrides: tuple[tuple[str, str], ...], objects_files: tuple[str, ...],
            progress: Callable[[str, int, int], None] | None) -> dict[str, dict[str, Any]]:
    """Run every group's candidates x objects x seeds (cached groups are read back) and pick each
    group's best. A group: {"candidates": [spec...], "objects": [...], "seeds": [...], "id": {...}}."""
    results: dict[str, dict[str, Any]] = {}
    pending: dict[str, tuple[Path, _Journal, dict[str, Any]]] = {}
    jobs: list[TrialJob] = []
    for gname, g in groups.items():
        key = _hash({"kind": kind, "id": g["id"], "candidates": [[c.name, c.params] for c in g["candidates"]],
                     "objects": g["objects"], "seeds": g["seeds"], "rig": rig_overrides,
                     "version": __version__, "format": TUNING_FORMAT})
        path = cache_dir / f"{kind}-{gname}-{key}.json"
        try:
            results[gname] = json.loads(path.read_text(encoding="utf-8"))
            continue
        except FileNotFoundError:
            pass
        except (OSError, ValueError):
            path.unlink(missing_ok=True)  # our writes are atomic: a damaged cache is recomputed
        journal = _Journal(path.with_suffix(".partial.jsonl"))
        pending[gname] = (path, journal, g)
        for ci, spec in enumerate(g["candidates"]):
            for obj in g["objects"]:
                for seed in g["seeds"]:
                    jkey = f"{gname}/{ci}/{obj}/{seed}"
                    if jkey not in journal.rows:
                        jobs.append(TrialJob(obj, seed, spec, None, rig_overrides, objects_files, jkey))
    total = sum(len(g["candidates"]) * len(g["objects"]) * len(g["seeds"]) for _, _, g in pending.values())
    done = total - len(jobs)
    if progress and pending:
        progress(f"tuning {kind}", done, total)

    def finished(row: dict[str, Any]) -> None:
        nonlocal done
        pending[row["key"].split("/")[0]][1].add(row)
        done += 1
        if progress:
            progress(f"tuning {kind}", done, total)

    run_jobs(jobs, workers, finished)
    for gname, (path, journal, g) in pending.items():
        table = []
        for ci, spec in enumerate(g["candidates"]):
            rows = [journal.rows[f"{gname}/{ci}/{o}/{s}"] for o in g["objects"] for s in g["seeds"]]
            table.append({"candidate": ci, "params": spec.params, "trials": len(rows), **score(rows),
                          "rows": [{k: r.get(k) for k in _ROW_KEYS} for r in rows]})
        best = max(table, key=rank_key)
        doc = {"kind": kind, "group": gname, "objects": g["objects"], "seeds": g["seeds"],
               "best": best, "default": table[0], "candidates": table}
        write_text_atomic(path, json.dumps(doc, indent=2, default=float) + "\n")
        journal.path.unlink(missing_ok=True)
        results[gname] = doc
    return results


def tune_baseline(objects: list[str], cfg: TuningConfig, cache_dir: Path, workers: int = 0,
                  rig_overrides: tuple[tuple[str, str], ...] = (), objects_files: tuple[str, ...] = (),
                  progress: Callable[[str, int, int], None] | None = None) -> dict[str, dict[str, Any]]:
    """Per class: the tuning table and its best fixed-trajectory parameters (``["best"]["params"]``)."""
    cands = [ControllerSpec(BASELINE, p) for p in baseline_candidates(cfg)]
    groups = {o: {"candidates": cands, "objects": [o], "seeds": cfg.seed_list(), "id": {"object": o}}
              for o in objects}
    return _search("baseline", groups, cache_dir, workers, rig_overrides, objects_files, progress)


def tune_mpc(name: str, objects: list[str], model_dir: Path, model_id: str, base: dict[str, Any],
             cfg: TuningConfig, cache_dir: Path, workers: int = 0,
             rig_overrides: tuple[tuple[str, str], ...] = (), objects_files: tuple[str, ...] = (),
             progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """One MPC table for every class: the tuning table and its best (``["best"]["params"]``).

    The budget per class equals the baseline's: ``candidates x seeds`` trials on each tuning class.
    """
    cands = [ControllerSpec(name, p, str(model_dir)) for p in mpc_candidates(cfg, base)]
    groups = {name: {"candidates": cands, "objects": list(objects), "seeds": cfg.seed_list(),
                     "id": {"model": model_id}}}
    return _search("mpc", groups, cache_dir, workers, rig_overrides, objects_files, progress)[name]
