"""Wall time of short CLI commands against a bare interpreter start (issue 29: a CLI that starts at
once).

    python benchmarks/bench_startup.py [--home HOME] [--repeats 5]

Runs ``cutlab --help``, ``cutlab objects list`` and ``cutlab trials list`` (in ``--home``, default a
fresh home with an empty store) ``--repeats`` times each as subprocesses and prints the median wall
time of each, beside ``python -c pass`` and the ratio to it. Goals: ``--help`` <= 0.5 s and
``trials list`` <= 1 s on the 2-core reference machine, quiet.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _median_wall(cmd: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--home", type=Path, help="home whose store `trials list` lists (default: an empty one)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    tmp = None
    home = args.home
    if home is None:
        from cutlab.paths import Home
        from cutlab.store.trials import TrialStore

        tmp = Path(tempfile.mkdtemp(prefix="cutlab-bench-startup-"))
        home = tmp / "home"
        TrialStore(Home(home)).close()  # an empty store: the catalog exists
    cli = [sys.executable, "-m", "cutlab"]
    try:
        base = _median_wall([sys.executable, "-c", "pass"], args.repeats)
        print(f"{'command':<28}{'median s':>10}{'x python -c pass':>18}")
        print(f"{'python -c pass':<28}{base:>10.3f}{1.0:>18.1f}")
        for label, cmd in (("cutlab --help", ["--help"]), ("cutlab objects list", ["objects", "list"]),
                           ("cutlab trials list", ["--home", str(home), "trials", "list"])):
            t = _median_wall(cli + cmd, args.repeats)
            print(f"{label:<28}{t:>10.3f}{t / base:>18.1f}")
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
