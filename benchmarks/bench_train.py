"""Training throughput and wall time of the three stages at the paper's sizes (513,587 samples).

    python benchmarks/bench_train.py [--epochs N] [--cache DIR]

Reuses bench_ingest's cached collection: ingests it into a fresh temporary home, makes a dataset
version, preprocesses it (100 Hz, M = 10, default split) and trains the default network
(``DynamicsConfig()``, ``TrainConfig()`` but ``N`` epochs per stage and no early stopping). Prints,
per stage, the measured seconds and training throughput (windows of the stage's horizon per second,
one window = one training sample), and the extrapolation of a full run (``TrainConfig()``'s epoch
counts, i.e. without early stopping: an upper bound). Target (training issue): all three stages
under 15 minutes on 2 CPU cores.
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
from cutlab.model.runs import create_run
from cutlab.model.stages import STAGES, RunConfig, TrainConfig, load_config, stage_horizon
from cutlab.model.threads import torch_threads
from cutlab.model.train import train_run
from cutlab.paths import Home
from cutlab.preprocess import PreprocessConfig, preprocess
from cutlab.store.datasets import Selection, create_version
from cutlab.store.trials import TrialStore

TARGET_S = 15 * 60


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=3, help="epochs measured per stage (default 3)")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch threads of train_run (default: cutlab's choice; 0: torch's default)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "cutlab-bench-collection")
    args = ap.parse_args()
    files = ensure_collection(args.cache)

    with tempfile.TemporaryDirectory() as tmp:
        home = Home(Path(tmp))
        with TrialStore(home) as store:
            ingest(store, files, IngestOptions())
            create_version(store, "bench", Selection())
            out = preprocess(store, "bench@v1", PreprocessConfig())
        folder = out.folder
        n = args.epochs
        mcfg, tcfg = load_config(None, 10, {f"{s}_epochs": n for s in STAGES} | {"patience": n + 1})
        run = create_run(home, folder, RunConfig(mcfg, tcfg), STAGES, "bench")
        t0 = time.perf_counter()
        with torch_threads(args.threads) as used:
            doc = train_run(home, run, threads=args.threads).to_dict()
        wall = time.perf_counter() - t0
    full = TrainConfig()
    blocks = sum(d["blocks"] for d in out.splits.values())
    per_split = ", ".join(f"{s} {d['blocks']}" for s, d in out.splits.items())
    print(f"collection: {len(files)} trials, {_samples(files):,} samples -> {blocks:,} blocks ({per_split})")
    print(f"network: {mcfg.to_dict()}")
    print(f"train: batch {tcfg.batch_size}, horizon {tcfg.horizon}, lr {tcfg.lr}; torch threads "
          f"{used}; measured {n} epoch(s) per stage")
    total_extra = 0.0
    for s in STAGES:
        d = doc["stages"][s]
        per_epoch = d["seconds"] / d["epochs"]
        rate = d["train_windows"] * d["epochs"] / d["seconds"]
        extra = per_epoch * full.epochs(s)
        total_extra += extra
        print(f"  {s:<7} measured {d['seconds']:7.1f} s for {d['epochs']} epochs = {per_epoch:6.2f} s/epoch, "
              f"{rate:9,.0f} windows/s ({d['train_windows']:,} train windows, H={stage_horizon(s, tcfg)}); "
              f"extrapolated {full.epochs(s)} epochs: {extra / 60:5.1f} min")
    print(f"measured wall time of train_run ({n} epochs per stage, incl. data loading and evaluation): "
          f"{wall:.1f} s")
    print(f"extrapolated full run ({'/'.join(str(full.epochs(s)) for s in STAGES)} epochs, no early stop): "
          f"{total_extra / 60:.1f} min -> target < 15 min: {'ok' if total_extra < TARGET_S else 'MISSED'}")


if __name__ == "__main__":
    main()
