"""Real YuMi runs (unsynchronised ~200 Hz topics) preprocess at 100 Hz with M = 10."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.preprocess.resample import overlap, resample
from tests.preprocess.helpers import REAL, cli, home_with, preprocess

pytestmark = pytest.mark.skipif(not REAL.exists(), reason=f"real runs not found at {REAL}")
RUNS = ("06_05/06", "12_05/05", "06_05/12")


def test_real_runs_block_counts(tmp_path):
    home = home_with(tmp_path / "h", [REAL / r for r in RUNS],
                     "--descriptions", str(REAL / "descriptions.csv"))
    out = preprocess(home, "--rate", "100", "--block-size", "10", "--input", "measured_force")
    folder = Path(out["folder"])
    man = json.loads((folder / "manifest.json").read_text())
    assert len(man["trials"]) == 3
    for t, info in man["trials"].items():
        log = read_log(Home(home).trial_path(t))
        t0, t1 = overlap(log)
        # resampled samples = floor(overlap duration [s] * rate) + 1; blocks = floor(samples / M)
        expected = math.floor((t1 - t0) * 100 / 1e9) + 1
        assert info["samples"] == expected == len(resample(log, 100.0))
        assert info["blocks"] == expected // 10
        assert log.series["wrench"].t_ns[0] != log.series["ee_pose"].t_ns[0]  # separate clocks
    assert sum(s["rows"] for s in man["shards"]) == sum(i["blocks"] for i in man["trials"].values())
    shown = json.loads(cli(home, "blocks", "show", "d@v1").stdout)
    assert sum(sum(v.values()) for v in shown["blocks"].values()) == sum(s["rows"] for s in man["shards"])
    # logged reference force (f_ref.txt) is available on every real run
    assert preprocess(home)["status"] == "created"  # the default input, reference_force
