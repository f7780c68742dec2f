"""A home with a tiny trained-looking run (random weights of a small network) for campaign tests."""

from __future__ import annotations

from pathlib import Path

from cutlab.model.package import write_model
from cutlab.model.runs import RunDataset, RunDoc
from cutlab.model.stages import RunConfig, TrainConfig
from cutlab.preprocess.manifest import BlocksConfig, Manifest, TrialEntry
from tests.mpc.helpers import tiny_meta, tiny_net


def tiny_run(home: Path, run_id: str = "tiny", seen: tuple[str, ...] = ("zucchini",), seed: int = 0) -> str:
    pre = home / "datasets" / "x" / "v1" / f"pre-{run_id}"  # each run its own blocks (and seen classes)
    pre.mkdir(parents=True)
    trials = {f"{i:064x}": TrialEntry(object=o, split="train", fold=-1, samples=20, blocks=2, t0_ns=0,
                                      source="sim") for i, o in enumerate(seen)}
    Manifest(config=BlocksConfig(dataset="x@v1", block_size=10, rate_hz=100.0, input="measured_force",
                                 seed=0, shard_rows=10, split={"train": 1.0}),
             config_hash="0" * 64, dataset="x@v1", splits={"train": tuple(trials)}, trials=trials,
             shards=(), stats_sha256="0" * 64, columns={}, conventions={}, versions={}).save(pre)
    run = home / "runs" / run_id
    net = tiny_net(m=10, seed=seed)
    package = tiny_meta(m=10, horizon=2)
    RunDoc(run_id=run_id, status="done", created="2026-01-01T00:00:00Z", updated="2026-01-01T00:00:00Z",
           dataset=RunDataset(ref="x@v1", pre=f"pre-{run_id}", folder=f"datasets/x/v1/pre-{run_id}",
                              manifest_sha256=Manifest.file_sha256(pre), block_size=10, rate_hz=100.0,
                              input="measured_force"),
           config=RunConfig(net.config, TrainConfig(horizon=2)), seed=0, stages_requested=("full",),
           stages={}, code_version="test", versions={}, host="test").save(run)
    write_model(run / "model", net, package)
    return run_id


class Killed(Exception):
    """Stands for a kill of the process mid-campaign."""


def kill_after_trials(n: int):
    """A ``progress`` callback that raises :class:`Killed` once ``n`` evaluation trials finished."""
    reports: list[int] = []

    def tick(phase: str, done: int, total: int) -> None:
        if phase == "trials":
            reports.append(done)
            if len(reports) == n + 1:  # the start report, then n finished trials
                raise Killed

    return tick


def twin_homes(tmp_path: Path) -> tuple[Path, Path, str]:
    """Two homes holding the same :func:`tiny_run` (one to interrupt, one to run clean) and its id."""
    import shutil

    home = tmp_path / "home"
    run = tiny_run(home)
    clean = tmp_path / "clean"
    shutil.copytree(home, clean)
    return home, clean, run


def small_eval(run: str, objects: str) -> list[str]:
    """``cutlab eval`` of ``run`` small enough for a kill or interrupt test (two workers)."""
    return ["eval", "--run", run, "--objects", objects, "--trials", "3", "--controllers", "mpc,baseline",
            "--tuning-candidates", "2", "--tuning-seeds", "1", "--mpc", "samples=32", "--param",
            "time_limit=12", "--workers", "2"]
