"""Campaign report: a tiny campaign of synthetic trial logs; files, figures, verdicts, missing logs."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from cutlab.errors import InputError
from cutlab.eval.report import ReportCampaign, stall_onset, write_report
from cutlab.logs.trial_mcap import write_trial
from cutlab.trial import TrialRecord

RATE = 100.0  # Hz
SEEDS = (1001, 1002, 1003)
RIG = {"critical_force": 10.0, "stop_force": 15.0, "table_height": 0.0, "control_rate": RATE}
HEIGHT = {"carrot": 0.025, "cucumber": 0.04, "potato": 0.05}  # m

# (object, controller, seed) -> outcome, cutting rate (mm/s). Cucumber: mpc faster on every seed;
# carrot: the baseline faster on every seed; seed 1002 of carrot is the force-critical pair (mpc
# stopped by the supervisor, the baseline stalled until the time limit).
PLAN = {
    ("cucumber", "mpc", 1001): ("cut_through", 10.0),
    ("cucumber", "mpc", 1002): ("cut_through", 12.0),
    ("cucumber", "mpc", 1003): ("cut_through", 11.0),
    ("cucumber", "baseline", 1001): ("cut_through", 8.0),
    ("cucumber", "baseline", 1002): ("cut_through", 9.0),
    ("cucumber", "baseline", 1003): ("cut_through", 9.5),
    ("carrot", "mpc", 1001): ("cut_through", 2.0),
    ("carrot", "mpc", 1002): ("protective_stop", 0.8),
    ("carrot", "mpc", 1003): ("cut_through", 2.5),
    ("carrot", "baseline", 1001): ("cut_through", 3.0),
    ("carrot", "baseline", 1002): ("time_limit", 1.0),
    ("carrot", "baseline", 1003): ("cut_through", 2.8),
}


def _record(obj: str, ctrl: str, seed: int, outcome: str) -> tuple[TrialRecord, dict]:
    """A short synthetic trial: sawing in Y, descending in Z, |F_s| shaped by the outcome."""
    duration = {"cut_through": 2.0, "protective_stop": 3.0, "time_limit": 8.0}[outcome]
    n = int(duration * RATE)
    t = np.arange(n) / RATE
    h = HEIGHT[obj]
    if outcome == "time_limit":  # descends 2 mm in 1 s, then stalls for 7 s
        depth = np.minimum(t, 1.0) * 2e-3
    else:
        depth = h * t / t[-1] if outcome == "cut_through" else 1e-3 * t
    fz = 4.0 + 2.0 * np.sin(2 * np.pi * 2 * t)
    if outcome == "protective_stop":  # over 10 N from 2.0 s, over 15 N for the last 0.3 s
        fz = np.where(t >= 2.0, 12.0, fz)
        fz = np.where(t >= t[-1] - 0.3, 16.0, fz)
    force = np.column_stack([np.zeros(n), 0.5 * np.sin(2 * np.pi * t), fz])
    position = np.column_stack([np.zeros(n), 5e-3 * np.sin(2 * np.pi * t), h + 2e-3 - depth])
    stops = int(outcome == "protective_stop")
    metrics = {"completed": outcome == "cut_through", "outcome": outcome, "protective_stops": stops,
               "peak_force_n": float(np.linalg.norm(force, axis=1).max())}
    record = TrialRecord(
        t_ns=np.round(t * 1e9).astype(np.int64),
        position=position,
        orientation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        force=force,
        torque=np.zeros((n, 3)),
        reference_force=np.column_stack([np.zeros(n), 2.0 * np.sign(np.sin(4 * t)), 5.0 + t]),
        cmd_vel=np.zeros((n, 3)),
        desired_position=position.copy() if ctrl == "baseline" else None,
        sim={"cut_depth": depth},
        metadata={"object": obj, "seed": seed, "controller": {"name": ctrl, "params": {}}, "rig": RIG,
                  "outcome": metrics},
    )
    return record, metrics


def _campaign(folder: Path, plan: dict) -> tuple[pd.DataFrame, dict]:
    """Write the plan's trial logs into ``folder/trials`` and return (results, campaign)."""
    (folder / "trials").mkdir(parents=True)
    rows = []
    for (obj, ctrl, seed), (outcome, rate) in plan.items():
        record, m = _record(obj, ctrl, seed, outcome)
        rel = f"trials/{obj}-{ctrl}-s{seed}.mcap"
        write_trial(folder / rel, record)
        critical = float((np.linalg.norm(record.force, axis=1) > 10.0).sum() / RATE)
        rows.append({"object": obj, "controller": ctrl, "seed": seed, "completed": m["completed"],
                     "outcome": outcome, "cutting_rate_mm_s": rate,
                     "cut_time_s": record.duration_s if m["completed"] else np.nan,
                     "cut_depth_mm": 1e3 * float(record.sim["cut_depth"][-1]),
                     "object_height_mm": 1e3 * HEIGHT[obj], "peak_force_n": m["peak_force_n"],
                     "critical_time_s": critical, "protective_stops": m["protective_stops"],
                     "contact_time_s": 0.1,
                     "mpc_latency_p50_ms": 30.0 if ctrl != "baseline" else np.nan,
                     "mpc_latency_p99_ms": 60.0 if ctrl != "baseline" else np.nan,
                     "mpc_fallbacks": 0, "seen": obj == "cucumber", "trial_file": rel, "wall_time_s": 1.0})
    campaign = {"id": "c-test", "name": "tiny", "runs": ["run-7"], "seeds": list(SEEDS),
                "objects": sorted({k[0] for k in plan}, key=lambda o: o != "cucumber"),
                "controllers": ["mpc", "baseline"],
                "tuning": {"cucumber": {"stiffness": 812.345678, "depth_rate": 0.004}, "carrot": {"k": 3}},
                "rig": RIG}
    return pd.DataFrame(rows), campaign


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("campaign")
    results, campaign = _campaign(folder, PLAN)
    # The MPC sidecar of the stopped trial: a flat predicted Z over a 20-sample horizon.
    rec_t = np.arange(0, 300, 10, dtype=np.int64) * 10_000_000
    predicted = np.zeros((rec_t.size, 20, 3))
    predicted[:, :, 2] = 0.02
    np.savez(folder / "trials/carrot-mpc-s1002.mpc.npz", t_ns=rec_t, predicted=predicted,
             reference=np.zeros((rec_t.size, 3)), cost=np.zeros(rec_t.size),
             latency_s=np.zeros(rec_t.size), fallback=np.zeros(rec_t.size))
    return folder, write_report(folder, results, ReportCampaign.from_json(campaign))


