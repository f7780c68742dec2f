"""Crafted trial metadata is refused before anything is stored, and the good trials of the same call
are still ingested (issue 16, defect 3)."""

from __future__ import annotations

import copy
import json

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.logs.trial_mcap import read_log, write_log
from tests.store.fixtures import sim_trial

runner = CliRunner()

# (where, value): each replaces one metadata field of a good trial (dotted: inside a table).
CASES = [
    ("controller", "fixed"), ("controller", ["fixed"]), ("controller.params", [1, 2]),
    ("controller.name", 7), ("provenance", ["x"]), ("provenance", "x"), ("object", 3),
    ("object", {"name": "cake"}), ("source", 1), ("seed", "0"), ("seed", 1.5), ("seed", True),
    ("outcome", "cut"), ("outcome.cutting_rate_mm_s", "fast"), ("outcome.completed", "yes"),
    ("outcome.outcome", 1), ("outcome.peak_force_n", [1.0]), ("rig", "default"), ("rates", 100),
]


def _crafted(good, where: str, value, path):
    log = read_log(good)
    meta = copy.deepcopy(log.metadata)
    head, _, tail = where.partition(".")
    if tail:
        meta[head] = dict(meta.get(head) or {})
        meta[head][tail] = value
    else:
        meta[head] = value
    log.metadata = meta
    write_log(path, log)
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return sim_trial(tmp_path_factory.mktemp("good") / "good.mcap", "cake", 0, time_limit=1.0)


@pytest.mark.parametrize(("where", "value"), CASES, ids=[f"{w}={v!r}"[:40] for w, v in CASES])
def test_a_crafted_field_is_rejected_naming_it_and_the_rest_is_ingested(good, tmp_path, where, value):
    bad = _crafted(good, where, value, tmp_path / "bad.mcap")
    home = tmp_path / "home"
    res = runner.invoke(app, ["--home", str(home), "--json", "ingest", str(bad), str(good)])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.output
    doc = json.loads(res.stdout)
    assert (doc["added"], doc["rejected"]) == (1, 1), res.output
    assert res.exit_code == 2  # something was rejected
    reason = next(r["reason"] for r in doc["files"] if r["status"] == "rejected")
    assert f"metadata '{where}'" in reason
    verify = runner.invoke(app, ["--home", str(home), "trials", "verify"])
    assert verify.exit_code == 0, verify.output  # nothing stored outside the catalog
    listed = runner.invoke(app, ["--home", str(home), "--json", "trials", "list"])
    assert listed.exit_code == 0 and len(json.loads(listed.stdout)["trials"]) == 1


@pytest.mark.parametrize(("role", "column", "value"),
                         [("wrench", 2, 1e308), ("wrench", 4, -1e9), ("ee_pose", 0, 1e6),
                          ("reference_force", 1, 2e5)])
def test_absurd_but_finite_values_are_refused_at_ingest(good, tmp_path, role, column, value):
    import numpy as np

    log = read_log(good)
    series = log.series[role]
    values = np.array(series.values, dtype=float)
    values[3, column] = value
    series.values = values
    bad = tmp_path / "absurd.mcap"
    write_log(bad, log)
    res = runner.invoke(app, ["--home", str(tmp_path / "home"), "--json", "ingest", str(bad)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    reason = json.loads(res.stdout)["files"][0]["reason"]
    assert f"'{role}' column {column}" in reason and "physical bound" in reason and "sample 3" in reason


@pytest.mark.parametrize("args", [["trials", "list"], ["trials", "verify"], ["dataset", "list"],
                                  ["dataset", "show", "d"], ["dataset", "create", "d"], ["ingest", "GOOD"],
                                  ["preprocess", "d@v1"]])
def test_a_corrupt_catalog_is_a_clear_failure_not_a_traceback(good, tmp_path, args):
    """(issue 16, defect 7 in part)"""
    catalog = tmp_path / "home" / "datasets" / "catalog.sqlite"
    catalog.parent.mkdir(parents=True)
    catalog.write_bytes(b"SQLite format 2\x00" + bytes(range(256)) * 20)
    args = [str(good) if a == "GOOD" else a for a in args]
    res = runner.invoke(app, ["--home", str(tmp_path / "home"), *args])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output and "cannot use the trial catalog" in res.output
    assert catalog.read_bytes().startswith(b"SQLite format 2")  # left as it was
