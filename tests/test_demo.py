"""The demo end to end on a micro size, twice: the second run reuses every step."""

from __future__ import annotations

import json
from pathlib import Path

from cutlab.eval.tuning import TuningConfig
from cutlab.model.stages import TrainConfig
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend
from cutlab.paths import Home
from cutlab.rig.config import RigConfig
from cutlab.workflows.demo import TRAINING_CLASSES, DemoConfig, run_demo


def test_demo_runs_then_reuses_everything(tmp_path):
    cfg = DemoConfig(name="micro", trials_per_class=3,
                     train=TrainConfig(ae_epochs=2, single_epochs=2, full_epochs=1),
                     eval_objects=("cake", "carrot"), eval_trials=1,
                     tuning=TuningConfig(candidates=1, seeds=1), mpc=MpcConfig(samples=64),
                     backend=Backend(workers=1),
                     rig=RigConfig(time_limit=12.0), controllers=("mpc", "mpc-cv", "baseline"))
    home = Home(tmp_path)
    first = run_demo(cfg, home)
    s = first.steps
    assert s.collected == 3 * len(TRAINING_CLASSES)
    assert s.ingested == 3 * len(TRAINING_CLASSES)
    assert s.run_reused is False and first.campaign.ran == 2 * 3  # classes x controllers
    for key in ("report_html", "report_md", "recording", "results"):
        assert Path(getattr(first.campaign, key)).exists()
    campaign = json.loads((tmp_path / "reports" / first.campaign.campaign / "campaign.json").read_text())
    assert campaign["seen"] == sorted(TRAINING_CLASSES)  # carrot is unseen

    second = run_demo(cfg, home)
    s2 = second.steps
    assert (s2.collected, s2.ingested, s2.ingest_duplicates) == (0, 0, 24)
    assert s2.dataset == s.dataset and s2.preprocess == "exists"
    assert (s2.run, s2.run_reused) == (s.run, True)
    assert second.campaign.campaign == first.campaign.campaign and second.campaign.ran == 0
