"""Peak memory of ingesting one very long ROS 2 bag (issue 16, defect 13).

    python benchmarks/bench_ingest_memory.py [--messages 10000000] [--cache DIR]

Writes (once, cached in ``--cache``) a rosbag2 folder with mcap storage: a 1 kHz
``geometry_msgs/msg/WrenchStamped`` topic and a 1 kHz ``geometry_msgs/msg/PoseStamped`` topic,
``--messages`` messages in all (10 million: 83 minutes of recording), frame ids of two lengths so
that payload sizes vary as on a real robot. Then ingests it into a fresh store in a child process
and prints the child's peak resident set size against the size of the bag and of the decoded
arrays (float64 values and int64 times of both roles). Target (issue 16): peak RSS at most about
2x the decoded arrays.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cutlab.logs import cdr, msgdefs, topics

RATE_HZ = 1000
T0_NS = 1_712_000_000_000_000_000
_CHUNK = 1_000_000  # messages encoded per piece (keeps the generator's own memory small)

METADATA_YAML = """rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  relative_file_paths: [long_0.mcap]
  duration: {{nanoseconds: {duration}}}
  starting_time: {{nanoseconds_since_epoch: {t0}}}
  message_count: {n}
  topics_with_message_count: []
  compression_format: ""
  compression_mode: ""
"""


def _payloads(schema: str, values: np.ndarray, stamps: np.ndarray) -> list[bytes]:
    """CDR payloads with frame ids alternating between two lengths, so sizes vary."""
    a = cdr.encode(schema, values[0::2], stamps[0::2], frame_id="tool0")
    b = cdr.encode(schema, values[1::2], stamps[1::2], frame_id="ft_sensor_link")
    out: list[bytes] = [b""] * len(values)
    out[0::2] = [r.tobytes() for r in a]
    out[1::2] = [r.tobytes() for r in b]
    return out


def write_bag(folder: Path, messages: int) -> Path:
    """The bag folder, written with the mcap library's own Writer (as rosbag2 would)."""
    from mcap.writer import CompressionType, Writer

    folder.mkdir(parents=True, exist_ok=True)
    storage = folder / "long_0.mcap"
    per_topic = messages // 2
    rng = np.random.default_rng(0)
    tmp = storage.with_suffix(".part")
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="cutlab-bench")
        ids = {}
        for topic, schema in (("/ft/wrench", topics.WRENCH_STAMPED), ("/tool/pose", topics.POSE_STAMPED)):
            sid = w.register_schema(schema, "ros2msg", msgdefs.schema_data(schema))
            ids[schema] = w.register_channel(topic, "cdr", sid)
        for start in range(0, per_topic, _CHUNK):
            n = min(_CHUNK, per_topic - start)
            stamps = T0_NS + (start + np.arange(n, dtype=np.int64)) * (10**9 // RATE_HZ)
            wrench = _payloads(topics.WRENCH_STAMPED, rng.normal(0, 3, (n, 6)), stamps)
            pose = rng.normal(0, 0.01, (n, 7))
            pose[:, 3:] = [0.0, 0.0, 0.0, 1.0]
            pose = _payloads(topics.POSE_STAMPED, pose, stamps)
            for i in range(n):
                t = int(stamps[i]) + 50_000
                w.add_message(ids[topics.WRENCH_STAMPED], t, wrench[i], t)
                w.add_message(ids[topics.POSE_STAMPED], t, pose[i], t)
        w.finish()
    tmp.rename(storage)
    (folder / "metadata.yaml").write_text(METADATA_YAML.format(
        duration=per_topic * 10**9 // RATE_HZ, t0=T0_NS, n=2 * per_topic))
    return folder


def _child(bag: Path, home: Path) -> None:
    from cutlab.ingest.run import IngestOptions, ingest
    from cutlab.paths import Home
    from cutlab.store.trials import TrialStore

    t0 = time.perf_counter()
    with TrialStore(Home(home)) as store:
        summary = ingest(store, [bag], IngestOptions(object_name="carrot"))
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(f"{summary.counts()} {wall:.2f} {peak}")
    for r in summary.rejected:
        print("rejected:", r.reason, file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=10_000_000)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "cutlab-bench-longbag")
    ap.add_argument("--child", nargs=2, type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(*args.child)
        return
    bag = args.cache / f"bag-{args.messages}"
    if not (bag / "metadata.yaml").exists():
        t = time.perf_counter()
        write_bag(bag, args.messages)
        print(f"wrote {bag} in {time.perf_counter() - t:.0f} s")
    size = (bag / "long_0.mcap").stat().st_size
    per_topic = args.messages // 2
    decoded = per_topic * (7 + 6) * 8 + 2 * per_topic * 8  # values + times of both roles
    with tempfile.TemporaryDirectory() as home:
        out = subprocess.run([sys.executable, __file__, "--child", str(bag), home],
                             capture_output=True, text=True, check=True)
    counts, wall, peak = out.stdout.rsplit(" ", 2)
    peak_b = int(peak)
    print(f"bag: {args.messages:,} messages, {size / 1e6:.0f} MB; decoded arrays {decoded / 1e6:.0f} MB")
    print(f"ingest: {counts} in {float(wall):.1f} s")
    print(f"peak RSS: {peak_b / 1e9:.2f} GB = {peak_b / size:.1f}x the bag, "
          f"{peak_b / decoded:.2f}x the decoded arrays (target <= ~2x)")
    if out.stderr.strip():
        print(out.stderr.strip())


if __name__ == "__main__":
    main()
