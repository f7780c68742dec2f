"""Calibration: controller identification, replays, a tiny seeded fit, and a physics control."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cutlab.calibrate.fit import evaluate
from cutlab.calibrate.rig_replay import real_run
from cutlab.cli import app
from cutlab.gains import identify
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryConfig, FixedTrajectoryController
from cutlab.rig.objects import builtin_objects, load_objects_file
from cutlab.rig.runner import run_trial
from cutlab.store.trials import TrialStore
from cutlab.trial import Series, record_to_log

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real-cutting"
runner = CliRunner()
POTATO_RUNS = ("12_05/04", "12_05/09", "12_05/10", "12_05/19")


def test_identification_recovers_the_gains_of_a_known_controller():
    cfg = FixedTrajectoryConfig(k_a=0.006, kp_y=1.3, kp_z=1.3, z_decrement=0.008, stroke_duration=2.5)
    res = run_trial(builtin_objects()["potato"], FixedTrajectoryController(cfg), 4,
                    RigConfig(time_limit=10.0))
    log = record_to_log(res.record)
    rec = res.record
    log.aux["desired_y"] = Series(rec.t_ns, rec.desired_position[:, 1:2])
    ident = identify(log, cfg.k_a)
    assert ident.identified and ident.r2_y > 0.999
    assert ident.k_p == pytest.approx(1.3, rel=1e-3)
    assert ident.fd_y == pytest.approx(0.0, abs=1e-3)
    assert ident.vz == pytest.approx(cfg.z_decrement / cfg.stroke_duration, rel=1e-2)
    assert ident.zd0 == pytest.approx(rec.desired_position[0, 2], abs=2e-4)


@pytest.fixture(scope="module")
def real_home(tmp_path_factory):
    if not REAL.exists():
        pytest.skip(f"real runs not found at {REAL}")
    home = tmp_path_factory.mktemp("home")
    res = runner.invoke(app, ["--home", str(home), "ingest", *(str(REAL / r) for r in POTATO_RUNS),
                              "--descriptions", str(REAL / "descriptions.csv")])
    assert res.exit_code == 0, res.output
    assert runner.invoke(app, ["--home", str(home), "dataset", "create", "yumi"]).exit_code == 0
    return home


def _runs(home: Path):
    with TrialStore(Home(home)) as store:
        rows = store.catalog.trials(["potato"], "real")
        return [real_run(read_log(store.path_of(r.id)), r.source_name) for r in rows]


def test_real_runs_are_replayed_with_their_own_gains(real_home):
    runs = _runs(real_home)
    assert sorted(r.run for r in runs) == sorted(POTATO_RUNS)
    for r in runs:
        assert r.controller.identified and r.controller.k_p == pytest.approx(1.0, abs=0.05)
        assert abs(r.controller.fd_y) < 0.2


def test_replay_without_cutting_forces_falls_outside_the_band(real_home):
    """The agreement comes from the physics: with the cutting model off the rig is far off."""
    runs = _runs(real_home)
    cls = builtin_objects()["potato"]
    _, with_cut = evaluate(cls, runs, 0, RigConfig())
    _, no_cut = evaluate(cls, runs, 0, RigConfig(cutting=False))
    med = {k: float(np.median([c[f"{k}_ratio"] for c in no_cut])) for k in ("descent_rate", "peak_fz")}
    assert not 0.67 <= med["descent_rate"] <= 1.5 or not 0.67 <= med["peak_fz"] <= 1.5
    assert med["peak_fz"] < 0.3  # nothing pushes back
    assert np.median([c["peak_fz_ratio"] for c in with_cut]) > 0.67


def test_tiny_calibration_is_deterministic_and_writes_toml_and_report(real_home, tmp_path):
    args = ["--json", "--home", str(real_home), "calibrate", "--dataset", "yumi@v1", "--object",
            "potato", "--budget", "3", "--seed", "7", "--workers", "1"]
    outs = []
    for i in range(2):
        res = runner.invoke(app, [*args, "--out", str(tmp_path / f"fit{i}")])
        assert res.exit_code == 0, res.output
        outs.append(json.loads(res.stdout))
    a, b = outs
    pa, pb = a["classes"]["potato"], b["classes"]["potato"]
    assert a["runs"] == b["runs"] and pa["multipliers"] == pb["multipliers"] and a["loss"] == b["loss"]
    assert a["loss"] <= a["prior_loss"] and a["evaluations"] <= 3
    assert not a["fit_rig"] and a.get("rig_factors") is None  # one class: the rig stays as it is
    assert len(pa["fit_runs"]) + len(pa["check_runs"]) == len(POTATO_RUNS)
    assert set(pa["median_ratio"]) == {"descent_rate", "peak_fz", "peak_fy", "y_amplitude"}
    for row in a["runs"]:
        assert row["split"] in ("fit", "check") and row["peak_fz_ratio"] > 0
    assert set(a["spread"]) == {f"potato.{p}" for p in pa["multipliers"]}
    for s in a["spread"].values():
        assert s["p05"] <= s["p50"] <= s["p95"]
    toml = tmp_path / "fit0" / "potato.toml"
    (fitted,) = load_objects_file(toml)
    text = toml.read_text()
    assert "dataset: yumi@v1" in text and "fit runs:" in text and "check runs:" in text
    assert fitted.name == "potato" and all("calibrated" in layer.source for layer in fitted.layers)
    assert fitted.calibration is not None and fitted.calibration.parameters == tuple(pa["multipliers"])
    assert toml.read_bytes() == (tmp_path / "fit1" / "potato.toml").read_bytes()
    report = Path(a["report"])
    assert report.exists() and list((report.parent / "figures").glob("overlay-*.png"))
    assert json.loads((report.parent / "calibration.json").read_text())["loss"] == a["loss"]


def test_check_only_json_shape(real_home):
    res = runner.invoke(app, ["--json", "--home", str(real_home), "calibrate", "--dataset", "yumi@v1",
                              "--object", "potato", "--check-only"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert list(out["classes"]) == ["potato"] and out["mode"] == "check-only"
    assert "calibrating" not in res.stderr  # no fitting progress bar for a check (issue 18)
    assert {r["run"] for r in out["runs"]} == set(POTATO_RUNS)
    for r in out["runs"]:
        for k in ("split", "descent_rate_ratio", "peak_fz_ratio", "peak_fy_ratio", "y_amplitude_ratio",
                  "real_fy_asymmetry", "sim_fy_asymmetry"):
            assert k in r
    assert set(out["classes"]["potato"]["median_ratio"]) == {"descent_rate", "peak_fz", "peak_fy",
                                                             "y_amplitude"}
    # Every described gain agrees with what the logs identify, so nothing is flagged.
    assert {g["run"] for g in out["gains"]} == set(POTATO_RUNS)
    for g in out["gains"]:
        assert g["source"] == "identified" and g["conflict"] is None
        assert g["k_a_identified"] == pytest.approx(g["k_a_described"], rel=0.02)


def test_other_settings_get_their_own_report_folder_and_the_same_settings_the_same(real_home):
    """A calibration's default report folder carries a hash of its settings and priors: a second
    calibration with other settings (here the replays' start) no longer replaces the first one's
    report, and the same settings again land in the same folder."""
    def check(*extra):
        res = runner.invoke(app, ["--json", "--home", str(real_home), "calibrate", "--dataset", "yumi@v1",
                                  "--object", "potato", "--check-only", *extra])
        assert res.exit_code == 0, res.output
        return Path(json.loads(res.stdout)["report"]).parent

    contact, preload = check(), check("--start", "preload")
    assert contact != preload and contact.name.startswith("calibrate-potato-yumi-v1-s0-")
    assert json.loads((contact / "calibration.json").read_text())["mode"] == "check-only"
    assert (contact / "report.md").is_file() and (preload / "report.md").is_file()
    before = (contact / "calibration.json").read_bytes()
    assert check() == contact and (contact / "calibration.json").read_bytes() == before


def test_calibrate_errors_exit_2(real_home):
    for args, msg in ((["--dataset", "nope@v1", "--object", "potato"], "does not exist"),
                      (["--dataset", "yumi@v1", "--object", "cake"], "no real runs"),
                      (["--dataset", "yumi@v1", "--object", "potato", "--fit-fraction", "1.5"], "between"),
                      (["--dataset", "yumi@v1", "--object", "potato", "--out", "p.toml"], "is a folder"),
                      (["--dataset", "yumi@v1", "--object", "potato", "--object", "potato"], "named twice"),
                      (["--dataset", "yumi@v1", "--object", "potato", "--transfer"], "two classes"),
                      (["--dataset", "yumi@v1", "--object", "potato", "--gain", "guess"], "or described"),
                      (["--dataset", "yumi@v1", "--object", "potato", "--rig-factors", "hue"], "factors"),
                      (["--dataset", "yumi@v1", "--object", "potato", "--rig-bound", "1"], "above 1")):
        res = runner.invoke(app, ["--home", str(real_home), "calibrate", *args])
        assert res.exit_code == 2 and msg in res.stderr, res.output


def test_rig_bound_sets_the_rig_factors_search_box():
    """`--rig-bound B` bounds each rig-wide log-multiplier by log B and nothing else."""
    from cutlab.calibrate.fit import RIG_BOUND, ClassRuns, Problem
    from cutlab.calibrate.report import _at_bound

    potato = builtin_objects()["potato"]
    classes = {"potato": ClassRuns(potato, ())}
    narrow = Problem(classes, ("toughness_scale", "friction_scale"), RigConfig(), 0)
    wide = dataclasses.replace(narrow, rig_bound=36.0)
    assert narrow.bounds()[:2] == pytest.approx([np.log(RIG_BOUND)] * 2)
    assert wide.bounds()[:2] == pytest.approx([np.log(36.0)] * 2)
    assert np.array_equal(narrow.bounds()[2:], wide.bounds()[2:])  # the per-class boxes stay
    assert _at_bound(1 / 6, 6.0) and _at_bound(6.0, 6.0) and not _at_bound(1 / 6, 36.0)
    assert not _at_bound(1.0, 6.0) and not _at_bound(0.2, None)


def test_scaled_class_keeps_static_above_kinetic():
    from cutlab.rig.objects import scaled_class

    cls = builtin_objects()["carrot"]
    names = cls.material_parameters()
    x = np.zeros(len(names))
    x[names.index("kinetic_friction")] = np.log(3.0)
    x[names.index("static_friction")] = np.log(1 / 3.0)
    out = scaled_class(cls, x)
    assert all(layer.static_friction >= layer.kinetic_friction for layer in out.layers)
    assert dataclasses.replace(out, layers=cls.layers) == cls


def test_a_killed_calibrations_temporaries_are_removed_by_the_next_run(real_home, tmp_path):
    """A calibration killed while writing its report leaves a `.report.md.<pid>.part` (seen in
    tests/test_kill_workers.py); the next run in that folder removes what dead writers left, and
    keeps what a live writer is writing."""
    import os
    import subprocess
    import sys

    args = ["--json", "--home", str(real_home), "calibrate", "--dataset", "yumi@v1", "--object", "potato",
            "--check-only", "--out", str(tmp_path / "out")]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    report_dir = Path(json.loads(res.stdout)["report"]).parent
    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True, check=True).stdout)
    left = [report_dir / f".report.md.{dead}.part", report_dir / "figures" / f".overlay.png.{dead}.part",
            tmp_path / "out" / f".potato.toml.{dead}.part"]
    live = report_dir / f".notes.md.{os.getpid()}.part"
    for p in (*left, live):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"half")
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert not [p for p in left if p.exists()] and live.exists()
