"""Preprocessing time on a simulated collection of the paper's size (513,587 samples).

    python benchmarks/bench_preprocess.py [--cache DIR] [--tiny]

Reuses bench_ingest's cached collection, ingests it into a fresh store, makes a dataset version and
times ``preprocess`` (100 Hz, M = 10, default split). Target (issue 5): under 20 s on 2 cores.
``--tiny`` times three short trials instead (what tests/test_benchmarks.py runs, so that the script
cannot break unseen).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ingest import _samples, ensure_collection

from cutlab.ingest.run import IngestOptions, ingest
from cutlab.paths import Home
from cutlab.preprocess import PreprocessConfig, preprocess
from cutlab.store.datasets import Selection, create_version
from cutlab.store.trials import TrialStore


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "cutlab-bench-collection")
    ap.add_argument("--tiny", action="store_true", help="three 3 s trials (a smoke run of the script)")
    args = ap.parse_args()
    if args.tiny:
        from cutlab.rig.config import RigConfig
        from cutlab.workflows.collect import CollectConfig, collect

        args.cache = args.cache.with_name(args.cache.name + "-tiny")
        collect(CollectConfig(objects=("cake", "cucumber", "lemon"), trials_per_object=1, seed=0,
                              out=args.cache, rig=RigConfig(time_limit=3.0)))
        files = sorted(args.cache.glob("*.mcap"))
    else:
        files = ensure_collection(args.cache)
    with tempfile.TemporaryDirectory() as tmp, TrialStore(Home(Path(tmp))) as store:
        ingest(store, files, IngestOptions())
        create_version(store, "bench", Selection())
        t0 = time.perf_counter()
        out = preprocess(store, "bench@v1", PreprocessConfig(rate_hz=100.0, input_kind="reference_force"))
        wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        again = preprocess(store, "bench@v1", PreprocessConfig(rate_hz=100.0, input_kind="reference_force"))
        noop = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in Path(out.folder).iterdir())
    blocks = sum(d["blocks"] for d in out.splits.values())
    print(f"collection: {len(files)} trials, {_samples(files):,} samples")
    print(f"preprocess: {wall:.2f} s -> {blocks:,} blocks ({out.splits}), {size / 1e6:.1f} MB of files")
    print(f"second run ({again.status}): {noop:.3f} s")
    print(f"target < 20 s: {'ok' if wall < 20 else 'MISSED'}")


if __name__ == "__main__":
    main()
