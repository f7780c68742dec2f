"""A damaged model package is an InputError naming the file and the field, never a traceback or a
table of nan (issue 16, defect 10)."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch

from cutlab.errors import InputError
from cutlab.model.package import load_model
from tests.eval.campaign_helpers import tiny_run


def _no_stats(d):
    d.pop("stats")


def _horizon_text(d):
    d["horizon"] = "abc"


def _zero_std(d):
    d["stats"]["channels"][d["stats"]["order"][3]]["std"] = 0.0


def _negative_rate(d):
    d["rate_hz"] = -1.0


def _block_mismatch(d):
    d["block_size"] = d["block_size"] + 1


CASES = {"no stats": (_no_stats, "stats"), "horizon as text": (_horizon_text, "horizon"),
         "a zero std": (_zero_std, "std"), "a negative rate": (_negative_rate, "rate_hz"),
         "another block size": (_block_mismatch, "block_size")}


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    home = tmp_path_factory.mktemp("home")
    return home / "runs" / tiny_run(home) / "model"


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_a_broken_model_json_names_its_field(package, tmp_path, case):
    edit, field = CASES[case]
    bad = tmp_path / "model"
    shutil.copytree(package, bad)
    doc = json.loads((bad / "model.json").read_text())
    edit(doc)
    (bad / "model.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=field) as info:
        load_model(bad)
    assert str(bad / "model.json") in str(info.value)


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_weights_are_refused(package, tmp_path, value):
    bad = tmp_path / "model"
    shutil.copytree(package, bad)
    weights = torch.load(bad / "weights.pt", weights_only=True)
    name = next(iter(weights))
    weights[name] = torch.full_like(weights[name], value)
    torch.save(weights, bad / "weights.pt")
    with pytest.raises(InputError, match=f"non-finite weights in {name}"):
        load_model(bad)
    load_model(package)  # the untouched package loads