def _table(markdown: str, header_word: str) -> list[list[str]]:
    """Rows (cells) of the first markdown table whose header holds ``header_word``."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|") and header_word in line)
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip("|"))])
    return [rows[0], *rows[2:]]


def test_files_and_figures(report):
    folder, out = report
    assert out.markdown == folder / "report.md" and out.markdown.is_file()
    assert out.html == folder / "report.html" and out.html.is_file()
    names = [p.name for p in out.figures]
    # cucumber had no event
    assert names == ["cutting-rate.png", "rate-vs-critical.png", "force-critical-carrot.png"]
    for path in out.figures:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = imread(path)
        assert image.shape[0] > 200 and image.shape[1] > 300
    assert not list(folder.glob("**/*.part"))


def test_html_is_self_contained(report):
    folder, out = report
    text = out.html.read_text()
    sources = re.findall(r'src="([^"]*)"', text)
    assert len(sources) == len(out.figures)
    assert all(s.startswith("data:image/png;base64,") for s in sources)
    assert "<link" not in text and "<script" not in text and "http" not in text
    inlined = base64.b64decode(sources[0].split(",", 1)[1])
    assert inlined == (folder / "figures/cutting-rate.png").read_bytes()


def test_header_and_tuning(report):
    md = report[1].markdown.read_text()
    assert md.startswith("# Evaluation campaign `c-test`: tiny")
    assert "`run-7`" in md and "[1001, 1002, 1003]" in md
    assert "`cucumber`: stiffness: 812.3, depth_rate: 0.004" in md


def test_faster_controller_per_class(report):
    _, out = report
    assert out.faster == {"cucumber": "mpc", "carrot": "baseline"}
    md = out.markdown.read_text()
    header, *rows = _table(md, "faster")
    faster = {r[0]: r[header.index("faster")] for r in rows}
    assert faster == {"cucumber": "mpc", "carrot (unseen)": "baseline"}
    diff = {r[0]: float(r[header.index("mean diff (mm/s)")]) for r in rows}
    assert diff["cucumber"] == pytest.approx((2.0 + 3.0 + 1.5) / 3, abs=0.005)
    assert diff["carrot (unseen)"] == pytest.approx((-1.0 - 0.2 - 0.3) / 3, abs=0.005)
    assert "**cucumber**: `mpc` cut faster than `baseline`" in md
    assert "**carrot**: `baseline` cut faster than `mpc`" in md
    # The main table: mean ± std (k/n), unseen classes marked.
    _, *rows = _table(md, "| class | mpc | baseline |")
    cells = {r[0]: r[1:] for r in rows}
    assert cells["cucumber"] == ["11.00 ± 1.00 (3/3)", "8.83 ± 0.76 (3/3)"]
    assert cells["carrot (unseen)"][0].endswith("(2/3)")


def test_seen_unseen_table(report):
    md = report[1].markdown.read_text()
    _, *rows = _table(md, "seen classes")
    cells = {r[0]: r[1:] for r in rows}
    assert cells["mpc"] == ["11.00 (3)", "1.77 (3)"]
    assert cells["baseline"] == ["8.83 (3)", "2.27 (3)"]


def test_force_critical_section(report):
    md = report[1].markdown.read_text()
    section = md.split("## Force-critical points", 1)[1].split("\n## ", 1)[0]
    assert "### carrot (unseen)" in section and "### cucumber" not in section
    assert "Representative seed 1002" in section
    header, *rows = _table(section, "protective stops")
    per = {r[0]: dict(zip(header, r, strict=True)) for r in rows}
    assert per["mpc"]["protective stops"] == "1" and per["baseline"]["protective stops"] == "0"
    assert per["baseline"]["stalls (time limit)"] == "1"
    header, *rows = _table(section, "stall onset (s)")
    inst = {r[0]: dict(zip(header, r, strict=True)) for r in rows}
    assert inst["mpc"]["protective stop (s)"] == "2.99"  # the stopped trial's last sample
    assert inst["mpc"]["first critical (s)"] == "2.00"
    assert float(inst["mpc"]["critical time (s)"]) == pytest.approx(1.0, abs=0.011)
    assert float(inst["baseline"]["stall onset (s)"]) == pytest.approx(0.76, abs=0.011)
    assert inst["baseline"]["protective stop (s)"] == "–"
    assert "No potato trials" in md


def test_missing_logs_are_reported_not_fatal(tmp_path):
    plan = {k: v for k, v in PLAN.items() if k[0] == "carrot"}
    plan[("potato", "mpc", 1001)] = ("cut_through", 4.0)
    plan[("potato", "baseline", 1001)] = ("time_limit", 1.0)
    results, campaign = _campaign(tmp_path, plan)
    out = write_report(tmp_path, results, ReportCampaign.from_json(campaign))
    assert (tmp_path / "figures/potato-positions.png").is_file()
    assert "force-critical-potato.png" in [p.name for p in out.figures]  # the baseline stalled
    md = out.markdown.read_text()
    assert "**potato**: `mpc` cut faster than `baseline` by 3.00 mm/s on the one paired seed" in md
    header, *rows = _table(md, "CI excludes 0")
    potato = next(r for r in rows if r[0].startswith("potato"))
    assert potato[header.index("95% CI")] == "[–, –]" and potato[header.index("CI excludes 0")] == "–"
    (tmp_path / "trials/carrot-mpc-s1002.mcap").unlink()
    (tmp_path / "trials/potato-baseline-s1001.mcap").unlink()
    (tmp_path / "trials/potato-mpc-s1001.mcap").write_bytes(b"not an mcap")
    out = write_report(tmp_path, results, ReportCampaign.from_json(campaign))
    md = out.markdown.read_text()
    assert "`mpc`, seed 1002: trial log `trials/carrot-mpc-s1002.mcap` is missing" in md
    assert "trial log `trials/potato-mpc-s1001.mcap` is unreadable" in md
    assert "No potato trial log could be read: figure skipped." in md
    # The carrot figure keeps the baseline column; the potato figures are gone from the folder.
    assert sorted(p.name for p in out.figures) == ["cutting-rate.png", "force-critical-carrot.png",
                                                   "rate-vs-critical.png"]
    assert not (tmp_path / "figures/potato-positions.png").exists()
    assert not (tmp_path / "figures/force-critical-potato.png").exists()


def test_bad_results(tmp_path):
    df = pd.DataFrame({"object": ["a", "a"], "controller": ["mpc", "mpc"], "seed": [1, 1],
                       "completed": [True, True], "cutting_rate_mm_s": [1.0, 2.0]})
    with pytest.raises(InputError, match="more than one trial"):
        write_report(tmp_path, df, ReportCampaign())
    with pytest.raises(InputError, match="missing columns"):
        write_report(tmp_path, df.drop(columns=["seed"]), ReportCampaign())


def test_stall_onset_closed_form():
    t = np.arange(0, 20.0, 0.01)
    depth = 1e-3 * np.minimum(t, 10.0)  # 1 mm/s for 10 s, then flat
    # The last stall window starts where the depth is within 0.5 mm of its final 10 mm.
    assert stall_onset(t, depth) == pytest.approx(9.5, abs=0.011)
    assert stall_onset(t, 1e-3 * t) is None  # always advancing
    assert stall_onset(t[:400], np.zeros(400)) is None  # flat, but only 4 s long
    # A stall in the middle, then progress: the middle window is the last one.
    mid = 1e-3 * np.where(t < 5, t, np.where(t < 12, 5.0, 5.0 + (t - 12)))
    assert stall_onset(t, mid) == pytest.approx(4.5, abs=0.011)
    # The approach before contact is no stall (issue 18): 8 s at depth 0, then 0.7 mm/s.
    approach = 1e-3 * np.maximum(0.0, 0.7 * (t - 8.0))
    assert stall_onset(t, approach) is None
    assert stall_onset(t, np.zeros_like(t)) is None  # never touched
    # A stall after contact is still found, timed from the trial's start.
    late = 1e-3 * np.clip(t - 8.0, 0.0, 3.0)  # cuts 3 mm from 8 s to 11 s, then stuck
    assert stall_onset(t, late) == pytest.approx(10.5, abs=0.011)


def test_protocol_and_tuning_tables_and_model_quality(tmp_path):
    """Rough edge of issue 18: the protocol and tuned parameters were inline dicts cut off at 400
    characters; they are tables now, complete, and the report has the model's quality."""
    from cutlab.config import to_table
    from cutlab.eval.report.model_section import model_quality
    from cutlab.model.evaluate import PLOT, EvaluationDoc
    from cutlab.model.train import CURVES
    from cutlab.mpc.controller import MpcConfig
    from cutlab.rig.config import RigConfig
    from tests.eval.campaign_helpers import tiny_run

    folder = tmp_path / "campaign"
    results, campaign = _campaign(folder, PLAN)
    mpc = to_table(MpcConfig())
    tuned_mpc = {**mpc, "k_a": 0.0031, "weights": {**mpc["weights"], "c_saw": 2.5}}
    summary = {"candidate": 4, "candidates": 8, "method": "halving", "mean_rate_mm_s": 3.25,
               "default_mean_rate_mm_s": 2.5, "completed": 3, "trials": 3}
    campaign["protocol"] = {"runs": ["run-7"], "model_manifests": ["ab" * 32], "mpc": mpc,
                            "rig": to_table(RigConfig()), "tuning": {"candidates": 8, "method": "halving"}}
    campaign["tuning"] = {
        "baseline": {o: {**summary, "params": {"k_a": 0.002 if o == "carrot" else 0.005, "kp_y": 1.0}}
                     for o in ("cucumber", "carrot")},
        "mpc": {"mpc": {**summary, "params": tuned_mpc}}}
    run_dir = tmp_path / "runs" / tiny_run(tmp_path)
    table = {"model": (0.1, 0.2), "zero": (1.0, 2.0), "constant_velocity": (0.5, 0.9), "linear": (0.2, 0.4)}
    EvaluationDoc(run_id="tiny", dataset="x@v1", pre="pre-tiny", split="test", horizon=2, windows=42,
                  horizon_rmse_mm=table).save(run_dir)
    png = b"\x89PNG\r\n\x1a\n" + b"curves"
    (run_dir / CURVES).write_bytes(png)
    (run_dir / PLOT).write_bytes(png + b"error")
    out = write_report(folder, results, ReportCampaign.from_json(campaign), models=[model_quality(run_dir)])
    md = out.markdown.read_text()
    assert "…" not in md
    protocol = {r[0]: r[1] for r in _table(md, "settings")[1:]}
    assert set(protocol) == {"`campaign`", "`mpc`", "`rig`", "`rig.robot`", "`rig.knife`", "`rig.sensor`",
                             "`tuning`"}
    for key in ("samples", "weights.c_cut", "optimizer.saw_fraction", "carry_hidden"):  # nothing cut off
        assert f"`{key}` " in protocol["`mpc`"]
    assert "`model_manifests` abababababab," not in protocol["`campaign`"]  # a sha256 by its prefix
    assert "`model_manifests` abababababab" in protocol["`campaign`"]
    baseline = _table(md, "`cucumber`")
    assert baseline[0][1:] == ["`cucumber`", "`carrot`"]
    rows = {r[0]: r[1:] for r in baseline[1:]}
    assert rows["`k_a`"] == ["0.005", "0.002"] and rows["chosen candidate"] == ["4", "4"]
    assert rows["rate on tuning seeds (mm/s)"] == ["3.25", "3.25"]
    mpc_rows = {r[0]: r[1:] for r in _table(md, "|  | `mpc` |")[1:]}
    # Only what the tuning changed from the protocol's table: K_a and one weight.
    assert {k for k in mpc_rows if k.startswith("`")} == {"`k_a`", "`weights.c_saw`"}
    assert mpc_rows["`weights.c_saw`"] == ["2.5"]

    assert "## Model quality" in md
    quality = _table(md, "| run | dataset")
    assert quality[1][0] == "`tiny`" and quality[1][1] == "`x@v1`"
    errors = {r[0]: r[1:] for r in _table(md, "block 1")[1:]}
    assert list(errors) == ["`model`", "`zero`", "`constant_velocity`", "`linear`"]
    assert errors["`model`"] == ["0.100", "0.200"] and "(test, 42 windows)" in md
    assert (folder / "figures" / "model-tiny-curves.png").read_bytes() == png
    assert (folder / "figures" / "model-tiny-error.png").read_bytes() == png + b"error"
    # A later report without the models drops their figures (no stale files).
    write_report(folder, results, ReportCampaign.from_json(campaign))
    assert not list((folder / "figures").glob("model-*.png"))


