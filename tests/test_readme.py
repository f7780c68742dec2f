"""README.md's walk-through is run as written: every ``$ cutlab ...`` line of its ```console blocks,
in order, in one temporary home, through the CLI in-process; and every command of the CLI is shown.

Before the first command the home gets the files the README shows in ```toml blocks (each starts with
``# file: NAME``) and the ROS 2 bag of the bag example (``cut_run/``, written with the ``rosbags``
writer as in tests/ingest). ``../shared/`` becomes the checkout's sibling ``shared/`` folder. Ids
that change from run to run (trial ids, preprocessing hashes, run ids, campaign ids) are read from
each command's output, paired with the README's output of the same command, and substituted into
the later commands. A command whose README output starts with ``error:`` must exit with 2 and print
that message; every other one must exit with 0.

``python tests/test_readme.py --regenerate`` runs the walk-through with the real ``cutlab`` command
in a fresh temporary folder and rewrites README's outputs (and ids) with what it printed, keeping
each output's trim (the lines before and after a ``...`` line); it needs ``../shared/real-cutting``.
"""

from __future__ import annotations

import os
import re
import shlex
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SHARED = ROOT.parent / "shared"
REAL = SHARED / "real-cutting"
BAG = "cut_run"  # the ROS 2 bag folder of the bag example

RUN_ID = re.compile(r"\b[a-z][a-z0-9_-]*?-\d{8}-\d{6}\b")
CAMPAIGN_ID = re.compile(r"\b[a-z][a-z0-9_-]*-[0-9a-f]{10}\b")
PRE_HASH = re.compile(r"\bpre-([0-9a-f]{12})\b")
TRIAL_ROW = re.compile(r"^([0-9a-f]{12})\s.*\s(\S+)$")  # `trials list`: id ... source name
HEX = re.compile(r"\b[0-9a-f]{6,}\b")


def shell_words(command: str, cwd: Path | None = None) -> list[str]:
    """The words a shell would pass: split, and a word with ``*`` expanded against ``cwd`` (the
    walk-through is pasted into a shell: `cutlab view reports/eval-*/campaign.rrd`); a pattern
    matching nothing stays as written, as in sh."""
    import glob

    out = []
    for word in shlex.split(command):
        if "*" in word:
            found = sorted(glob.glob(word, root_dir=cwd))
            out.extend(found or [word])
        else:
            out.append(word)
    return out


@dataclass
class Step:
    """One ``$ `` line of a console block and the README's output below it."""

    lineno: int
    command: str  # without the leading "$ "
    expected: list[str]
    out_start: int = 0  # README line index of the first output line
    out_end: int = 0  # one past the last

    @property
    def expects_error(self) -> bool:
        return bool(self.expected) and self.expected[0].startswith("error:")


def parse_steps(text: str) -> list[Step]:
    steps: list[Step] = []
    in_console = False
    for i, line in enumerate(text.splitlines()):
        if line.startswith("```"):
            in_console = line.strip() == "```console"
            if not in_console and steps and steps[-1].out_end == 0:
                steps[-1].out_end = i
            continue
        if not in_console:
            continue
        if line.startswith("$ "):
            if steps and steps[-1].out_end == 0:
                steps[-1].out_end = i
            steps.append(Step(i + 1, line[2:].strip(), [], i + 1))
        elif steps and steps[-1].out_end == 0:
            steps[-1].expected.append(line)
    return steps


def toml_files(text: str) -> dict[str, str]:
    """``# file: NAME`` -> content of each ```toml block."""
    files = {}
    for block in re.findall(r"^```toml\n(.*?)^```", text, flags=re.M | re.S):
        first = block.splitlines()[0] if block else ""
        m = re.fullmatch(r"# file: (\S+)", first.strip())
        assert m, f"a ```toml block of README.md does not start with '# file: NAME': {first!r}"
        files[m.group(1)] = block
    return files


