"""Interrupts that say so, and resource errors as messages (issue 32 items 7-8).

Each case runs the real console entry (``python -m cutlab``) in a subprocess of its own session,
sends SIGINT or SIGTERM at a chosen moment, and checks: the shell's exit code (130, 143), one line
naming the signal and how to go on, no traceback, no process of the command left, no temporary
file left, and that the same command run again finishes to what an uninterrupted run makes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.preprocess.helpers import home_with, preprocess
from tests.store.fixtures import sim_trial

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}

pytestmark = pytest.mark.skipif(not hasattr(os, "killpg"), reason="needs process groups")


def _as_from_a_terminal() -> None:
    """The child's SIGINT as a terminal gives it: a suite started in the background (nohup, a CI
    runner) hands its children SIGINT ignored, and Python then keeps ignoring Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _popen(argv: list[str], cwd: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen(argv, cwd=cwd, env=ENV, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, preexec_fn=_as_from_a_terminal)


def _start(args: list[str], cwd: Path | None = None) -> subprocess.Popen:
    return _popen([sys.executable, "-m", "cutlab", *args], cwd)


def _interrupt(p: subprocess.Popen, sig: signal.Signals, when) -> tuple[int, str]:
    """Send ``sig`` to the command alone (SIGTERM, as a supervisor does) or to its whole group
    (SIGINT, as a terminal's Ctrl-C does) once ``when()`` is true; its exit code and stderr."""
    t0 = time.monotonic()
    while p.poll() is None and not when() and time.monotonic() - t0 < 120:
        time.sleep(0.02)
    assert p.poll() is None, "the command finished before it could be interrupted"
    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    return p.returncode, err


def _children(pid: int) -> list[int]:
    """The processes ``pid`` started and that still run (Linux's /proc; none where it is absent)."""
    try:
        return [int(c) for t in Path(f"/proc/{pid}/task").iterdir()
                for c in (t / "children").read_text().split()]
    except OSError:
        return []


def _nothing_left(p: subprocess.Popen) -> None:
    """No process of the command's session outlives it (pool workers included)."""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGKILL)
    pytest.fail("a process of the interrupted command was still running 10 s later")


def _said_so(code: int, err: str, sig: signal.Signals, command: str | None) -> None:
    assert code == CODES[sig], err
    assert "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"cutlab {command}: " if command else "cutlab"), last
    assert f"interrupted ({sig.name})" in last and "run the same command again" in last, last


def _scratch(folder: Path) -> list[Path]:
    """Temporary files under ``folder``: named ``*.part*`` or ``*.tmp``, or inside a folder so named
    (the store's own scratch folder, ``trials/.tmp``, is kept, empty)."""
    return [q for q in folder.rglob("*")
            if q.is_file() and any(".part" in n or n.endswith(".tmp") for n in q.relative_to(folder).parts)]


def _digests(folder: Path) -> dict[str, str]:
    return {q.name: hashlib.sha256(q.read_bytes()).hexdigest() for q in sorted(folder.glob("*.mcap"))}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_while_the_cli_loads_is_one_line(sig):
    """The first moments: the console entry has started, the CLI's imports are loading."""
    # 'loading' once the entry imports the CLI (inside its handling): a line written before main()
    # raced the signal into the script's own code under load
    code = ("import sys\n"
            "class Tell:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'cutlab.cli':\n"
            "            sys.stderr.write('loading\\n'); sys.stderr.flush()\n"
            "sys.meta_path.insert(0, Tell())\n"
            "sys.argv = ['cutlab', 'objects', 'list']\n"
            "from cutlab.entry import main\n"
            "main()\n")
    p = _popen([sys.executable, "-c", code])
    assert p.stderr.readline() == "loading\n"
    code, err = _interrupt(p, sig, lambda: True)  # ~0.4 s of imports and typer's set-up remain
    assert code == CODES[sig] and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith(f"cutlab: interrupted ({sig.name})"), err
    _nothing_left(p)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_collect_stops_its_workers_and_resumes_to_the_same_logs(tmp_path, sig):
    out = tmp_path / "out"
    args = ["collect", "--objects", "carrot", "--trials-per-object", "8", "--seed", "3", "--out", str(out),
            "--workers", "2", "--param", "time_limit=6"]
    p = _start(args)
    code, err = _interrupt(p, sig, lambda: any(out.glob("*.mcap")))
    _said_so(code, err, sig, "collect")
    _nothing_left(p)
    assert not _scratch(out)
    kept = _digests(out)
    assert 0 < len(kept) < 8
    again = _start(args)
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    clean = tmp_path / "clean"
    ref = _start([*args[:args.index("--out")], "--out", str(clean), *args[args.index("--out") + 2:]])
    _, err = ref.communicate(timeout=300)
    assert ref.returncode == 0, err
    resumed = _digests(out)
    assert resumed == _digests(clean) and len(resumed) == 8
    assert all(resumed[k] == v for k, v in kept.items())
    assert not _scratch(out)


