"""The CLI starts at once: parsing a command line loads none of the heavy libraries (issue 29).

Every command pays for what ``import cutlab.cli`` imports; torch, rerun, numba, mujoco and pandas
cost seconds together, so only the command that uses one imports it (inside its function).
"""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("torch", "rerun", "numba", "mujoco", "pandas", "pyarrow", "numpy", "scipy", "sklearn",
         "rosbags", "mcap", "matplotlib")

PROBE = """
import json, sys
import cutlab.cli
from typer.testing import CliRunner
before = sorted(m for m in {heavy} if m in sys.modules)
res = CliRunner().invoke(cutlab.cli.app, {args})
after = sorted(m for m in {heavy} if m in sys.modules)
print(json.dumps({{"before": before, "after": after, "code": res.exit_code}}))
"""


def _loaded(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY, args=args)], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_cutlab_cli_loads_no_heavy_library():
    got = _loaded(["--help"])
    assert got["before"] == [], got
    assert got["code"] == 0 and got["after"] == [], got  # --help renders every command's options


def test_a_subcommand_help_loads_no_heavy_library():
    for args in (["eval", "--help"], ["ingest", "--help"], ["train", "--help"], ["calibrate", "--help"]):
        got = _loaded(args)
        assert got["code"] == 0 and got["after"] == [], (args, got)


def test_the_probe_sees_a_heavy_import():
    """The probe itself works: a command that needs numpy shows it as loaded."""
    got = _loaded(["objects", "show", "carrot"])
    assert got["code"] == 0 and "numpy" in got["after"], got


def test_the_cli_loads_mujoco_without_a_windowing_library(tmp_path):
    """MuJoCo left to choose its GL loads GLFW, which starts a Python child process to probe the
    library (a Ctrl-C at that moment killed the child with a "Fatal Python error" traceback). The
    console entry sets MUJOCO_GL=disable unless the user chose one; the CLI never renders."""
    import os

    probe = ("import atexit, sys; sys.argv = ['cutlab', 'doctor', '--no-store']; "
             "atexit.register(lambda: print('glfw' in sys.modules, 'mujoco' in sys.modules, "
             "file=sys.stderr)); "
             "from cutlab.entry import main; main()")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    got = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert "MUJOCO_GL=disable" in got.stdout, got.stdout
    assert got.stderr.strip().splitlines()[-1] == "False True", got.stderr
    own = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env={**env, "MUJOCO_GL": "glfw"}, cwd=tmp_path)
    assert own.stderr.strip().splitlines()[-1] == "True True", own.stderr
