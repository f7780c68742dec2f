"""The demo end to end on a micro size, twice: the second run reuses every step."""

from __future__ import annotations

import json
from pathlib import Path

from cutlab.demo import TRAINING_CLASSES, DemoConfig, run_demo
from cutlab.eval.tuning import TuningConfig
from cutlab.model.train import TrainConfig
from cutlab.paths import Home


def test_demo_runs_then_reuses_everything(tmp_path):
    cfg = DemoConfig(name="micro", trials_per_class=3,
                     train=TrainConfig(ae_epochs=2, single_epochs=2, full_epochs=1),
                     eval_objects=("cake", "carrot"), eval_trials=1,
                     tuning=TuningConfig(candidates=1, seeds=1), mpc={"samples": 64}, workers=1,
                     rig_overrides=(("time_limit", "12.0"),))
    home = Home(tmp_path)
    first = run_demo(cfg, home)
    s = first["steps"]
    assert s["collect"]["ran"] == 3 * len(TRAINING_CLASSES)
    assert s["ingest"]["added"] == 3 * len(TRAINING_CLASSES)
    assert s["train"]["reused"] is False and s["eval"]["ran"] == 4
    for key in ("report_html", "report_md", "recording", "results"):
        assert Path(first[key]).exists()
    campaign = json.loads((tmp_path / "reports" / first["campaign"] / "campaign.json").read_text())
    assert campaign["seen"] == sorted(TRAINING_CLASSES)  # carrot is unseen

    second = run_demo(cfg, home)
    s2 = second["steps"]
    assert (s2["collect"]["ran"], s2["ingest"]["added"], s2["ingest"]["duplicate"]) == (0, 0, 24)
    assert s2["dataset"] == s["dataset"] and s2["preprocess"]["status"] == "exists"
    assert s2["train"] == {"run": s["train"]["run"], "reused": True}
    assert s2["eval"]["campaign"] == s["eval"]["campaign"] and s2["eval"]["ran"] == 0
