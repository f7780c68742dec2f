"""Replicas: the same run configuration trained once per seed, so that a claim about a model is a
claim about its training, not about one draw of its initial weights and batches.

Each replica is an ordinary run (``runs/<name>-s<seed>-<time>/``) whose ``train.seed`` is one of the
seeds; training them again finds the finished ones (same blocks and configuration) and resumes an
interrupted one, so a killed replica set loses at most the epoch in progress.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from cutlab.config import ConfigError
from cutlab.model.runs import DONE, RunDoc, create_run, find_run
from cutlab.model.stages import RunConfig
from cutlab.paths import Home
from cutlab.preprocess.manifest import Manifest


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0,1,2"`` -> (0, 1, 2): distinct non-negative integers, in the given order."""
    try:
        seeds = tuple(dict.fromkeys(int(x) for x in text.split(",") if x.strip()))
    except ValueError:
        raise ConfigError("train.seeds", f" = {text!r}: expected comma-separated integers, "
                          "e.g. 0,1,2") from None
    if not seeds or min(seeds) < 0:
        raise ConfigError("train.seeds", f" = {text!r}: expected one or more non-negative integers")
    return seeds


def train_replicas(home: Home, folder: Path, config: RunConfig, stages: tuple[str, ...], name: str | None,
                   seeds: tuple[int, ...], threads: int | None = None,
                   progress: Callable[[str, int, int], None] | None = None) -> list[RunDoc]:
    """Train (or find, or resume) one run per seed; ``progress("s<seed> <stage>", epoch, total)``."""
    from cutlab.model.train import train_run

    sha = Manifest.file_sha256(folder)
    base = name or Manifest.load(folder).dataset.split("@")[0]
    docs = []
    for seed in seeds:
        cfg = dataclasses.replace(config, train=dataclasses.replace(config.train, seed=seed))
        run_dir = find_run(home, sha, cfg) or create_run(home, folder, cfg, stages, f"{base}-s{seed}")
        doc = RunDoc.load(run_dir)
        if doc.status != DONE:
            def tick(stage: str, epoch: int, total: int, seed: int = seed) -> None:
                if progress:
                    progress(f"s{seed} {stage}", epoch, total)

            train_run(home, run_dir, progress=tick, threads=threads)
            doc = RunDoc.load(run_dir)
        docs.append(doc)
    return docs
