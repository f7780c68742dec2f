"""Benchmark the trial log: write and read a 60 s trial at 100 Hz with every topic.

Prints the median of several runs of:

* ``write_trial`` (6,000 samples x 6 topics = 36,000 messages) and, for comparison, writing the
  same pre-encoded payloads with ``mcap.writer.Writer.add_message`` one by one;
* ``read_trial``, and reading the same file message by message with ``mcap_ros2``'s decoder;
* ``write_log`` / ``read_log`` of the same sizes with every topic on its own jittered clock (a
  real robot's log), and ``read_ros2`` of that file as a foreign ROS 2 recording;
* decoding alone: ``cutlab.logs.cdr.decode`` on each topic's raw payloads vs ``mcap_ros2``'s
  decoder called per message.

Run: ``python benchmarks/bench_trial_log.py [--samples 6000] [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from cutlab.ingest.ros2 import read_ros2
from cutlab.logs import cdr, read_log, read_trial, topics, write_log, write_trial
from cutlab.trial import Series, TrialLog, TrialRecord, record_to_log

RATE_HZ = 100


def make_record(n: int) -> TrialRecord:
    """A seeded trial of ``n`` samples at 100 Hz with the 5 canonical topics and 1 sim topic."""
    rng = np.random.default_rng(0)
    return TrialRecord(
        t_ns=np.arange(n, dtype=np.int64) * (1_000_000_000 // RATE_HZ),
        position=rng.normal(size=(n, 3)),
        orientation=rng.normal(size=(n, 4)),
        force=rng.normal(size=(n, 3)),
        torque=rng.normal(size=(n, 3)),
        reference_force=rng.normal(size=(n, 3)),
        cmd_vel=rng.normal(size=(n, 3)),
        desired_position=rng.normal(size=(n, 3)),
        sim={"cut_depth": rng.normal(size=n)},
        metadata={"object": {"class": "carrot"}, "seed": 0, "source": "sim"},
    )


def per_topic_clocks(record: TrialRecord) -> TrialLog:
    """The record's signals with each topic on its own clock: offset and jittered by up to
    30% of a period, as unsynchronised sensors are."""
    log = record_to_log(record)
    rng = np.random.default_rng(1)
    period = 1_000_000_000 // RATE_HZ
    n = len(record)

    def clock(k: int) -> np.ndarray:
        jitter = rng.integers(0, int(0.3 * period), n)
        return 1_700_000_000_000_000_000 + k * 1_234_567 + np.arange(n, dtype=np.int64) * period + jitter

    series = {role: Series(clock(k), s.values) for k, (role, s) in enumerate(log.series.items())}
    sim = {name: Series(clock(10 + k), s.values) for k, (name, s) in enumerate(log.sim.items())}
    return TrialLog(series=series, sim=sim, metadata=log.metadata)


def median_s(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` in seconds (after one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def raw_messages(path: Path) -> dict[str, tuple[object, list, list[bytes]]]:
    """Topic -> (schema, log times, payloads) as stored in the file."""
    out: dict[str, tuple[object, list, list[bytes]]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            entry = out.setdefault(channel.topic, (schema, [], []))
            entry[1].append(message.log_time)
            entry[2].append(message.data)
    return out


def write_with_mcap_writer(path: Path, raw: dict[str, tuple[object, list, list[bytes]]]) -> None:
    """The same messages through ``Writer.add_message``, one call per message, in time order."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        ids = []
        for topic, (schema, _, _) in raw.items():
            sid = w.register_schema(schema.name, schema.encoding, schema.data)
            ids.append(w.register_channel(topic, "cdr", sid))
        streams = [(times, payloads) for _, times, payloads in raw.values()]
        for i in range(len(streams[0][0])):
            for cid, (times, payloads) in zip(ids, streams, strict=True):
                w.add_message(cid, times[i], payloads[i], times[i])
        w.finish()


def read_with_mcap_ros2(path: Path) -> dict[str, list]:
    """Every message decoded by ``mcap_ros2``, kept per topic (what a naive reader does)."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=6000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    record = make_record(args.samples)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "trial.mcap"
        t_write = median_s(lambda: write_trial(path, record, mjcf="<mujoco/>"), args.repeats)
        raw = raw_messages(path)
        n_messages = sum(len(p) for _, _, p in raw.values())
        t_add = median_s(lambda: write_with_mcap_writer(Path(tmp) / "ref.mcap", raw), 3)
        t_read = median_s(lambda: read_trial(path), args.repeats)
        t_ros2 = median_s(lambda: read_with_mcap_ros2(path), 3)

        factory = DecoderFactory()
        decoders = {t: factory.decoder_for("cdr", s) for t, (s, _, _) in raw.items()}
        # The topics the bulk decoder reads (not the viewer topics /tf and /cutlab/plan).
        fixed = {t: v for t, v in raw.items() if v[0].name in cdr.MESSAGE_TYPES}
        t_bulk = median_s(lambda: [cdr.decode(s.name, p) for s, _, p in fixed.values()], args.repeats)
        t_each = median_s(lambda: [list(map(decoders[t], p)) for t, (_, _, p) in fixed.items()], 3)
        size = path.stat().st_size

        log = per_topic_clocks(record)
        log_path = Path(tmp) / "log.mcap"
        t_write_log = median_s(lambda: write_log(log_path, log), args.repeats)
        t_read_log = median_s(lambda: read_log(log_path), args.repeats)
        t_foreign = median_s(lambda: read_ros2(log_path, dict(topics.ROLE_TOPICS)), args.repeats)
        log_size = log_path.stat().st_size

    print(
        f"trial: {args.samples} samples x {len(raw)} topics = {n_messages} messages, "
        f"{size / 1e6:.2f} MB"
    )
    print(f"write_trial:                          {t_write * 1e3:8.1f} ms")
    print(
        f"  mcap Writer.add_message per message: {t_add * 1e3:8.1f} ms "
        f"(payloads pre-encoded; {t_add / t_write:.1f}x write_trial)"
    )
    print(f"read_trial:                           {t_read * 1e3:8.1f} ms")
    print(
        f"  mcap_ros2 decoder per message:      {t_ros2 * 1e3:8.1f} ms "
        f"({t_ros2 / t_read:.0f}x read_trial)"
    )
    print(f"decode only, bulk (cutlab.logs.cdr):  {t_bulk * 1e3:8.1f} ms")
    print(
        f"  mcap_ros2 decoder per message:      {t_each * 1e3:8.1f} ms "
        f"({t_each / t_bulk:.0f}x bulk)"
    )
    print(f"a clock per topic, same sizes ({log_size / 1e6:.2f} MB):")
    print(f"write_log:                            {t_write_log * 1e3:8.1f} ms")
    print(f"read_log:                             {t_read_log * 1e3:8.1f} ms")
    print(f"read_ros2 (as a foreign recording):   {t_foreign * 1e3:8.1f} ms")


if __name__ == "__main__":
    main()
