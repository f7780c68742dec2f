"""A simulated trial written in the real runs' format goes through ``cutlab ingest`` unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.ingest.rostopic_csv import read_descriptions, read_run
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.store.trials import TrialStore
from tests.calibrate.realformat import (
    DEFAULT_T0_NS,
    HEADERS,
    ros_float,
    short_trial,
    write_descriptions,
    write_real_run,
)

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real-cutting"
K_A = 0.005
RTOL = 1e-11  # 12 significant digits in the files
runner = CliRunner()


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("real")
    record = short_trial("potato", k_a=K_A, seed=3, time_limit=4.0, stroke_duration=2.0,
                         sawing_range=0.03, z_decrement=0.004, repetitions=1)
    folder = write_real_run(record, root / "06_05" / "01")
    desc = write_descriptions(root / "descriptions.csv", [
        ("06_05/01", K_A, 2.0, 0.03, 1, 0.004, "potato"),
        ("06_05/02", None, None, None, None, None, "unknown"),
    ])
    return record, folder, desc


@pytest.fixture(scope="module")
def stored(written, tmp_path_factory):
    _, folder, desc = written
    home = tmp_path_factory.mktemp("home")
    res = runner.invoke(app, ["--home", str(home), "ingest", str(folder), "--descriptions", str(desc)])
    assert res.exit_code == 0, res.output
    with TrialStore(Home(home)) as store:
        rows = store.catalog.trials(["potato"], "real")
        assert len(rows) == 1
        return rows[0], read_log(store.path_of(rows[0].id))


def test_ros_float_prints_like_rostopic():
    assert ros_float(0.0) == "0.0"
    assert ros_float(2.0) == "2.0"
    assert ros_float(-0.753828984463123) == "-0.753828984463"
    assert ros_float(2.85976400348e-05) == "2.85976400348e-05"


def test_files_have_the_real_headers(written):
    _, folder, _ = written
    assert sorted(p.name for p in folder.iterdir()) == sorted(HEADERS)
    for name, header in HEADERS.items():
        assert (folder / name).read_text().split("\n", 1)[0] == header
        if (REAL / "06_05" / "06" / name).is_file():
            assert (REAL / "06_05" / "06" / name).read_text().split("\n", 1)[0] == header


def test_descriptions_read_back(written):
    _, _, desc = written
    text = desc.read_text()
    assert "06_05/01;0,005;2;0,03;1;0,004;potato\n" in text
    assert "06_05/02;;;;;;unknown\n" in text
    rows = read_descriptions(desc)
    assert rows["06_05/01"].k_a == K_A and rows["06_05/01"].repetitions == 1
    assert rows["06_05/01"].z_decrement == 0.004 and rows["06_05/01"].object == "potato"
    assert not rows["06_05/02"].has_controller


def test_reader_uses_the_header_stamps(written):
    record, folder, _ = written
    log = read_run(folder)
    assert log.metadata["provenance"]["time_source"] == {
        "positions.txt": "field.header.stamp", "forces.txt": "field.header.stamp",
        "f_ref.txt": "field.header.stamp", "trajectory.txt": "%time"}
    for series in (*log.series.values(), log.aux["desired_y"]):
        assert np.array_equal(series.t_ns, record.t_ns + DEFAULT_T0_NS)


def test_ingested_trial_carries_the_described_gain(stored):
    row, log = stored
    assert row.source_name == "06_05/01"
    meta = log.metadata
    assert meta["source"] == "real" and meta["object"] == "potato" and meta["run"] == "06_05/01"
    assert meta["controller"]["name"] == "fixed"
    assert meta["controller"]["params"] == {"k_a": K_A, "stroke_duration": 2.0, "sawing_range": 0.03,
                                            "repetitions": 1, "z_decrement": 0.004}


def test_ingested_series_match_the_record(written, stored):
    record, _, _ = written
    _, log = stored
    t = record.t_ns + DEFAULT_T0_NS
    expected = {
        "ee_pose": np.hstack([record.position, np.tile([0.0, 0.0, 0.0, 1.0], (len(record), 1))]),
        "wrench": np.hstack([record.force, record.torque]),
        "reference_force": record.reference_force,
    }
    assert set(log.series) == set(expected)
    for role, values in expected.items():
        s = log.series[role]
        assert np.array_equal(s.t_ns, t), role
        np.testing.assert_allclose(s.values, values, rtol=RTOL, atol=1e-300, err_msg=role)
    desired = log.aux["desired_y"]
    assert np.array_equal(desired.t_ns, t)
    np.testing.assert_allclose(desired.values[:, 0], record.desired_position[:, 1], rtol=RTOL, atol=1e-300)
    # The trial is not trivial: the knife saws, presses and follows a reference beyond the contact.
    assert np.ptp(record.desired_position[:, 1]) > 0.02
    assert np.abs(record.force[:, 2]).max() > 0.05
    assert np.abs(record.reference_force[:, 1:]).max() > 1.0
