"""validate_log: each way a log can be unfit for the store gives a one-line reason naming it."""

from __future__ import annotations

import numpy as np
import pytest

from cutlab.errors import InputError
from cutlab.ingest.validate import check_metadata, validate_log
from cutlab.logs.trial_mcap import read_log, write_log
from cutlab.trial import ROLE_WIDTHS, Series, TrialLog

T0 = 1_700_000_000_000_000_000


def series(n: int, rate_hz: float, width: int, seed: int = 0) -> Series:
    t = T0 + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    return Series(t, np.random.default_rng(seed).normal(size=(n, width)))


def good_log() -> TrialLog:
    return TrialLog(
        series={
            "wrench": series(250, 250.0, 6),
            "ee_pose": series(125, 125.0, 7, seed=1),
            "reference_force": series(100, 200.0, 3, seed=2),
        },
        sim={"cut_depth": series(50, 100.0, 1)},
        aux={"sawing_target": series(40, 80.0, 3)},
        metadata={"source": "real", "object": "potato", "provenance": {"topics": {"wrench": "/ft"}}},
        attachments={"notes.txt": ("text/plain", b"ok")},
    )


def test_a_good_log_passes_and_can_be_written(tmp_path):
    log = good_log()
    validate_log(log, "run.mcap")
    write_log(tmp_path / "ok.mcap", log)
    validate_log(read_log(tmp_path / "ok.mcap"), "ok.mcap")


def test_rates_at_the_limits_pass():
    log = good_log()
    log.series["wrench"] = series(20, 1.0, 6)  # exactly 1 Hz
    log.series["ee_pose"] = series(4000, 20_000.0, 7)  # exactly 20 kHz, overlapping 0.2 s
    validate_log(log, "x")


def _with(mutate) -> TrialLog:
    log = good_log()
    mutate(log)
    return log


def _nan_at(log: TrialLog, role: str, i: int, value: float = float("nan")) -> None:
    log.series[role].values[i, 2] = value


def _swap(log: TrialLog, role: str, i: int) -> None:
    t = log.series[role].t_ns
    t[[i, i + 1]] = t[[i + 1, i]]


def _repeat(log: TrialLog, role: str, i: int) -> None:
    t = log.series[role].t_ns
    t[i] = t[i - 1]


