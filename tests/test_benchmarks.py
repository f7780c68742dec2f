"""Benchmarks run in a tiny form, so that a change of the library cannot break one unseen (issue 32
item 11: bench_preprocess.py had broken on the typed results). They time nothing here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bench_preprocess_runs_tiny(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_preprocess.py"), "--tiny",
                          "--cache", str(tmp_path / "c")], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "preprocess:" in out.stdout and "second run (exists)" in out.stdout


def test_bench_startup_runs(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_startup.py"), "--repeats", "1"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "cutlab --help" in out.stdout and "cutlab trials list" in out.stdout