def test_a_training_run_stopped_by_sigterm_is_marked_interrupted_and_resumes(tmp_path):
    logs = [sim_trial(tmp_path / f"cake-{s}.mcap", "cake", s, time_limit=2.0) for s in range(3)]
    home = home_with(tmp_path / "home", logs)
    preprocess(home, "--block-size", "5")
    cfg = tmp_path / "slow.toml"
    cfg.write_text("[model]\nrnn_cell = 'gru'\n[train]\nae_epochs = 400\nsingle_epochs = 2\nfull_epochs = 2\n"
                   "horizon = 2\n")
    args = ["--home", str(home), "--json", "train", "--dataset", "d@v1", "--config", str(cfg),
            "--name", "sig"]
    p = _start(args)
    runs = home / "runs"

    def training() -> bool:  # the autoencoder stage has saved an epoch
        return any(runs.glob("sig-*/stages/*/*.pt")) if runs.exists() else False

    code, err = _interrupt(p, signal.SIGTERM, training)
    _nothing_left(p)
    (run_dir,) = runs.glob("sig-*")
    assert code == 143 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == (
        f"cutlab train: interrupted (SIGTERM); run {run_dir.name} is saved as interrupted after its last "
        f"finished epoch: cutlab train --resume {run_dir.name} continues it")
    doc = json.loads((run_dir / "run.json").read_text())
    assert doc["status"] == "interrupted", doc["status"]
    assert not _scratch(run_dir)
    again = _start(["--home", str(home), "--json", "train", "--resume", run_dir.name])
    out, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    assert json.loads(out)["run_id"] == run_dir.name
    assert json.loads((run_dir / "run.json").read_text())["status"] == "done"


def _limited(args: list[str], limit_bytes: int) -> subprocess.CompletedProcess:
    """``cutlab ARGS`` under an address-space limit (``ulimit -v``), through the console entry."""
    code = ("import resource, sys; "
            f"resource.setrlimit(resource.RLIMIT_AS, ({limit_bytes}, {limit_bytes})); "
            f"sys.argv = ['cutlab', *{args!r}]; "
            "from cutlab.entry import main; main()")
    return subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=120)


def test_running_out_of_memory_is_one_line_naming_the_command():
    # 0.5 GiB: typer and rich load, doctor's imports do not. (`rig run` under the same limit fails
    # inside numba's compiler, at times as CPython's own "SystemError: error return without
    # exception set", which is no MemoryError to report.)
    r = _limited(["doctor"], 512 * 2**20)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: cutlab doctor: "), last
    assert "out of memory" in last or "short of memory" in last, last


