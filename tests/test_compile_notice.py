"""The first compile is announced, and a slow run never reads "0x realtime" (issue 29 item 10)."""

from __future__ import annotations

import os

from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.cli.rig import realtime
from cutlab.rig import compiled

runner = CliRunner()


def test_rig_compiled_sees_a_missing_cache_index(monkeypatch):
    real_exists = os.path.exists
    res = runner.invoke(app, ["rig", "run", "--object", "cake", "--param", "time_limit=0.2"])
    assert res.exit_code == 0, res.output
    assert compiled.rig_compiled()  # the run compiled (or found) every cached function
    # a kernel that only the loops call (inlined there) has no cache entry after a collect: not cold
    monkeypatch.setattr(compiled.os.path, "exists",
                        lambda p: False if "reference_command" in str(p) else real_exists(p))
    assert compiled.rig_compiled()
    monkeypatch.setattr(compiled.os.path, "exists",
                        lambda p: False if "_fixed_trial_" in str(p) else real_exists(p))
    assert not compiled.rig_compiled()


def test_rig_run_announces_the_compile_when_nothing_is_cached(monkeypatch):
    monkeypatch.setattr(compiled, "rig_compiled", lambda: False)
    res = runner.invoke(app, ["rig", "run", "--object", "cake", "--param", "time_limit=0.2"])
    assert res.exit_code == 0 and "compiling the rig, once" in res.stderr, res.output
    monkeypatch.setattr(compiled, "rig_compiled", lambda: True)
    res = runner.invoke(app, ["rig", "run", "--object", "cake", "--param", "time_limit=0.2"])
    assert res.exit_code == 0 and "compiling" not in res.stderr, res.output


def test_realtime_factor_is_never_printed_as_zero():
    assert realtime(12.0, 31.9) == "0.38x realtime"
    assert realtime(1.0, 2000.0) == "0.0005x realtime"
    assert realtime(30.69, 0.18) == "170x realtime"
    assert realtime(5.0, 1.0) == "5x realtime"
    assert "0x" not in realtime(1.0, 0.0)