CASES = {
    "missing wrench": (lambda log: log.series.pop("wrench"), "run.mcap: missing role 'wrench'"),
    "missing ee_pose": (lambda log: log.series.pop("ee_pose"), "run.mcap: missing role 'ee_pose'"),
    "unknown role": (
        lambda log: log.series.update(force=series(10, 100.0, 3)),
        "run.mcap: unknown role 'force'",
    ),
    "nan": (
        lambda log: _nan_at(log, "wrench", 17),
        "run.mcap: NaN or infinite value in 'wrench' at sample 17",
    ),
    "inf": (
        lambda log: _nan_at(log, "ee_pose", 3, float("-inf")),
        "run.mcap: NaN or infinite value in 'ee_pose' at sample 3",
    ),
    "nan in sim": (
        lambda log: log.sim["cut_depth"].values.__setitem__((5, 0), np.nan),
        "run.mcap: NaN or infinite value in 'sim/cut_depth' at sample 5",
    ),
    "decreasing": (
        lambda log: _swap(log, "ee_pose", 41),
        "run.mcap: timestamps not monotonic in 'ee_pose' at sample 42",
    ),
    "repeated": (
        lambda log: _repeat(log, "wrench", 9),
        "run.mcap: timestamps not monotonic in 'wrench' at sample 9",
    ),
    "negative time": (
        lambda log: log.series.update(wrench=Series(np.arange(-5, 245) * 4_000_000, np.zeros((250, 6)))),
        "run.mcap: timestamp out of range in 'wrench' at sample 0",
    ),
    "one sample": (
        lambda log: log.series.update(wrench=series(1, 250.0, 6)),
        "run.mcap: 'wrench' has 1 sample(s), at least 2 are needed",
    ),
    "no samples": (
        lambda log: log.aux.update(x=Series(np.empty(0, np.int64), np.empty((0, 1)))),
        "run.mcap: 'aux/x' has 0 sample(s), at least 2 are needed",
    ),
    "wrong width": (
        lambda log: log.series.update(wrench=series(250, 250.0, 3)),
        "run.mcap: 'wrench' has width 3, expected 6",
    ),
    "sim width 2": (
        lambda log: log.sim.update(blade=series(20, 100.0, 2)),
        "run.mcap: 'sim/blade' has width 2, expected 1 or 3",
    ),
    "values do not match times": (
        lambda log: log.series.update(wrench=Series(series(10, 100.0, 6).t_ns, np.zeros((9, 6)))),
        "run.mcap: values of 'wrench' have shape (9, 6) for 10 timestamps",
    ),
    "float times": (
        lambda log: log.series.update(wrench=Series(np.arange(10) * 0.01, np.zeros((10, 6)))),
        "run.mcap: timestamps of 'wrench' are not a 1-D integer array",
    ),
    "too slow": (
        lambda log: log.series.update(ee_pose=series(3, 0.5, 7)),
        "run.mcap: implausible rate 0.5 Hz in 'ee_pose' (expected 1 Hz to 20 kHz)",
    ),
    "too fast": (
        lambda log: log.series.update(wrench=series(100, 1e6, 6)),
        "run.mcap: implausible rate 1e+06 Hz in 'wrench' (expected 1 Hz to 20 kHz)",
    ),
    "bad aux name": (
        lambda log: log.aux.update({"a/b": series(10, 100.0, 1)}),
        "run.mcap: aux series name 'a/b' is not a valid topic name",
    ),
    "metadata set": (
        lambda log: log.metadata.update(tags={"a", "b"}),
        "run.mcap: metadata 'tags' is not JSON-serialisable",
    ),
    "metadata nan": (
        lambda log: log.metadata.update(outcome={"peak": float("nan")}),
        "run.mcap: metadata 'outcome' is not JSON-serialisable",
    ),
    "metadata reserved key": (
        lambda log: log.metadata.update(cutlab_log_format="2"),
        "run.mcap: metadata key 'cutlab_log_format' is reserved",
    ),
    "attachment not bytes": (
        lambda log: log.attachments.update({"x.txt": ("text/plain", "text")}),
        "run.mcap: attachment 'x.txt' is not (media type, bytes)",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_problem_is_rejected_with_its_reason(case):
    mutate, message = CASES[case]
    with pytest.raises(InputError) as info:
        validate_log(_with(mutate), "run.mcap")
    text = str(info.value)
    assert text.startswith(message), text
    assert "\n" not in text


def test_check_metadata():
    check_metadata({"a": [1, 2.5, None, {"b": "c"}]}, "x")
    with pytest.raises(InputError, match=r"^x: metadata key 3 is not a string$"):
        check_metadata({3: "int key"}, "x")
    with pytest.raises(InputError, match="not a mapping"):
        check_metadata(["a"], "x")


def test_every_role_width_is_checked():
    for role, width in ROLE_WIDTHS.items():
        log = good_log()
        log.series[role] = series(10, 100.0, width + 1)
        with pytest.raises(InputError, match=f"'{role}' has width {width + 1}, expected {width}"):
            validate_log(log, "x")


@pytest.mark.parametrize("offset", [-1, 0, 1])
@pytest.mark.parametrize("problem", ["repeat", "nan", "bound"])
def test_block_checks_find_a_problem_at_a_block_boundary(monkeypatch, problem, offset):
    """Long logs are checked in blocks of samples (bounded temporaries): a problem at, just
    before or just after a block boundary is found, at the right sample."""
    import cutlab.ingest.validate as validate

    monkeypatch.setattr(validate, "_BLOCK", 64)
    log = good_log()
    wrench = log.series["wrench"]
    i = 128 + offset
    t, values = wrench.t_ns.copy(), wrench.values.copy()
    if problem == "repeat":
        t[i] = t[i - 1]  # sample i does not come after sample i - 1
        match = rf"not monotonic in 'wrench' at sample {i}$"
    elif problem == "nan":
        values[i, 4] = np.nan
        match = rf"NaN or infinite value in 'wrench' at sample {i}$"
    else:
        values[i, 2] = -2e5
        match = rf"'wrench' column 2 is -200000 at sample {i}, beyond"
    log.series["wrench"] = Series(t, values)
    with pytest.raises(InputError, match=match):
        validate_log(log, "run.mcap")
