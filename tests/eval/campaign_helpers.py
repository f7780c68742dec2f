"""A home with a tiny trained-looking run (random weights of a small network) for campaign tests."""

from __future__ import annotations

import json
from pathlib import Path

from cutlab.model.train import save_torch
from tests.mpc.helpers import tiny_meta, tiny_net


def tiny_run(home: Path, run_id: str = "tiny", seen: tuple[str, ...] = ("cake",)) -> str:
    pre = home / "datasets" / "x" / "v1" / "pre-abc"
    pre.mkdir(parents=True)
    trials = {f"{i:064x}": {"object": o, "split": "train"} for i, o in enumerate(seen)}
    (pre / "manifest.json").write_text(json.dumps({"trials": trials}))
    run = home / "runs" / run_id
    (run / "model").mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({
        "run_id": run_id, "status": "done",
        "dataset": {"folder": "datasets/x/v1/pre-abc", "manifest_sha256": "0" * 64, "ref": "x@v1"}}))
    net = tiny_net(m=10)
    meta = {**tiny_meta(m=10, horizon=2), "format": 1, "architecture": net.config.to_dict()}
    save_torch(run / "model" / "weights.pt", net.state_dict())
    (run / "model" / "model.json").write_text(json.dumps(meta))
    return run_id