def test_report_campaign_from_any_campaign_json():
    """campaign.json of format 2 named one ``run``; a partial one leaves the rig's defaults; a rig
    threshold that is not a number is named."""
    from cutlab.rig.config import RigConfig

    old = ReportCampaign.from_json({"id": "c", "run": "r-1", "objects": [{"name": "cake"}, "carrot"],
                                    "rig": {"critical_force": 12}})
    assert old.runs == ("r-1",) and old.objects == ("cake", "carrot") and old.critical_force == 12.0
    assert old.stop_force == RigConfig().stop_force and old.seeds is None
    with pytest.raises(InputError, match=r"rig\.stop_force must be a number"):
        ReportCampaign.from_json({"rig": {"stop_force": "high"}})


def test_faster_is_only_among_controllers_that_cut_through(tmp_path):
    plan = {("carrot", "mpc", s): ("time_limit", 2.0) for s in SEEDS}  # deeper in its time, never through
    plan |= {("carrot", "baseline", s): ("time_limit", 1.0) for s in SEEDS}
    plan |= {("potato", "mpc", s): ("time_limit", 9.0) for s in SEEDS}
    plan |= {("potato", "baseline", s): ("cut_through" if s == 1001 else "time_limit", 1.0) for s in SEEDS}
    results, campaign = _campaign(tmp_path, plan)
    out = write_report(tmp_path, results, ReportCampaign.from_json(campaign))
    assert out.faster == {"carrot": "neither completed", "potato": "baseline"}
    assert out.comparisons["carrot"].better == "mpc" and out.comparisons["potato"].better == "mpc"
    md = out.markdown.read_text()
    assert "**carrot**: neither `mpc` nor `baseline` cut through a trial" in md
    assert "**potato**: only `baseline` cut through a trial." in md