def test_resource_messages_name_what_ran_out():
    from cutlab.errors import resource_message, say_how_to_resume

    assert "out of memory" in resource_message(MemoryError(), "train")
    no_map = ImportError("failed to map segment from shared object", name="matplotlib")
    assert "'matplotlib'" in resource_message(no_map, "train")
    assert "start a thread" in resource_message(RuntimeError("can't start new thread"), "eval")
    assert resource_message(RuntimeError("a bug"), "eval") is None
    assert resource_message(ValueError("thread could not be created"), "eval") is None  # not a resource
    trained = MemoryError()
    say_how_to_resume(trained, "cutlab train --resume r1 continues it")
    assert resource_message(trained, "train").endswith("; cutlab train --resume r1 continues it")


def test_an_eval_stopped_by_ctrl_c_says_so_and_resumes_to_the_same_results(tmp_path):
    from tests.eval.campaign_helpers import small_eval, twin_homes
    from tests.test_kill_workers import _leftovers, _stable

    home, clean_home, run = twin_homes(tmp_path)
    reports = home / "reports"
    args = small_eval(run, "carrot")
    p = _start(["--home", str(home), *args])
    code, err = _interrupt(p, signal.SIGINT, lambda: any(reports.glob("eval-*/trials/*.mcap")))
    _said_so(code, err, signal.SIGINT, "eval")
    _nothing_left(p)
    assert not _leftovers(reports), _leftovers(reports)
    for where in (home, clean_home):
        again = _start(["--home", str(where), "--json", *args])
        _, err = again.communicate(timeout=600)
        assert again.returncode == 0, err
    (folder,) = reports.glob("eval-*")
    (clean_folder,) = (clean_home / "reports").glob("eval-*")
    assert folder.name == clean_folder.name
    assert _stable(folder / "results.parquet").equals(_stable(clean_folder / "results.parquet"))
    assert not _leftovers(reports), _leftovers(reports)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_ingest_resumes_to_every_file_in_the_catalog(tmp_path, sig):
    n = 24
    logs = [sim_trial(tmp_path / f"cake-{s}.mcap", "cake", s, time_limit=0.6) for s in range(n)]
    home = tmp_path / "home"
    stored = home / "datasets" / "trials"
    p = _start(["--home", str(home), "ingest", *map(str, logs)])
    code, err = _interrupt(p, sig, lambda: 0 < len(list(stored.glob("*/*.mcap"))) < n)
    _said_so(code, err, sig, "ingest")
    _nothing_left(p)
    again = _start(["--home", str(home), "--json", "ingest", *map(str, logs)])
    out, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    doc = json.loads(out)
    assert doc["added"] + doc["duplicate"] == n and doc["added"] < n, doc
    verify = _start(["--home", str(home), "trials", "verify"])
    _, err = verify.communicate(timeout=120)
    assert verify.returncode == 0, err
    assert not _scratch(home)


REAL = ROOT.parent / "shared" / "real-cutting"


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
def test_an_interrupted_preprocess_leaves_nothing_and_reruns_to_the_same_blocks(tmp_path):
    """Preprocessing the 33 real runs takes ~3 s: signals at several moments of it, each run
    either interrupted (one line, nothing half-made left) or finished; then the same command gives
    the blocks of an uninterrupted run, byte for byte."""
    home = tmp_path / "home"
    for args in (["ingest", str(REAL), "--descriptions", str(REAL / "descriptions.csv")],
                 ["dataset", "create", "real"]):
        p = _start(["--home", str(home), *args])
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    clean = tmp_path / "clean"
    shutil.copytree(home, clean)
    interrupted = 0
    for sig, after in ((signal.SIGTERM, 0.9), (signal.SIGINT, 1.5), (signal.SIGTERM, 2.1)):
        p = _start(["--home", str(home), "preprocess", "real"])
        try:
            p.wait(timeout=after)  # finished first: nothing to interrupt at this moment
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, sig) if sig == signal.SIGINT else p.send_signal(sig)
        _, err = p.communicate(timeout=120)
        _nothing_left(p)
        if p.returncode != 0:
            _said_so(p.returncode, err, sig, "preprocess")
            interrupted += 1
        assert not _scratch(home / "datasets")
    assert interrupted, "every preprocess finished before its signal"
    for where in (home, clean):
        p = _start(["--home", str(where), "preprocess", "real"])
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    (made,) = (home / "datasets" / "real" / "v1").glob("pre-*")
    (ref,) = (clean / "datasets" / "real" / "v1").glob("pre-*")
    assert made.name == ref.name
    assert {f.name: f.read_bytes() for f in made.iterdir()} == {f.name: f.read_bytes() for f in ref.iterdir()}


