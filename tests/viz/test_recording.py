"""Rerun recordings of trial logs: the file verifies, and what was logged is what the trials hold."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
import typer
from typer.testing import CliRunner

from cutlab.cli import root as root_callback
from cutlab.cli import view
from cutlab.errors import InputError
from cutlab.logs.trial_mcap import write_log
from cutlab.trial import Series, TrialRecord, record_to_log
from cutlab.viz import view as viz_view
from cutlab.viz.recording import TIMELINE, TrialEntry, entry_for, verify_recording, write_recording

N = 400  # samples at 100 Hz
T0_NS = 5_000_000  # the record starts 5 ms into the log: trial_time must start at 0 anyway
STEP = 10  # one MPC step every 10 samples
P = 20  # predicted samples per MPC step

runner = CliRunner()


def make_record(obj: str, controller: str, seed: int, kind: str, rng: np.random.Generator) -> TrialRecord:
    t = T0_NS + np.arange(N, dtype=np.int64) * 10_000_000
    s = np.arange(N) / 100.0
    position = np.column_stack([np.zeros(N), 0.02 * np.sin(s), 0.05 - 0.005 * s])
    depth = np.clip(0.03 - position[:, 2], 0.0, None)
    return TrialRecord(
        t_ns=t, position=position, orientation=np.tile([0.0, 0.0, 0.0, 1.0], (N, 1)),
        force=rng.normal(size=(N, 3)), torque=rng.normal(size=(N, 3)),
        reference_force=np.column_stack([np.zeros(N), rng.normal(size=(N, 2))]),
        cmd_vel=rng.normal(size=(N, 3)) * 1e-3,
        sim={"cut_depth": depth},
        metadata={
            "object": obj, "seed": seed, "controller": {"name": controller, "params": {}},
            "rig": {"table_height": 0.0, "critical_force": 10.0, "stop_force": 15.0,
                    "knife": {"blade_length": 0.2, "blade_height": 0.04, "blade_thickness": 0.002}},
            "object_instance": {"class": obj, "seed": seed, "y_offset_m": 0.001,
                                "instance": {"name": obj, "shape": {"kind": kind, "width": 0.03,
                                                                    "height": 0.03}}},
            "outcome": {"object": obj, "seed": seed, "outcome": "cut_through", "completed": True,
                        "cutting_rate_mm_s": 4.2, "peak_force_n": 8.5, "cut_time_s": 3.9},
        },
    )


def write_mpc_trial(folder: Path, rng: np.random.Generator) -> tuple[Path, TrialRecord, dict]:
    """An MPC trial: its log with aux series and its sidecar, both one sample per MPC step."""
    record = make_record("carrot", "mpc", 1001, "circle", rng)
    steps = record.t_ns[::STEP]
    s = len(steps)
    sidecar = {"t_ns": steps, "predicted": rng.normal(size=(s, P, 3)) * 0.01,
               "reference": rng.normal(size=(s, 3)), "cost": rng.random(s),
               "latency_s": 0.01 + 0.01 * rng.random(s), "fallback": np.zeros(s)}
    log = record_to_log(record)
    log.aux = {"mpc_cost": Series(steps, sidecar["cost"][:, None]),
               "mpc_latency_s": Series(steps, sidecar["latency_s"][:, None]),
               "mpc_fallback": Series(steps, sidecar["fallback"][:, None])}
    mcap = folder / "carrot-mpc-s1001.mcap"
    write_log(mcap, log)
    np.savez(folder / "carrot-mpc-s1001.mpc.npz", **sidecar)
    return mcap, record, sidecar


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    folder = tmp_path_factory.mktemp("trials")
    rng = np.random.default_rng(7)
    mpc_path, mpc_record, sidecar = write_mpc_trial(folder, rng)
    base_record = make_record("potato", "baseline", 1002, "box", rng)
    base_path = folder / "potato-baseline-s1002.mcap"
    write_log(base_path, record_to_log(base_record))
    return folder, (mpc_path, mpc_record, sidecar), (base_path, base_record)


@pytest.fixture(scope="module")
def recording(trials):
    folder, (mpc_path, _, _), (base_path, _) = trials
    entries = [entry_for(mpc_path), entry_for(base_path)]
    out = write_recording(folder / "both.rrd", entries)
    rr_reader = rr.chunk.RrdReader(out)
    return out, entries, rr_reader, rr_reader.stream().to_chunks()


def temporal(chunks, entity: str) -> pa.Table:
    """All temporal rows logged at ``entity``, sorted by trial_time."""
    batches = [c.to_record_batch() for c in chunks if c.entity_path == entity and not c.is_static]
    assert batches, f"nothing temporal logged at {entity}"
    table = pa.Table.from_batches(batches) if len({b.schema for b in batches}) == 1 else \
        pa.concat_tables([pa.Table.from_batches([b]) for b in batches], promote_options="default")
    return table.sort_by(TIMELINE)


def column(table: pa.Table, suffix: str) -> np.ndarray:
    """The one column whose name ends with ``suffix``, as a float array (rows x values)."""
    names = [n for n in table.column_names if n.endswith(suffix)]
    assert len(names) == 1, (suffix, table.column_names)
    return np.array(table.column(names[0]).to_pylist(), dtype=np.float64)


def trial_seconds(table: pa.Table) -> np.ndarray:
    return table.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9


def test_recording_verifies_and_has_blueprint(recording):
    out, _, reader, _ = recording
    verify_recording(out)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    assert not list(out.parent.glob(".both.rrd.*.part"))


def test_entities_of_both_trials(recording):
    _, entries, _, chunks = recording
    assert [e.label for e in entries] == ["carrot/mpc/s1001", "potato/baseline/s1002"]
    assert entries[0].sidecar is not None and entries[1].sidecar is None
    paths = {c.entity_path for c in chunks}
    common = ["scene/table", "scene/object", "scene/cut", "scene/knife", "scene/edge_path",
              "forces/F_s", "forces/F_r", "motion/position", "motion/cut_depth", "summary"]
    for root in ("/trials/carrot/mpc/s1001", "/trials/potato/baseline/s1002"):
        assert {f"{root}/{p}" for p in common} <= paths
    mpc = {"scene/predicted", "mpc/cost", "mpc/latency_ms"}
    assert {f"/trials/carrot/mpc/s1001/{p}" for p in mpc} <= paths
    assert not {f"/trials/potato/baseline/s1002/{p}" for p in mpc} & paths


def test_signals_equal_the_record(trials, recording):
    _, (_, record, sidecar), _ = trials
    chunks = recording[3]
    root = "/trials/carrot/mpc/s1001"
    fs = temporal(chunks, f"{root}/forces/F_s")
    assert fs.num_rows == len(record)
    np.testing.assert_array_equal(column(fs, "scalars"), record.force)
    t = trial_seconds(fs)
    assert t[0] == 0.0 and t[-1] == pytest.approx(record.duration_s)
    np.testing.assert_array_equal(column(temporal(chunks, f"{root}/forces/F_r"), "scalars"),
                                  record.reference_force[:, 1:])
    np.testing.assert_allclose(column(temporal(chunks, f"{root}/motion/position"), "scalars"),
                               1e3 * record.position[:, 1:])
    knife = temporal(chunks, f"{root}/scene/knife")
    assert knife.num_rows == len(record)
    np.testing.assert_allclose(column(knife, "translation").reshape(-1, 3), record.position, atol=1e-7)
    cut = temporal(chunks, f"{root}/scene/cut")
    half = column(cut, "half_sizes").reshape(len(record), 3)
    np.testing.assert_allclose(2 * half[:, 2], record.sim["cut_depth"], atol=1e-7)

    steps = len(sidecar["t_ns"])
    cost = temporal(chunks, f"{root}/mpc/cost")
    np.testing.assert_array_equal(column(cost, "scalars")[:, 0], sidecar["cost"])
    np.testing.assert_allclose(trial_seconds(cost), (sidecar["t_ns"] - T0_NS) * 1e-9)
    latency = temporal(chunks, f"{root}/mpc/latency_ms")
    np.testing.assert_allclose(column(latency, "scalars")[:, 0], 1e3 * sidecar["latency_s"])
    predicted = temporal(chunks, f"{root}/scene/predicted")
    assert predicted.num_rows == steps
    strips = np.array(predicted.column(predicted.column_names[-1]).to_pylist(), dtype=np.float64)
    np.testing.assert_allclose(strips.reshape(steps, P, 3), sidecar["predicted"], atol=1e-7)


def test_summary_holds_the_outcome(recording):
    chunks = recording[3]
    docs = [c.to_record_batch() for c in chunks if c.entity_path == "/trials/carrot/mpc/s1001/summary"]
    text = str(docs[0].column(next(n for n in docs[0].schema.names if n.endswith("text")))[0])
    assert "carrot/mpc/s1001" in text and "| outcome | cut_through |" in text
    assert "| cutting_rate_mm_s | 4.2 |" in text


def test_mpc_series_come_from_aux_else_from_the_sidecar(trials, tmp_path):
    _, (_, record, sidecar), _ = trials
    steps = sidecar["t_ns"]
    npz = trials[0] / "carrot-mpc-s1001.mpc.npz"
    plain = tmp_path / "plain.mcap"  # no aux topics: cost and latency from the sidecar
    write_log(plain, record_to_log(TrialRecord(**{**vars(record), "aux": {}})))
    doubled = tmp_path / "doubled.mcap"  # aux differs from the sidecar: aux wins
    log = record_to_log(TrialRecord(**{**vars(record), "aux": {}}))
    log.aux = {"mpc_cost": Series(steps, 2 * sidecar["cost"][:, None])}
    write_log(doubled, log)
    for mcap, want_cost in ((plain, sidecar["cost"]), (doubled, 2 * sidecar["cost"])):
        out = write_recording(tmp_path / f"{mcap.stem}.rrd", [TrialEntry("c", mcap, npz)])
        chunks = rr.chunk.RrdReader(out).stream().to_chunks()
        cost = temporal(chunks, "/trials/carrot/mpc/s1001/mpc/cost")
        np.testing.assert_array_equal(column(cost, "scalars")[:, 0], want_cost)
        latency = temporal(chunks, "/trials/carrot/mpc/s1001/mpc/latency_ms")
        np.testing.assert_allclose(column(latency, "scalars")[:, 0], 1e3 * sidecar["latency_s"])


def test_duplicate_trial_and_bad_sidecar_are_input_errors(trials, tmp_path):
    _, (mpc_path, _, _), _ = trials
    entry = TrialEntry("a", mpc_path, None)
    with pytest.raises(InputError, match="also"):
        write_recording(tmp_path / "dup.rrd", [entry, entry])
    bad = tmp_path / "bad.mpc.npz"
    np.savez(bad, t_ns=np.arange(3), predicted=np.zeros((2, 4, 3)), cost=np.zeros(3), latency_s=np.zeros(3))
    with pytest.raises(InputError, match=r"bad\.mpc\.npz.*predicted"):
        write_recording(tmp_path / "bad.rrd", [TrialEntry("a", mpc_path, bad)])
    assert not list(tmp_path.glob("*.rrd*")) and not list(tmp_path.glob(".*.part"))


def test_verify_rejects_junk_and_truncated_files(recording, tmp_path):
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"hello, not a recording")
    with pytest.raises(InputError, match="not a Rerun recording"):
        verify_recording(junk)
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(recording[0].read_bytes()[: recording[0].stat().st_size // 2])
    with pytest.raises(InputError, match=r"cut\.rrd: rerun rrd verify failed"):
        verify_recording(cut)


# ---------------------------------------------------------------------------------- the CLI


def cli() -> typer.Typer:
    """The root callback (``--json``) with the view command, as cutlab.cli registers it."""
    app = typer.Typer()
    app.callback()(root_callback)
    app.command("view")(view.view_command)
    return app


def test_view_save_writes_a_verified_recording(trials, tmp_path):
    _, (mpc_path, _, _), _ = trials
    out = tmp_path / "one.rrd"
    res = runner.invoke(cli(), ["--json", "view", str(mpc_path), "--save", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["recording"] == str(out) and doc["saved"] and doc["viewer_pid"] is None
    verify_recording(out)
    paths = {c.entity_path for c in rr.chunk.RrdReader(out).stream().to_chunks()}
    assert "/trials/carrot/mpc/s1001/scene/predicted" in paths  # the sidecar beside the log was used
    copy = tmp_path / "copy.rrd"
    res = runner.invoke(cli(), ["view", str(out), "--save", str(copy)])
    assert res.exit_code == 0 and res.stdout.strip() == str(copy)
    assert copy.read_bytes() == out.read_bytes()


def test_view_bad_inputs_exit_2_naming_the_file(tmp_path, monkeypatch):
    missing = tmp_path / "nope.mcap"
    res = runner.invoke(cli(), ["view", str(missing), "--save", str(tmp_path / "x.rrd")])
    assert res.exit_code == 2 and str(missing) in res.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 64)
    res = runner.invoke(cli(), ["view", str(junk), "--save", str(tmp_path / "x.rrd")])
    assert res.exit_code == 2 and str(junk) in res.stderr and "Traceback" not in res.output
    fake = tmp_path / "fake.rrd"
    fake.write_text("not rerun")
    res = runner.invoke(cli(), ["view", str(fake), "--save", str(tmp_path / "x.rrd")])
    assert res.exit_code == 2 and "not a Rerun recording" in res.stderr
    assert not (tmp_path / "x.rrd").exists()


def test_view_without_display_suggests_save(trials, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viz_view.sys, "platform", "linux")
    res = runner.invoke(cli(), ["view", str(trials[1][0])])
    assert res.exit_code == 2 and "--save" in res.stderr


def test_view_spawns_the_viewer_on_the_recording(trials, monkeypatch, tmp_path):
    launched = []

    class FakePopen:
        pid = 4242

        def __init__(self, args, **kwargs):
            launched.append(args)

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(viz_view.subprocess, "Popen", FakePopen)
    monkeypatch.setattr(viz_view.tempfile, "tempdir", str(tmp_path))
    res = runner.invoke(cli(), ["--json", "view", str(trials[2][0])])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["viewer_pid"] == 4242 and not doc["saved"]
    assert Path(launched[0][0]).name.startswith("rerun") and launched[0][1] == doc["recording"]
    assert Path(doc["recording"]).parent == tmp_path / "cutlab-view"
    monkeypatch.undo()  # verify_recording runs the real rerun
    verify_recording(Path(doc["recording"]))


# -- real logs: every topic on its own clock (issue 17, defect 1) -----------------------------------

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real-cutting"


def _app() -> typer.Typer:
    from cutlab.cli import app

    return app


def test_a_log_with_a_clock_per_topic_is_recorded_as_recorded(tmp_path):
    """A ROS 2 bag's topics (wrench 250 Hz, pose 125 Hz, jittered) each keep their own times."""
    from tests.ingest.test_ros2 import POSE_TOPIC, WRENCH_TOPIC, signal, write_bag

    bag = write_bag(tmp_path / "bag",
                    [signal(WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", 250.0, 6, seed=1),
                     signal(POSE_TOPIC, "geometry_msgs/msg/PoseStamped", 125.0, 7, seed=2)])
    home = tmp_path / "home"
    res = runner.invoke(_app(), ["--home", str(home), "--json", "ingest", str(bag), "--object", "potato"])
    assert res.exit_code == 0, res.output
    trial_id = json.loads(res.stdout)["files"][0]["trial_id"]
    out = tmp_path / "bag.rrd"
    res = runner.invoke(_app(), ["--home", str(home), "view", trial_id[:10], "--save", str(out)])
    assert res.exit_code == 0, res.output  # a trial id names the stored log
    verify_recording(out)
    from cutlab.logs.trial_mcap import read_log
    from cutlab.paths import Home

    log = read_log(Home(home).trial_path(trial_id))
    chunks = rr.chunk.RrdReader(out).stream().to_chunks()
    root = f"/trials/potato/unknown/{bag.name}"
    fs, pos = temporal(chunks, f"{root}/forces/F_s"), temporal(chunks, f"{root}/motion/position")
    wrench, pose = log.series["wrench"], log.series["ee_pose"]
    assert (fs.num_rows, pos.num_rows) == (len(wrench), len(pose)) == (500, 250)
    t0 = min(wrench.t_ns[0], pose.t_ns[0])
    np.testing.assert_allclose(trial_seconds(fs), (wrench.t_ns - t0) * 1e-9)
    np.testing.assert_allclose(trial_seconds(pos), (pose.t_ns - t0) * 1e-9)
    np.testing.assert_array_equal(column(fs, "scalars"), wrench.values[:, :3])


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
def test_every_real_run_views_as_a_verified_recording(tmp_path):
    home = tmp_path / "home"
    res = runner.invoke(_app(), ["--home", str(home), "--json", "ingest", str(REAL), "--descriptions",
                                 str(REAL / "descriptions.csv")])
    assert res.exit_code == 0, res.output
    files = [f for f in json.loads(res.stdout)["files"] if f["status"] != "ignored"]
    assert len(files) == 34  # and README.md and descriptions.csv listed as ignored
    labels = set()
    for f in files:
        out = tmp_path / f"{f['trial_id'][:12]}.rrd"
        res = runner.invoke(_app(), ["--home", str(home), "view", f["trial_id"], "--save", str(out)])
        assert res.exit_code == 0, (f["path"], res.output)
        verify_recording(out)
        labels.add(re.search(r"recording (\S+) \(", res.output).group(1))
    assert len(labels) == 34 and not any("sNone" in label for label in labels)  # each named by its run
