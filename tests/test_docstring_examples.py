"""The examples in the public entry points' docstrings run as written (doctest)."""

from __future__ import annotations

import doctest

import pytest

from cutlab import envs
from cutlab.logs import trial_mcap
from cutlab.mpc import controller
from cutlab.paths import Home
from cutlab.workflows import campaign
from tests.eval.campaign_helpers import tiny_run

ENTRY_POINTS = {"read_trial": trial_mcap.read_trial, "load_mpc": controller.load_mpc,
                "CuttingEnv": envs.CuttingEnv, "run_campaign": campaign.run_campaign}


@pytest.mark.parametrize("name", list(ENTRY_POINTS))
def test_the_docstring_example_runs(name, tmp_path):
    obj = ENTRY_POINTS[name]
    run = tiny_run(tmp_path)
    globs = {**vars(__import__(obj.__module__, fromlist=["_"])), "tmp": tmp_path, "home": Home(tmp_path),
             "run": run, "model_dir": tmp_path / "runs" / run / "model"}
    tests = doctest.DocTestFinder().find(obj, name, globs=globs)
    examples = [t for t in tests if t.examples]
    assert examples, f"{name} has no example"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in examples:
        runner.run(test)
    assert runner.failures == 0 and runner.tries >= 3, runner.summarize()