@pytest.mark.skipif(not REAL.is_dir(), reason="the real runs are not here")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_calibrate_stops_its_workers_and_reruns_to_the_same_fit(tmp_path, sig):
    home = tmp_path / "home"
    runs = [str(REAL / r) for r in ("12_05/04", "12_05/09", "12_05/10", "12_05/19")]
    for args in (["ingest", *runs, "--descriptions", str(REAL / "descriptions.csv")],
                 ["dataset", "create", "yumi"]):
        p = _start(["--home", str(home), *args])
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    args = ["--home", str(home), "calibrate", "--dataset", "yumi@v1", "--object", "potato", "--budget", "9",
            "--seed", "7", "--workers", "2"]
    p = _start([*args, "--out", str(tmp_path / "stopped")])
    # 0.2 s into the first generation's workers (four generations of two): a fixed delay raced
    # the fit, which with the rig compiled on a quiet machine finished a budget of 3 in under 4 s
    workers_since: list[float] = []

    def replaying() -> bool:
        if not workers_since and _children(p.pid):
            workers_since.append(time.monotonic())
        return bool(workers_since) and time.monotonic() - workers_since[0] > 0.2

    code, err = _interrupt(p, sig, replaying)
    _said_so(code, err, sig, "calibrate")
    _nothing_left(p)
    fits = {}
    for name in ("stopped", "clean"):
        again = _start([*args, "--out", str(tmp_path / name)])
        _, err = again.communicate(timeout=600)
        assert again.returncode == 0, err
        fits[name] = (tmp_path / name / "potato.toml").read_bytes()
        assert not _scratch(tmp_path / name)
    assert fits["stopped"] == fits["clean"]


@pytest.mark.parametrize("answered", [True, False], ids=["ignored-after", "default"])
def test_a_second_interrupt_while_exiting_does_not_replace_the_exit_code(answered):
    """A second SIGINT in flight when the first is answered (a second Ctrl-C; pyarrow passes a
    SIGINT on to Python and raises its own KeyboardInterrupt too) ended a preprocess by the signal
    itself (exit -2) after its one line. Once answered, further interrupts are ignored: the
    command's exit code stands. Without that, the same script dies by SIGINT."""
    script = f"""
import os, signal, sys
from cutlab.errors import ignore_further_interrupts
signal.signal(signal.SIGINT, signal.default_int_handler)
signal.pthread_sigmask(signal.SIG_BLOCK, {{signal.SIGINT}})
os.kill(os.getpid(), signal.SIGINT)  # the second interrupt, pending
try:
    raise KeyboardInterrupt  # the first, as a command raises it
except KeyboardInterrupt:
    if {answered}:
        ignore_further_interrupts()
signal.pthread_sigmask(signal.SIG_UNBLOCK, {{signal.SIGINT}})
sys.exit(130)
"""
    p = _popen([sys.executable, "-c", script])
    _, err = p.communicate(timeout=60)
    assert p.returncode == (130 if answered else -signal.SIGINT), err


