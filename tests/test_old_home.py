"""Documents written by cutlab before the typed documents (tests/data/home-0.1.0) still read, and
write back to the same bytes where other documents cite them by hash (the manifest)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cutlab.errors import InputError
from cutlab.eval.protocol import CampaignDoc
from cutlab.model.evaluate import EvaluationDoc
from cutlab.model.package import load_model
from cutlab.model.runs import RunDoc
from cutlab.preprocess.manifest import Manifest, Stats
from cutlab.rig.config import RigConfig
from cutlab.workflows.collect import CollectDoc

OLD = Path(__file__).parent / "data" / "home-0.1.0"


def test_old_preprocessing_reads_and_writes_back_the_same_bytes(tmp_path):
    manifest = Manifest.load(OLD)
    assert manifest.block_size == 10 and manifest.config.input == "reference_force"
    assert manifest.config.digest()[:12] == "ce6a1dcafc0d"  # the folder name it was written under
    assert manifest.to_bytes() == (OLD / "manifest.json").read_bytes()
    stats = Stats.load(OLD)
    assert stats.to_bytes() == (OLD / "stats.json").read_bytes()
    assert stats.constant()[0] and not stats.constant()[2]  # X held exactly on the rig, Z moves


def test_old_run_model_and_evaluation_read(tmp_path):
    run = RunDoc.load(OLD)
    assert run.status == "done" and run.dataset.input == "reference_force"
    assert run.config.train.full_epochs == 8 and set(run.stages) == {"ae", "single", "full"}
    assert run.evaluation is not None and run.evaluation.file == "evaluation.json"
    ev = EvaluationDoc.load(OLD)
    assert set(ev.horizon_rmse_mm) == {"model", "zero", "constant_velocity", "linear"}
    model = tmp_path / "model"
    model.mkdir()
    for f in ("model.json", "weights.pt"):
        shutil.copy(OLD / f, model / f)
    net, package = load_model(model)
    assert package.run_id == run.run_id and package.architecture == run.config.model
    assert net.config.block_size == package.block_size == 10


def test_old_collection_folder_keeps_its_rig():
    doc = CollectDoc.load(OLD)
    assert doc.rig is None and doc.rig_overrides == {"time_limit": "30.0"}
    assert doc.rig_config() == RigConfig(time_limit=30.0)


def test_old_campaign_json_names_the_format_it_needs(tmp_path):
    with pytest.raises(InputError, match="format"):
        CampaignDoc.load(OLD)


def test_a_newer_run_json_is_refused_with_its_format(tmp_path):
    doc = json.loads((OLD / "run.json").read_text())
    (tmp_path / "run.json").write_text(json.dumps({**doc, "format": 99}))
    with pytest.raises(InputError, match="format 99"):
        RunDoc.load(tmp_path)
