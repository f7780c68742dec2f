"""A run whose description contradicts its logs is flagged, replayed with the identified gain,
and a run with no description is identified and replayed from its logs alone."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.gains import GAIN_AGREEMENT, gain_conflict, identify
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.store.trials import TrialStore
from tests.calibrate.realformat import short_trial, write_descriptions, write_real_run

TRUE_K_A = 0.005  # m/(s N), what the rig's controller ran with
WRONG_K_A = 0.0001  # what the description claims (the example: 50x off)
runner = CliRunner()


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    root = tmp_path_factory.mktemp("real")
    for run, seed in (("06_05/01", 3), ("06_05/02", 4)):
        rec = short_trial("potato", k_a=TRUE_K_A, seed=seed, time_limit=6.0, stroke_duration=2.0,
                          sawing_range=0.03, z_decrement=0.004, repetitions=1)
        write_real_run(rec, root / run)
    desc = write_descriptions(root / "descriptions.csv", [
        ("06_05/01", WRONG_K_A, 2.0, 0.03, 1, 0.004, "potato"),
        ("06_05/02", None, None, None, None, None, "unknown"),
    ])
    home = tmp_path_factory.mktemp("home")
    res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(root),
                              "--descriptions", str(desc)])
    assert res.exit_code == 0, res.output
    files = {f["path"][-8:]: f for f in json.loads(res.stdout)["files"]}
    assert "06_05/01" in (files["06_05/01"].get("warning") or ""), files
    assert "0.0001" in files["06_05/01"]["warning"]
    # No description: no gain to contradict, only the missing object label is flagged.
    assert "k_a" not in files["06_05/02"]["warning"] and "'unknown'" in files["06_05/02"]["warning"]
    assert runner.invoke(app, ["--home", str(home), "dataset", "create", "mixed",
                               "--include-unknown"]).exit_code == 0
    return home


def _log(home, run):
    with TrialStore(Home(home)) as store:
        (row,) = [r for r in store.catalog.trials(source="real") if r.source_name == run]
        return read_log(store.path_of(row.id))


def test_the_logs_identify_the_true_gain_whatever_the_description_says(home):
    log = _log(home, "06_05/01")
    ident = identify(log, WRONG_K_A)
    assert ident.k_a_identified == pytest.approx(TRUE_K_A, rel=1e-3)
    assert ident.gain_source == "identified" and ident.k_a == ident.k_a_identified
    assert ident.r2_y > 0.999
    assert "0.0001" in (gain_conflict(ident) or "")
    described = identify(log, WRONG_K_A, gain="described")
    assert described.k_a == WRONG_K_A and described.gain_source == "described"
    # A description within the agreement factor is not flagged.
    assert gain_conflict(identify(log, TRUE_K_A * 0.9 * GAIN_AGREEMENT)) is None


def test_calibrate_flags_the_run_and_replays_it_with_the_identified_gain(home):
    args = ["--json", "--home", str(home), "calibrate", "--dataset", "mixed@v1", "--object", "potato",
            "--check-only", "--run", "06_05/01"]
    ident = json.loads(runner.invoke(app, args).stdout)
    (gain,) = ident["gains"]
    assert gain["source"] == "identified" and gain["k_a"] == pytest.approx(TRUE_K_A, rel=1e-3)
    assert gain["conflict"] and "06_05/01" in gain["conflict"]
    res = runner.invoke(app, [*args, "--gain", "described"])
    assert res.exit_code == 0, res.output
    desc = json.loads(res.stdout)
    assert desc["gains"][0]["k_a"] == WRONG_K_A
    # Replayed with its own (true) gain the replay meets the run's forces and sawing stroke (the
    # descent differs: the rig trial spent its first seconds in free air, a replay starts in
    # contact, on the replay's own instance: another draw of size and material jitter, hence a
    # factor-2 band). With the described gain the K_p it implies is wrong by the same factor and the
    # replayed knife dives: descent and forces several times the logged ones.
    (good,), (bad,) = ident["runs"], desc["runs"]
    for k in ("peak_fz_ratio", "peak_fy_ratio", "y_amplitude_ratio"):
        assert 0.5 < good[k] < 2.0, (k, good[k])
    assert bad["descent_rate_ratio"] > 5 and bad["peak_fz_ratio"] > 5


def test_a_run_without_description_is_identified_and_replayed(home):
    res = runner.invoke(app, ["--json", "--home", str(home), "calibrate", "--dataset", "mixed@v1",
                              "--object", "potato", "--check-only", "--run", "06_05/02"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    (gain,) = out["gains"]
    assert gain["k_a_described"] is None and gain["k_a"] == pytest.approx(TRUE_K_A, rel=1e-3)
    (row,) = out["runs"]
    assert row["object"] == "potato"
    for k in ("peak_fz_ratio", "peak_fy_ratio", "y_amplitude_ratio"):
        assert 0.5 < row[k] < 2.0, (k, row[k])  # the band of the test above