@pytest.mark.parametrize("answered", [True, False], ids=["answered", "not-answered"])
def test_an_interrupt_caught_after_it_left_exec_d_code_keeps_the_exit_code(tmp_path, answered):
    """CPython kills a ``python -m`` process by SIGINT at exit, whatever code it exits with, when
    a KeyboardInterrupt once left code that ``exec`` ran from a string, caught or not (dataclasses,
    namedtuple, scipy and numpy's lazy imports run such code: a Ctrl-C in the first second of
    ``cutlab preprocess`` ended it by SIGINT after its one line). An answered interrupt clears
    that record; without it, the same module dies by SIGINT."""
    (tmp_path / "stale.py").write_text(f"""
import sys
from cutlab.errors import ignore_further_interrupts
try:
    exec("raise KeyboardInterrupt")  # as a dataclass's generated code passes one on
except KeyboardInterrupt:
    if {answered}:
        ignore_further_interrupts()
sys.exit(130)
""")
    p = subprocess.run([sys.executable, "-m", "stale"], cwd=tmp_path, capture_output=True, text=True,
                       env={**ENV, "PYTHONPATH": f"{ROOT}{os.pathsep}{tmp_path}"}, timeout=60,
                       preexec_fn=_as_from_a_terminal)
    assert p.returncode == (130 if answered else -signal.SIGINT), p.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_a_finished_command_exits_changes_nothing(tmp_path, sig):
    """A command that finished has stored its work: a Ctrl-C or SIGTERM landing while the
    interpreter shuts down (here from an exit handler, deterministically) leaves exit code 0 and
    says nothing. Before, it was raised in the shutdown ("Exception ignored ... KeyboardInterrupt")
    or, once Python had reset its handlers, killed the process (exit -2)."""
    script = f"""
import atexit, os, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
atexit.register(os.kill, os.getpid(), {int(sig)})
sys.argv = ["cutlab", "--version"]
from cutlab.entry import main
main()
"""
    p = _popen([sys.executable, "-c", script])
    out, err = p.communicate(timeout=60)
    assert (p.returncode, err) == (0, ""), err
    assert out.startswith("cutlab ")


def test_an_interrupt_another_thread_received_stops_the_pool_wait_at_once(tmp_path):
    """The kernel may hand a process's Ctrl-C to any of its threads (the pool's manager, a
    progress bar's); Python then answers it in the main thread only when that thread runs again.
    The driver waiting on its jobs must see it within a poll, not when the next job ends (a
    collect's trial: seconds to minutes)."""
    script = tmp_path / "drive.py"
    script.write_text('''
import json, signal, sys, threading, time
from cutlab.parallel import Backend, run_unordered

def _nap(seconds):
    time.sleep(seconds)
    return seconds

signal.signal(signal.SIGINT, signal.default_int_handler)  # as from a terminal
sent = []

def deliver():
    time.sleep(1.0)
    sent.append(time.monotonic())
    signal.pthread_kill(threading.get_ident(), signal.SIGINT)  # to this thread, not the main one

threading.Thread(target=deliver, daemon=True).start()
got = []
try:
    for i, _ in run_unordered(_nap, [8.0, 8.0], Backend(workers=2)):
        got.append(i)
except KeyboardInterrupt:
    print(json.dumps({"after_s": time.monotonic() - sent[0], "got": got}))
''')
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                         cwd=ROOT, env=ENV)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["got"] == [] and res["after_s"] < 4.0, (res, out.stderr)  # jobs take 8 s