def write_bag(folder: Path) -> Path:
    """The bag of the README's ROS 2 example: wrench at 250 Hz, pose at 125 Hz, for 2 s."""
    sys.path.insert(0, str(ROOT))
    try:
        from tests.ingest.test_ros2 import POSE_TOPIC, WRENCH_TOPIC, signal
        from tests.ingest.test_ros2 import write_bag as write
    finally:
        sys.path.remove(str(ROOT))
    return write(folder / BAG, [signal(WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", 250.0, 6, seed=1),
                                signal(POSE_TOPIC, "geometry_msgs/msg/PoseStamped", 125.0, 7, seed=2)])


def prepare(home: Path, text: str) -> None:
    for name, content in toml_files(text).items():
        (home / name).write_text(content, encoding="utf-8")
    write_bag(home)


@dataclass
class Ids:
    """README id -> this run's id, learnt from the outputs so far."""

    full: dict[str, str] = field(default_factory=dict)  # run and campaign ids
    hexes: dict[str, str] = field(default_factory=dict)  # trial ids and preprocessing hashes (prefixes)

    def learn(self, expected: str, actual: str) -> None:
        for pattern in (RUN_ID, CAMPAIGN_ID):
            for old, new in zip(_unique(pattern.findall(expected)), _unique(pattern.findall(actual)),
                                strict=False):
                self.full.setdefault(old, new)
        for old, new in zip(_unique(PRE_HASH.findall(expected)), _unique(PRE_HASH.findall(actual)),
                            strict=False):
            self.hexes.setdefault(old, new)
        rows = {m.group(2): m.group(1) for m in map(TRIAL_ROW.match, actual.splitlines()) if m}
        for m in filter(None, map(TRIAL_ROW.match, expected.splitlines())):
            if m.group(2) in rows:
                self.hexes.setdefault(m.group(1), rows[m.group(2)])

    def apply(self, text: str) -> str:
        for old, new in self.full.items():
            text = re.sub(rf"\b{re.escape(old)}\b", new, text)

        def swap(m: re.Match) -> str:
            s = m.group(0)
            for old, new in self.hexes.items():
                if old.startswith(s):
                    return new[: len(s)]
            return s

        return HEX.sub(swap, text)


def _unique(items: list[str]) -> list[str]:
    return list(dict.fromkeys(items))


def resolve(command: str) -> str:
    return command.replace("../shared/", f"{SHARED.as_posix()}/")


def skip_reason(step: Step) -> str | None:
    if not REAL.is_dir() and ("real-cutting" in step.command or step.command.startswith("cutlab calibrate")):
        return f"{REAL} is missing: the real-data line is not run"
    if step.command.startswith("cutlab view") and "--save" not in step.command and sys.platform in (
            "darwin", "win32"):
        return "a display is always there on this platform: the viewer would open"
    return None


TEXT = README.read_text(encoding="utf-8")
STEPS = parse_steps(TEXT)


# -- the tests ------------------------------------------------------------------------------------


@dataclass
class Tour:
    home: Path
    ids: Ids = field(default_factory=Ids)
    failed: str | None = None
    skipped: list[str] = field(default_factory=list)


@pytest.fixture(scope="module")
def tour(tmp_path_factory):
    home = tmp_path_factory.mktemp("readme")
    prepare(home, TEXT)
    state = Tour(home)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(home)
        yield state
    if state.skipped:
        warnings.warn("README lines not run: " + "; ".join(state.skipped), UserWarning, stacklevel=1)


def test_readme_has_a_walk_through():
    commands = [s.command for s in STEPS]
    others = [c for c in commands if not c.startswith("cutlab ")]
    assert not others, f"console blocks show commands other than cutlab's: {others}"
    assert "cutlab demo --quick" in commands
    for text in ('python -m pip install -c constraints.txt -e ".[dev]"', "cutlab demo --quick",
                 "python -m pytest -q"):
        assert text in TEXT.split("\n## ")[0], f"README's top no longer shows {text}"


def test_every_walk_through_command_pastes():
    """Issue 31 item 5: no command carries a run's or a campaign's id, which change with every run
    (a timestamp, a hash of the settings): each names its run or campaign by the name it was given
    (a unique prefix) or a shell pattern. Trial ids and preprocessing hashes are the content's and
    the same for the same data. The outputs' ids are learnt and swapped in below, so this is what
    keeps a command that only works with this README's ids out."""
    carrying = [f"L{s.lineno}: {s.command}" for s in STEPS
                if RUN_ID.search(s.command) or CAMPAIGN_ID.search(s.command)]
    assert not carrying, f"commands with a run's or campaign's id, which will differ when pasted: {carrying}"


@pytest.mark.parametrize("step", STEPS, ids=[f"L{s.lineno}-{s.command[7:40]}" for s in STEPS])
def test_readme_command(step: Step, tour: Tour, monkeypatch):
    from typer.testing import CliRunner

    from cutlab.cli import app

    if tour.failed:
        pytest.skip(f"an earlier README command failed: {tour.failed}")
    reason = skip_reason(step)
    if reason:
        tour.skipped.append(f"line {step.lineno} ({reason})")
        pytest.skip(reason)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    command = resolve(tour.ids.apply(step.command))
    res = CliRunner().invoke(app, shell_words(command)[1:])
    expected = "\n".join(step.expected)
    tour.ids.learn(expected, res.stdout)
    want = 2 if step.expects_error else 0
    where = f"README.md line {step.lineno}: `{command}` exited with {res.exit_code}, expected {want}"
    if res.exit_code != want:
        tour.failed = f"line {step.lineno}"
        if res.exception is not None and not isinstance(res.exception, SystemExit):
            raise AssertionError(f"{where}\n{res.output[-3000:]}") from res.exception
        raise AssertionError(f"{where}\n{res.output[-3000:]}")
    if step.expects_error:
        message = resolve(tour.ids.apply(step.expected[0]))
        assert message in res.stderr, f"{where}: README shows {message!r}, it printed {res.stderr!r}"


def _leaf_commands() -> list[tuple[str, ...]]:
    from cutlab.cli import app

    leaves = [(c.name or c.callback.__name__,) for c in app.registered_commands]
    for group in app.registered_groups:
        leaves += [(group.name, c.name or c.callback.__name__)
                   for c in group.typer_instance.registered_commands]
    return leaves


def _verb_path(command: str) -> tuple[str, ...]:
    """The words of a ``cutlab`` line after the global options."""
    args = shlex.split(command)[1:]
    while args and args[0].startswith("--"):
        args = args[2:] if args[0] == "--home" else args[1:]
    return tuple(args)


def test_every_command_of_the_cli_is_in_the_walk_through_and_the_table():
    shown = [_verb_path(s.command) for s in STEPS]
    missing = [" ".join(leaf) for leaf in _leaf_commands() if not any(p[: len(leaf)] == leaf for p in shown)]
    assert not missing, f"README.md has no `$ cutlab ...` line for: {', '.join(missing)}"
    table = [line for line in TEXT.splitlines() if line.startswith("| `cutlab ")]
    verbs = {leaf[0] for leaf in _leaf_commands()}
    untabled = sorted(v for v in verbs if not any(line.startswith(f"| `cutlab {v}") for line in table))
    assert not untabled, f"README.md's command table has no row for: {', '.join(untabled)}"


def test_toml_blocks_name_their_files():
    files = toml_files(TEXT)
    for step in STEPS:
        for arg in shlex.split(step.command):
            if arg.endswith(".toml"):
                assert arg in files, f"README line {step.lineno} uses {arg} but no ```toml block is that file"


# -- regenerating README's outputs -----------------------------------------------------------------


def _trim(expected: list[str], actual: list[str]) -> list[str]:
    """``actual`` cut like ``expected``: as many lines before and after its ``...`` line."""
    if "..." not in expected:
        return actual
    k = expected.index("...")
    tail = len(expected) - k - 1
    if len(actual) <= k + tail:
        return actual
    return actual[:k] + ["..."] + (actual[len(actual) - tail:] if tail else [])


def regenerate() -> None:
    """Run the walk-through with the real ``cutlab`` in a fresh folder; rewrite README's outputs."""
    import subprocess
    import tempfile

    lines = TEXT.splitlines()
    ids = Ids()
    replaced: list[tuple[int, int, list[str]]] = []
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["COLUMNS"] = "100"
    with tempfile.TemporaryDirectory() as tmp:
        home = Path(tmp)
        prepare(home, TEXT)
        for step in STEPS:
            command = resolve(ids.apply(step.command))
            print(f"$ {command}", flush=True)
            exe = [sys.executable, "-m", "cutlab", *shell_words(command, home)[1:]]
            res = subprocess.run(exe, cwd=home, env=env, capture_output=True, text=True)
            out = (res.stderr if step.expects_error else res.stdout).rstrip("\n").splitlines()
            out = [o for o in out if not step.expects_error or o.startswith("error:")] or out
            ids.learn("\n".join(step.expected), res.stdout)
            print("\n".join(out), flush=True)
            if res.returncode != (2 if step.expects_error else 0):
                sys.exit(f"README line {step.lineno}: exit code {res.returncode}\n{res.stderr[-2000:]}")
            shown = [o.replace(tmp, "/tmp/...").replace(SHARED.as_posix(), "../shared") for o in out]
            replaced.append((step.out_start, step.out_end, _trim(step.expected, shown)))
    for start, end, out in reversed(replaced):
        lines[start:end] = out
    README.write_text(ids.apply("\n".join(lines) + "\n"), encoding="utf-8")  # the new ids everywhere
    print(f"rewrote {README}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--regenerate"]:
        sys.exit("usage: python tests/test_readme.py --regenerate")
    regenerate()
