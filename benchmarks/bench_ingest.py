"""Ingest throughput on a simulated collection of the paper's size (513,587 samples).

    python benchmarks/bench_ingest.py [--cache DIR]

Collects (once, cached in ``--cache``) rig trials until their samples add up to the paper's
513,587, ingests them into a fresh store, and prints messages/s and MB/s of ingest plus validation
against decoding the same files message by message with ``mcap_ros2``'s decoder (measured on a
sample of the files). Target (issue 3): ingest at least 5x that decoder.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from cutlab.ingest.run import IngestOptions, ingest
from cutlab.logs.trial_mcap import read_metadata
from cutlab.paths import Home
from cutlab.rig.objects import BUILTIN_NAMES
from cutlab.store.trials import TrialStore
from cutlab.workflows.collect import CollectConfig, collect

PAPER_SAMPLES = 513_587


def _samples(files: list[Path]) -> int:
    return sum(round(read_metadata(f)["outcome"]["sim_time_s"] * 100) + 1 for f in files)


def ensure_collection(cache: Path) -> list[Path]:
    """Enough trials over the eight training classes to reach the paper's sample count."""
    per_object = 1
    while True:
        objs = tuple(n for n in BUILTIN_NAMES if n not in ("potato", "carrot"))
        collect(CollectConfig(objects=objs, trials_per_object=per_object, seed=0, out=cache))
        files = sorted(cache.glob("*.mcap"))
        total = _samples(files)
        if total >= PAPER_SAMPLES:
            return files
        per_object = int(per_object * PAPER_SAMPLES / max(total, 1)) + 1


def mcap_ros2_rate(files: list[Path]) -> tuple[float, int]:
    """Messages per second of decoding every message with mcap_ros2's decoder."""
    n = 0
    t0 = time.perf_counter()
    for f in files:
        with open(f, "rb") as fh:
            for _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                n += 1
    return n / (time.perf_counter() - t0), n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "cutlab-bench-collection")
    args = ap.parse_args()
    files = ensure_collection(args.cache)
    samples = _samples(files)
    nbytes = sum(f.stat().st_size for f in files)
    ref_rate, _ = mcap_ros2_rate(files[:: max(1, len(files) // 12)])
    with tempfile.TemporaryDirectory() as tmp, TrialStore(Home(Path(tmp))) as store:
        t0 = time.perf_counter()
        summary = ingest(store, files, IngestOptions())
        wall = time.perf_counter() - t0
    messages = 0
    for f in files:
        with open(f, "rb") as fh:
            messages += make_reader(fh).get_summary().statistics.message_count
    rate = messages / wall
    print(f"collection: {len(files)} trials, {samples:,} samples, {messages:,} messages, "
          f"{nbytes / 1e6:.1f} MB ({summary.counts()})")
    print(f"ingest + validation: {wall:.2f} s = {rate:,.0f} messages/s, {nbytes / 1e6 / wall:.1f} MB/s")
    print(f"mcap_ros2 decoder, message by message: {ref_rate:,.0f} messages/s")
    print(f"ratio: {rate / ref_rate:.1f}x (target >= 5x)")


if __name__ == "__main__":
    main()