def test_an_interrupt_python_dropped_in_a_finaliser_still_ends_the_pool_wait(tmp_path):
    """A signal's handler runs wherever the main thread is; in a finaliser (or an at-fork hook)
    Python prints "Exception ignored" and drops the KeyboardInterrupt, and the command ran on as
    if never interrupted. The console entry's unraisable hook keeps it, and the pool's driver
    raises it at its next poll. Here a finaliser raises it, as the handler would there; the
    control (the default hook) shows the jobs running to their end."""
    script = tmp_path / "drop.py"
    script.write_text('''
import gc, json, sys, threading, time
from cutlab import entry
from cutlab.parallel import Backend, run_unordered

def _nap(seconds):
    time.sleep(seconds)
    return seconds

class Finaliser:
    def __del__(self):
        raise KeyboardInterrupt  # what the SIGINT handler does when it runs here

if sys.argv[1] == "entry":
    sys.unraisablehook = entry._unraisable

dropped_at = []

def drop():
    time.sleep(1.0)
    dropped_at.append(time.monotonic())
    Finaliser()  # dropped at once: its __del__ runs and Python can only report what it raises

threading.Thread(target=drop, daemon=True).start()
got = []
try:
    for i, _ in run_unordered(_nap, [8.0, 8.0], Backend(workers=2)):
        got.append(i)
    print(json.dumps({"interrupted": False, "got": got}))
except KeyboardInterrupt:
    print(json.dumps({"interrupted": True, "after_s": time.monotonic() - dropped_at[0], "got": got}))
''')
    runs = {}
    for hook in ("entry", "default"):
        out = subprocess.run([sys.executable, str(script), hook], capture_output=True, text=True,
                             timeout=120, cwd=ROOT, env=ENV)
        runs[hook] = (json.loads(out.stdout.strip().splitlines()[-1]), out.stderr)
    (kept, err), (dropped, dropped_err) = runs["entry"], runs["default"]
    assert kept["interrupted"] and kept["got"] == [] and kept["after_s"] < 4.0, (kept, err)  # jobs: 8 s
    assert "Exception ignored" not in err, err
    assert dropped == {"interrupted": False, "got": [0, 1]}, dropped
    assert "KeyboardInterrupt" in dropped_err  # Python's own report of what it dropped


def test_an_interrupt_while_a_worker_sends_its_result_does_not_hang_the_driver(tmp_path):
    """A worker stopped in the middle of sending its result (a collect's trial log is megabytes)
    left the pool's manager thread reading a message that never completed, and leaving the pool
    waited on that thread forever: an interrupted collect hung with its workers reaped (CI). Here
    a job writes half a message into the results pipe and waits, as a worker caught mid-send
    would; the interrupt must still end the driver, with nothing yielded."""
    script = tmp_path / "half.py"
    script.write_text('''
import json, os, signal, struct, sys, threading, time
from concurrent.futures import ProcessPoolExecutor
from cutlab import parallel
from cutlab.parallel import Backend, run_unordered

POOLS = []

class Recorded(ProcessPoolExecutor):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        POOLS.append(self)

parallel.ProcessPoolExecutor = Recorded

def half_sent(_):
    fd = POOLS[0]._result_queue._writer.fileno()  # the forked worker's copy of the pool
    os.write(fd, struct.pack("!i", 1000) + b"x" * 10)  # a 1000-byte message, 10 bytes of it sent
    time.sleep(60)

signal.signal(signal.SIGINT, signal.default_int_handler)
main = threading.get_ident()
threading.Timer(1.5, lambda: signal.pthread_kill(main, signal.SIGINT)).start()
t0, got = time.monotonic(), []
try:
    for i, _ in run_unordered(half_sent, [0, 1], Backend(workers=2)):
        got.append(i)
except KeyboardInterrupt:
    print(json.dumps({"after_s": time.monotonic() - t0, "got": got}))
''')
    p = _popen([sys.executable, str(script)])
    try:
        out, err = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        pytest.fail("the driver hung leaving the pool after its workers were stopped")
    res = json.loads(out.strip().splitlines()[-1])
    assert res["got"] == [] and res["after_s"] < 10.0, (res, err)


def test_a_dropped_interrupt_is_raised_at_the_next_progress_report():
    """Every long job reports its progress through ``cutlab.progress.tell``: an interrupt that
    Python dropped (kept by the console entry's hook) ends it there, with its own signal."""
    from cutlab.errors import Interrupted, keep_lost_interrupt
    from cutlab.progress import tell

    seen = []
    tell(lambda *a: seen.append(a), "train ae", 1, 3)  # nothing kept: reported
    assert keep_lost_interrupt(Interrupted(signal.SIGTERM)) and not keep_lost_interrupt(ValueError())
    with pytest.raises(Interrupted) as caught:
        tell(lambda *a: seen.append(a), "train ae", 2, 3)
    assert caught.value.signum == signal.SIGTERM and seen == [("train ae", 1, 3)]
    tell(None, "train ae", 3, 3)  # raised once, not again
