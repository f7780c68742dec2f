"""Plan latency of the deployment API driven at real-time pace with the other core busy (issue 29).

    python benchmarks/bench_deploy_latency.py [--seconds 20] [--no-busy] [--model runs/<id>/model]

A recorded stream (a rig trial of the fixed-trajectory controller on cucumber, ``--seconds`` long,
written once) is driven through :class:`cutlab.mpc.deploy.Deployment` at the log's own pace
(``drive(pace=1.0)``: commands at 100 Hz, a plan every M = 10 commands, so 10 Hz) at K = 1000
candidates and H_b = 10 blocks, the paper's network (seeded random weights unless ``--model``:
latency does not depend on the weights), while a ``cutlab collect`` runs on the other core (a
subprocess collecting trials into a temporary home; ``--no-busy`` leaves the machine quiet). Four
settings, each in a fresh process-wide thread state: the default (one torch thread, warm-up) and
torch's default threads without warm-up (``threads=0, warm_up=False``), for the record; and one
thread driven as fast as it computes (``pace=0``: the plans back to back, caches hot, as
``bench_mpc.py`` times them); and one thread at real-time pace busy-waiting between samples
(``spin=True``: the core never idles). Prints p50, p99 and max plan latency per setting and the
ratios of the p99s. Goal: p99 <= 15 ms with one thread and the other core busy, on the 2-core
reference machine.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

TARGET_P99_MS = 15.0


def _stream(folder: Path, seconds: float) -> Path:
    from cutlab.rig.config import RigConfig
    from cutlab.rig.controllers import FixedTrajectoryController
    from cutlab.rig.objects import get_object
    from cutlab.rig.runner import run_trial

    path = folder / "stream.mcap"
    run_trial(get_object("cucumber"), FixedTrajectoryController(), seed=0,
              config=RigConfig(time_limit=seconds), log_path=path)
    return path


def _busy(folder: Path) -> subprocess.Popen:
    """A `cutlab collect` on one worker: what a second job on the robot's computer looks like."""
    home = folder / "busy-home"
    proc = subprocess.Popen([sys.executable, "-m", "cutlab", "--home", str(home), "collect", "--objects",
                             "cucumber,cake", "--trials-per-object", "1000", "--workers", "1", "--out",
                             str(folder / "busy-trials")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(5.0)  # let it start collecting
    if proc.poll() is not None:
        raise SystemExit(f"the busy job ended at once: {proc.stderr.read().decode()[-500:]}")
    return proc


def _measure(model: str | None, stream: Path, threads: int, warm_up: bool, pace: float,
             spin: bool) -> dict[str, float]:
    """One setting in a child process (torch's thread pool is set once per process)."""
    code = f"""
import json, numpy as np
from bench_mpc import make_model
from cutlab.logs.trial_mcap import read_log
from cutlab.mpc.controller import MpcConfig, MpcController
from cutlab.mpc.deploy import Deployment, drive
from cutlab.workflows.replay import estimated_context
net, meta, _ = make_model({model!r}, 10, 0)
log = read_log({str(stream)!r})
cfg = MpcConfig(samples=1000, horizon_blocks=10, seed=0)
ctx = estimated_context(log, 1.0 / meta.rate_hz, cfg.contact_force)
mpc = Deployment(MpcController(net, meta, cfg), ctx, threads={threads}, warm_up={warm_up})
drive(mpc, log, pace={pace}, spin={spin})
lat = np.array([s.latency_s for s in mpc.steps]) * 1e3
print(json.dumps({{"plans": len(lat), "p50": float(np.percentile(lat, 50)),
                  "p99": float(np.percentile(lat, 99)), "max": float(lat.max()), "first": float(lat[0]),
                  "threads": mpc.threads}}))
"""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parent),
                                                       os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env)
    import json

    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the recorded stream (s)")
    ap.add_argument("--no-busy", action="store_true", help="leave the other core quiet")
    ap.add_argument("--model", help="a trained model package folder (default: random weights)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="cutlab-bench-deploy-"))
    busy = None
    try:
        stream = _stream(tmp, args.seconds)
        if not args.no_busy:
            busy = _busy(tmp)
        rows = {}
        for label, threads, warm, pace, spin in (
                ("1 thread, warm-up (default)", 1, True, 1.0, False),
                ("1 thread, spin-wait (spin=True)", 1, True, 1.0, True),
                ("torch default threads, no warm-up", 0, False, 1.0, False),
                ("1 thread, back to back (pace 0)", 1, True, 0.0, False)):
            rows[label] = _measure(args.model, stream, threads, warm, pace, spin)
        alive = busy is None or busy.poll() is None
        print(f"K = 1000, H_b = 10, plans at 10 Hz over a {args.seconds:g} s stream; other core "
              f"{'quiet' if args.no_busy else 'busy with cutlab collect' if alive else 'busy job DIED'}; "
              f"load average {os.getloadavg()[0]:.2f}")
        print(f"{'setting':<36}{'threads':>8}{'plans':>7}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}"
              f"{'first ms':>10}")
        for label, r in rows.items():
            print(f"{label:<36}{r['threads']:>8}{r['plans']:>7}{r['p50']:>9.2f}{r['p99']:>9.2f}"
                  f"{r['max']:>9.2f}{r['first']:>10.2f}")
        one, default = rows["1 thread, warm-up (default)"], rows["torch default threads, no warm-up"]
        spun = rows["1 thread, spin-wait (spin=True)"]
        print(f"p99 default threads / one thread: {default['p99'] / one['p99']:.1f}x; spin-wait / sleep: "
              f"{spun['p99'] / one['p99']:.2f}x")
        for label, r in (("one thread", one), ("one thread, spin-wait", spun)):
            verdict = "met" if r["p99"] <= TARGET_P99_MS else "NOT met"
            print(f"goal p99 <= {TARGET_P99_MS:g} ms, {label}: {verdict}")
    finally:
        if busy is not None:
            busy.terminate()
            busy.wait(timeout=30)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
