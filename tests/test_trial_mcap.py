"""Trial logs (MCAP): official readers agree bit for bit, round trips (one clock and a clock
per topic), bulk CDR, failures."""

from __future__ import annotations

import hashlib
import io
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Schema
from mcap.writer import IndexType, Writer
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer

with warnings.catch_warnings():
    # mcap_ros2 0.6.0's reader module warns, wrongly, that "mcap_ros1.reader" is deprecated.
    warnings.simplefilter("ignore", DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

from cutlab.errors import InputError
from cutlab.logs import cdr, mcap_read, mcap_write, msgdefs, topics
from cutlab.logs.trial_mcap import read_info, read_log, read_metadata, read_trial, write_log, write_trial
from cutlab.trial import Series, TrialInfo, TrialLog, TrialRecord, record_to_log

N = 500
MJCF = '<mujoco model="rig"><worldbody><body name="knife"/></worldbody></mujoco>\n'
# Values whose bits a careless decoder would change: a NaN with a payload, -0.0, inf, a
# subnormal.
SPECIAL = np.array([0x7FF8000000000123, 0x8000000000000000, 0x7FF0000000000000, 1], np.uint64)
SPECIAL = SPECIAL.view(np.float64)


def _random(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Seeded normal values with the special values planted at the start."""
    out = rng.normal(size=shape)
    flat = out.reshape(-1)
    flat[: len(SPECIAL)] = SPECIAL
    return out


def make_record(**overrides) -> TrialRecord:
    """A synthetic trial of N samples with every optional signal present."""
    rng = np.random.default_rng(1234)
    # Epoch-scale start time with sub-second jitter, so both sec and nanosec matter.
    t_ns = 1_700_000_000_123_456_789 + np.arange(N, dtype=np.int64) * 10_000_000
    t_ns += rng.integers(0, 1000, N)
    fields = dict(
        t_ns=t_ns,
        position=_random(rng, (N, 3)),
        orientation=_random(rng, (N, 4)),
        force=_random(rng, (N, 3)),
        torque=_random(rng, (N, 3)),
        reference_force=_random(rng, (N, 3)),
        cmd_vel=_random(rng, (N, 3)),
        desired_position=_random(rng, (N, 3)),
        sim={"cut_depth": _random(rng, (N,)), "blade_velocity": _random(rng, (N, 3))},
        metadata={
            "object": {"class": "carrot", "params": {"stiffness": 1.5, "dims": [0.1, 0.02]}},
            "controller": {"name": "mpc", "horizon": 20, "weights": {"force": 1.0}},
            "seed": 7,
            "source": "sim",
            "outcome": {"success": True, "cut_depth_m": 0.0123, "notes": None},
            "label": "größe",
        },
    )
    fields.update(overrides)
    return TrialRecord(**fields)


def bits(a) -> np.ndarray:
    """The float64 bit patterns of ``a`` (so that NaN == NaN and -0.0 != 0.0)."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.uint64)


def same(a, b) -> bool:
    """Bit-for-bit equality of float arrays."""
    return np.shape(a) == np.shape(b) and np.array_equal(bits(a), bits(b))


def expected_topics(r: TrialRecord) -> dict[str, tuple[str, np.ndarray]]:
    """Topic -> (schema name, N x k values in the order of ``ros_values``)."""
    identity = np.tile([0.0, 0.0, 0.0, 1.0], (N, 1))
    return {
        topics.EE_POSE: (topics.POSE_STAMPED, np.hstack([r.position, r.orientation])),
        topics.WRENCH: (topics.WRENCH_STAMPED, np.hstack([r.force, r.torque])),
        topics.REFERENCE_FORCE: (topics.VECTOR3_STAMPED, r.reference_force),
        topics.CMD_VEL: (topics.TWIST_STAMPED, np.hstack([r.cmd_vel, np.zeros((N, 3))])),
        topics.DESIRED_POSE: (topics.POSE_STAMPED, np.hstack([r.desired_position, identity])),
        topics.TF: (topics.TF_MESSAGE, np.hstack([r.position, r.orientation])),
        "/cutlab/sim/cut_depth": (topics.FLOAT64, r.sim["cut_depth"][:, None]),
        "/cutlab/sim/blade_velocity": (topics.VECTOR3_STAMPED, r.sim["blade_velocity"]),
    }


def ros_values(schema_name: str, m) -> tuple[int | None, str | None, list[float]]:
    """(stamp ns, frame_id, float fields) of a message decoded by mcap_ros2."""
    if schema_name == topics.FLOAT64:
        return None, None, [m.data]
    if schema_name == topics.TF_MESSAGE:  # the knife frame in the world frame
        (t,) = m.transforms
        v, q = t.transform.translation, t.transform.rotation
        assert t.child_frame_id == topics.KNIFE_FRAME
        return (t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec, t.header.frame_id,
                [v.x, v.y, v.z, q.x, q.y, q.z, q.w])
    stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
    if schema_name == topics.POSE_STAMPED:
        p, q = m.pose.position, m.pose.orientation
        vals = [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
    elif schema_name == topics.WRENCH_STAMPED:
        f, t = m.wrench.force, m.wrench.torque
        vals = [f.x, f.y, f.z, t.x, t.y, t.z]
    elif schema_name == topics.TWIST_STAMPED:
        v, w = m.twist.linear, m.twist.angular
        vals = [v.x, v.y, v.z, w.x, w.y, w.z]
    elif schema_name == topics.POINT_STAMPED:
        vals = [m.point.x, m.point.y, m.point.z]
    else:
        vals = [m.vector.x, m.vector.y, m.vector.z]
    return stamp, m.header.frame_id, vals


@pytest.fixture(scope="module")
def record() -> TrialRecord:
    return make_record()


@pytest.fixture(scope="module")
def log(tmp_path_factory, record) -> tuple[Path, str]:
    path = tmp_path_factory.mktemp("logs") / "trial.mcap"
    return path, write_trial(path, record, mjcf=MJCF)


# ------------------------------------------------------------------- official readers agree


def test_mcap_reader_reads_same_values(log, record):
    path, _ = log
    expected = expected_topics(record)
    got: dict[str, list] = {}
    last_time = -1
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == N * len(expected)
        assert {i.compression for i in summary.chunk_indexes} == {"zstd"}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert message.log_time >= last_time  # log-time order across topics
            last_time = message.log_time
            assert schema.name == expected[channel.topic][0]
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert message.log_time == message.publish_time
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = list(reader.iter_attachments())
    assert set(got) == set(expected)
    for topic, (schema_name, values) in expected.items():
        times = np.array([t for t, _ in got[topic]])
        assert np.array_equal(times, record.t_ns)
        decoded = [ros_values(schema_name, m) for _, m in got[topic]]
        assert same(np.array([v for _, _, v in decoded]), values), topic
        if schema_name != topics.FLOAT64:
            assert np.array_equal(np.array([s for s, _, _ in decoded]), record.t_ns)
            assert {fr for _, fr, _ in decoded} == {"world"}
    assert metadata["cutlab.trial"]["cutlab_log_format"] == topics.LOG_FORMAT_VERSION
    assert metadata["cutlab.trial"]["object"] == (
        '{"class": "carrot", "params": {"dims": [0.1, 0.02], "stiffness": 1.5}}'
    )
    assert [(a.name, a.media_type, a.data) for a in attachments] == [
        ("rig.xml", "application/xml", MJCF.encode())
    ]


def test_read_ros2_messages_reads_same_values(log, record):
    path, _ = log
    expected = expected_topics(record)
    got: dict[str, list] = {}
    for m in read_ros2_messages(str(path)):
        assert m.schema.name == expected[m.channel.topic][0]
        assert m.log_time_ns == m.publish_time_ns
        got.setdefault(m.channel.topic, []).append(
            (m.log_time_ns, ros_values(m.schema.name, m.ros_msg)[2])
        )
    assert set(got) == set(expected)
    for topic, (_, values) in expected.items():
        assert np.array_equal([t for t, _ in got[topic]], record.t_ns)
        assert same(np.array([v for _, v in got[topic]]), values), topic


# ------------------------------------------------------------------------------- round trip


def assert_records_equal(a: TrialRecord, b: TrialRecord) -> None:
    assert a.t_ns.dtype == np.int64 and np.array_equal(a.t_ns, b.t_ns)
    for name in ("position", "orientation", "force", "torque"):
        assert same(getattr(a, name), getattr(b, name)), name
    for name in ("reference_force", "cmd_vel", "desired_position"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        assert x is None or same(x, y), name
    assert a.sim.keys() == b.sim.keys()
    for name in a.sim:
        assert same(a.sim[name], b.sim[name]), name
    assert a.metadata == b.metadata


def test_read_trial_round_trips_exactly(log, record):
    path, digest = log
    got, attachments = read_trial(path)
    assert_records_equal(got, record)
    assert attachments == {"rig.xml": MJCF.encode()}
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    meta = read_metadata(path)
    assert meta == {"cutlab_log_format": topics.LOG_FORMAT_VERSION, **record.metadata}


def test_read_info_is_the_metadata_typed(tmp_path):
    """A rig trial's identity, typed; the rest stays in the open record."""
    from cutlab.rig.config import RigConfig
    from cutlab.rig.controllers import make_controller
    from cutlab.rig.objects import get_object
    from cutlab.rig.runner import run_trial

    path = tmp_path / "cake.mcap"
    done = run_trial(get_object("cake"), make_controller("fixed", {"k_a": 0.004}), 3,
                     RigConfig(time_limit=1.0), log_path=path)
    info = read_info(path)
    assert info == TrialInfo.of(read_metadata(path)) == done.record.info
    assert (info.source, info.object, info.seed, info.controller) == ("sim", "cake", 3, "fixed")
    assert info.controller_params["k_a"] == 0.004 and info.rig["time_limit"] == 1.0
    assert info.outcome["cut_depth_mm"] == done.outcome.cut_depth_mm
    assert info.object_instance["class"] == "cake" and info.object_instance["seed"] == 3


def test_trial_info_reads_a_malformed_record_as_missing_parts():
    """A part of another type than named reads as None or empty, never raises (ingest's validation
    refuses such records; the readers of stored logs must not crash on one)."""
    info = TrialInfo.of({"seed": True, "object": 3, "controller": "fixed", "provenance": [1],
                         "outcome": "cut", "run": "12_05/04"})
    assert (info.seed, info.object, info.controller, info.run) == (None, None, "fixed", "12_05/04")
    assert info.provenance == {} and info.outcome == {} and info.controller_params == {}
    real = TrialInfo.of({"source": "real", "controller": {"name": "fixed", "params": {"k_a": 0.004}},
                         "provenance": {"source_name": "04"}})
    assert real.seed is None and real.controller_params == {"k_a": 0.004}
    assert real.provenance["source_name"] == "04"


def test_write_is_deterministic(tmp_path, record, log):
    assert write_trial(tmp_path / "again.mcap", record, mjcf=MJCF) == log[1]


def test_optional_arrays_none_give_no_topics(tmp_path):
    r = make_record(reference_force=None, cmd_vel=None, desired_position=None, sim={})
    path = tmp_path / "minimal.mcap"
    write_trial(path, r)
    with open(path, "rb") as f:
        reader = make_reader(f)
        found = {c.topic for c in reader.get_summary().channels.values()}
        assert list(reader.iter_attachments()) == []
    assert found == {topics.EE_POSE, topics.WRENCH, topics.TF}  # /tf: the knife frame for viewers
    got, attachments = read_trial(path)
    assert_records_equal(got, r)
    assert attachments == {}


def test_empty_trial_round_trips(tmp_path):
    empty = np.empty((0, 3))
    r = TrialRecord(np.empty(0, np.int64), empty, np.empty((0, 4)), empty, empty)
    write_trial(tmp_path / "empty.mcap", r)
    got, _ = read_trial(tmp_path / "empty.mcap")
    assert len(got) == 0 and got.position.shape == (0, 3)


def rewrite(src: Path, dst: Path, keep=lambda topic, i: True, metadata=None, **writer_args) -> None:
    """Copy an MCAP through mcap's own Writer, dropping messages where ``keep`` is false (and
    channels left with no message); ``metadata`` (name -> map) replaces the metadata records."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(out, **writer_args)
        w.start(profile="ros2")
        schema_ids = {
            s.id: w.register_schema(s.name, s.encoding, s.data) for s in summary.schemas.values()
        }
        channel_ids: dict[int, int] = {}
        counts: dict[str, int] = {}
        for _, c, m in reader.iter_messages():
            i = counts[c.topic] = counts.get(c.topic, -1) + 1
            if not keep(c.topic, i):
                continue
            if c.id not in channel_ids:
                channel_ids[c.id] = w.register_channel(
                    c.topic, c.message_encoding, schema_ids[c.schema_id]
                )
            w.add_message(channel_ids[c.id], m.log_time, m.data, m.publish_time)
        records = {m.name: m.metadata for m in reader.iter_metadata()} if metadata is None else metadata
        for name, record in records.items():
            w.add_metadata(name, record)
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()


@pytest.mark.parametrize(
    "writer_args",
    [dict(index_types=IndexType.NONE), dict(use_chunking=False), dict(use_summary_offsets=False)],
)
def test_reads_files_from_other_writers(tmp_path, log, record, writer_args):
    # Without chunk or message indexes the reader falls back to mcap's linear reading.
    rewrite(log[0], tmp_path / "other.mcap", **writer_args)
    got, attachments = read_trial(tmp_path / "other.mcap")
    assert_records_equal(got, record)
    assert attachments == {"rig.xml": MJCF.encode()}


# ---------------------------------------------------------------------------------- bulk CDR


def test_bulk_decoder_equals_mcap_ros2_decoder(log):
    path, _ = log
    factory = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        raw: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages():
            raw.setdefault(channel.topic, [schema, []])[1].append(message.data)
    for topic, (schema, payloads) in raw.items():
        if topic == topics.TF:  # a viewer topic, not one the bulk decoder reads
            continue
        decode_one = factory.decoder_for("cdr", schema)
        reference = [ros_values(schema.name, decode_one(p)) for p in payloads]
        bulk = cdr.decode(schema.name, payloads)
        assert same(bulk.values, [v for _, _, v in reference]), topic
        if bulk.sec is not None:
            assert np.array_equal(bulk.stamp_ns, [s for s, _, _ in reference])
            assert list(bulk.frame_id) == [fr for _, fr, _ in reference]
        # An N x size array decodes the same as the list of payloads.
        rows = np.frombuffer(b"".join(payloads), np.uint8).reshape(len(payloads), -1)
        assert same(cdr.decode(schema.name, rows).values, bulk.values)


def ros2_encoded(schema_name: str, frame_ids: list[str], rng) -> list[tuple[bytes, object]]:
    """Messages encoded by mcap_ros2's own writer, with the given frame_ids: (payload, msg)."""
    stream = io.BytesIO()
    writer = Ros2Writer(stream)
    schema = writer.register_msgdef(schema_name, msgdefs.MSGDEFS[schema_name])
    for i, frame_id in enumerate(frame_ids):
        v = [float(x) for x in rng.normal(size=7)]
        first, second = dict(zip("xyz", v[:3], strict=True)), dict(zip("xyz", v[3:6], strict=True))
        # mcap_ros2 0.6.0 takes Time.sec as uint32 (ROS 2: int32), so no negative seconds here.
        header = {"stamp": {"sec": i + 2, "nanosec": 999_999_999 - i}, "frame_id": frame_id}
        msg = {
            topics.POSE_STAMPED: {"pose": {"position": first, "orientation": second | {"w": v[6]}}},
            topics.WRENCH_STAMPED: {"wrench": {"force": first, "torque": second}},
            topics.VECTOR3_STAMPED: {"vector": first},
        }[schema_name]
        msg["header"] = header
        writer.write_message("/t", schema, msg, log_time=i, publish_time=i)
    writer.finish()
    stream.seek(0)
    reader = make_reader(stream, decoder_factories=[DecoderFactory()])
    return [(m.data, d) for _, _, m, d in reader.iter_decoded_messages()]


@pytest.mark.parametrize(
    "schema_name", [topics.POSE_STAMPED, topics.WRENCH_STAMPED, topics.VECTOR3_STAMPED]
)
def test_bulk_decoder_handles_varying_frame_ids(schema_name):
    frame_ids = ["world", "", "a", "base_link", "world", "a_much_longer_frame_name", "wörld", "a"]
    msgs = ros2_encoded(schema_name, frame_ids, np.random.default_rng(5))
    payloads = [p for p, _ in msgs]
    assert len({len(p) for p in payloads}) > 1
    bulk = cdr.decode(schema_name, payloads)
    reference = [ros_values(schema_name, m) for _, m in msgs]
    assert same(bulk.values, [v for _, _, v in reference])
    assert np.array_equal(bulk.stamp_ns, [s for s, _, _ in reference])
    assert list(bulk.frame_id) == frame_ids == [fr for _, fr, _ in reference]


def test_bulk_encoder_matches_mcap_ros2_bytes():
    msgs = ros2_encoded(topics.WRENCH_STAMPED, ["world"] * 4, np.random.default_rng(9))
    decoded = cdr.decode(topics.WRENCH_STAMPED, [p for p, _ in msgs])
    encoded = cdr.encode(topics.WRENCH_STAMPED, decoded.values, decoded.stamp_ns)
    assert [row.tobytes() for row in encoded] == [p for p, _ in msgs]


@settings(max_examples=40, deadline=None)
@given(
    schema_name=st.sampled_from(sorted(cdr.MESSAGE_TYPES)),
    frame_id=st.text(st.characters(exclude_characters="\x00", exclude_categories=["Cs"])),
    n=st.integers(0, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_bulk_encoding_decodes_identically_with_mcap_ros2(schema_name, frame_id, n, seed):
    rng = np.random.default_rng(seed)
    k = cdr.MESSAGE_TYPES[schema_name].n_values
    values = rng.normal(size=(n, k))
    values.reshape(-1)[: min(n * k, len(SPECIAL))] = SPECIAL[: n * k]
    stamps = rng.integers(0, 2**31 * 1_000_000_000, n)
    rows = cdr.encode(schema_name, values, stamps, frame_id=frame_id)
    assert rows.shape == (n, cdr.payload_size(schema_name, frame_id))
    decode_one = DecoderFactory().decoder_for(
        "cdr",
        Schema(id=1, name=schema_name, encoding="ros2msg", data=msgdefs.schema_data(schema_name)),
    )
    reference = [ros_values(schema_name, decode_one(row.tobytes())) for row in rows]
    assert same(np.reshape([v for _, _, v in reference], (n, k)), values)
    bulk = cdr.decode(schema_name, [row.tobytes() for row in rows])
    assert same(bulk.values, values)
    if cdr.MESSAGE_TYPES[schema_name].stamped:
        assert [s for s, _, _ in reference] == list(stamps) == list(bulk.stamp_ns)
        assert [fr for _, fr, _ in reference] == [frame_id] * n == list(bulk.frame_id)


def test_bulk_decoder_rejects_bad_payloads():
    good = cdr.encode(topics.WRENCH_STAMPED, np.zeros((2, 6)), np.array([0, 1]))[0].tobytes()
    with pytest.raises(ValueError, match="encapsulation header 00 00 00 00"):
        cdr.decode(topics.WRENCH_STAMPED, [good, b"\x00\x00" + good[2:]])
    with pytest.raises(ValueError, match="does not match a frame_id"):
        cdr.decode(topics.WRENCH_STAMPED, [good[:-8]])
    with pytest.raises(ValueError, match="does not match a frame_id"):
        cdr.decode(topics.WRENCH_STAMPED, [good[:12] + b"\x0d" + good[13:]])
    with pytest.raises(ValueError, match="expected 12"):
        cdr.decode(topics.FLOAT64, [good])
    with pytest.raises(ValueError, match="unsupported message type"):
        cdr.decode("std_msgs/msg/String", [good])


# --------------------------------------------------------------------------------- failures


def test_truncated_and_foreign_files_raise_input_error(tmp_path, log):
    data = log[0].read_bytes()
    cases = {
        "half.mcap": data[: len(data) // 2],
        "no_footer.mcap": data[:-10],
        "tiny.mcap": data[:5],
        "empty.mcap": b"",
        "text.mcap": b"time,force\n0,1.0\n",
    }
    for name, content in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        for fn in (read_trial, read_metadata, read_log):
            with pytest.raises(InputError, match=str(path)):
                fn(path)
    with pytest.raises(InputError, match=r"missing\.mcap"):
        read_trial(tmp_path / "missing.mcap")


def test_corrupt_chunk_raises_input_error(tmp_path, log):
    data = bytearray(log[0].read_bytes())
    data[len(data) // 3] ^= 0xFF
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    for fn in (read_trial, read_log):
        with pytest.raises(InputError, match=str(path)):
            fn(path)


def test_missing_or_wrong_topics_raise_input_error(tmp_path, log):
    path = tmp_path / "no_wrench.mcap"
    rewrite(log[0], path, keep=lambda topic, i: topic != topics.WRENCH)
    with pytest.raises(InputError, match="no /cutlab/wrench topic"):
        read_trial(path)
    path = tmp_path / "short_pose.mcap"
    rewrite(log[0], path, keep=lambda topic, i: topic != topics.EE_POSE or i > 0)
    with pytest.raises(InputError, match="/cutlab/ee_pose: 499 messages whose stamps differ"):
        read_trial(path)
    path = tmp_path / "wrong_schema.mcap"
    with open(path, "wb") as stream:
        w = Ros2Writer(stream)
        schema = w.register_msgdef(topics.VECTOR3_STAMPED, msgdefs.MSGDEFS[topics.VECTOR3_STAMPED])
        for topic in (topics.EE_POSE, topics.WRENCH):
            w.write_message(topic, schema, {"header": {"stamp": {"sec": 0, "nanosec": 0}}}, 0, 0)
        w.add_metadata("cutlab.trial", {"cutlab_log_format": "1"})
        w.finish()
    with pytest.raises(InputError, match="schema 'geometry_msgs/msg/Vector3Stamped', expected"):
        read_trial(path)


def test_failed_write_leaves_no_file(tmp_path, record, monkeypatch):
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"old")
    before = sorted(os.listdir(tmp_path))
    bad = make_record(metadata={"outcome": {"force_peak": float("nan")}})
    with pytest.raises(ValueError, match="metadata"):
        write_trial(tmp_path / "nan.mcap", bad)
    with pytest.raises(ValueError, match="metadata"):
        write_trial(existing, bad)

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        write_trial(tmp_path / "late.mcap", record)
    assert sorted(os.listdir(tmp_path)) == before
    assert existing.read_bytes() == b"old"


@pytest.mark.parametrize(
    "overrides, match",
    [
        (dict(t_ns=np.arange(N)[::-1].copy()), "non-decreasing"),
        (dict(t_ns=np.arange(N) * 1.0), "integer"),
        (dict(force=np.zeros((N, 2))), "force"),
        (dict(sim={"bad/name": np.zeros(N)}), "topic name"),
        (dict(sim={"wide": np.zeros((N, 2))}), "sim"),
        (dict(metadata={"cutlab_log_format": "2"}), "not allowed"),
    ],
)
def test_write_rejects_invalid_records(tmp_path, overrides, match):
    with pytest.raises(ValueError, match=match):
        write_trial(tmp_path / "x.mcap", make_record(**overrides))
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------- TrialLog: a clock per topic

T0 = 1_700_000_000_000_000_000
ATTACHMENTS = {
    "rig.xml": ("application/xml", MJCF.encode()),
    "notes.md": ("text/markdown", b"# run 12\nknife *dull*\n"),
    "raw/blob.bin": ("application/octet-stream", bytes(range(256)) * 3),
    "empty": ("", b""),
}


def _clock(rng: np.random.Generator, rate_hz: float, seconds: float, offset_ns: int) -> np.ndarray:
    """Jittered sample times of one free-running clock."""
    n = int(rate_hz * seconds)
    step = 1e9 / rate_hz
    return T0 + offset_ns + np.round(np.arange(n) * step + rng.uniform(0, 0.3 * step, n)).astype(np.int64)


def make_log() -> TrialLog:
    """Every role on its own clock (one shares some wrench times exactly, so log times tie),
    sim and aux series of width 1 and 3, several attachments, special float values."""
    rng = np.random.default_rng(77)

    def series(t: np.ndarray, width: int) -> Series:
        return Series(t, _random(rng, (len(t), width)))

    wrench_t = _clock(rng, 250.0, 2.0, 0)
    return TrialLog(
        series={
            "wrench": series(wrench_t, 6),
            "ee_pose": series(_clock(rng, 125.0, 2.0, 1_000_003), 7),
            "reference_force": series(_clock(rng, 333.0, 1.5, 2_000_000), 3),
            "cmd_vel": series(_clock(rng, 200.0, 2.0, 0), 6),
            "desired_pose": series(wrench_t[::5].copy(), 7),
        },
        sim={
            "cut_depth": series(wrench_t[::2].copy(), 1),
            "blade_velocity": series(wrench_t[1::3].copy(), 3),
        },
        aux={
            "sawing_target": series(_clock(rng, 90.0, 2.0, 5), 1),
            "joint_speed": series(wrench_t[::4].copy(), 3),
        },
        metadata={"source": "real", "object": "potato", "provenance": {"format": "rosbag2", "n": [1, 2]}},
        attachments=dict(ATTACHMENTS),
    )


def log_topics(log: TrialLog) -> dict[str, tuple[str, Series]]:
    """Topic -> (schema, series), in the writer's fixed topic order."""
    out = {topics.ROLE_TOPICS[r]: (topics.TOPIC_SCHEMAS[topics.ROLE_TOPICS[r]], log.series[r])
           for r in topics.ROLE_TOPICS if r in log.series}
    if "ee_pose" in log.series:
        out[topics.TF] = (topics.TF_MESSAGE, log.series["ee_pose"])
    for prefix, named in ((topics.SIM_PREFIX, log.sim), (topics.AUX_PREFIX, log.aux)):
        for name in sorted(named):
            out[prefix + name] = (topics.SERIES_SCHEMAS[named[name].values.shape[1]], named[name])
    return out


def assert_logs_equal(a: TrialLog, b: TrialLog) -> None:
    for kind in ("series", "sim", "aux"):
        x, y = getattr(a, kind), getattr(b, kind)
        assert x.keys() == y.keys(), kind
        for key in x:
            assert x[key].t_ns.dtype == np.int64 and np.array_equal(x[key].t_ns, y[key].t_ns), key
            assert same(x[key].values, y[key].values), key
    assert a.metadata == b.metadata
    assert a.attachments == b.attachments


@pytest.fixture(scope="module")
def trial_log() -> TrialLog:
    return make_log()


@pytest.fixture(scope="module")
def log_file(tmp_path_factory, trial_log) -> tuple[Path, str]:
    path = tmp_path_factory.mktemp("logs") / "per_topic.mcap"
    return path, write_log(path, trial_log)


def test_write_log_round_trips_exactly(log_file, trial_log):
    path, digest = log_file
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    assert_logs_equal(read_log(path), trial_log)
    assert read_metadata(path) == {"cutlab_log_format": topics.LOG_FORMAT_VERSION, **trial_log.metadata}


def test_official_readers_read_write_log_files(log_file, trial_log):
    path, _ = log_file
    expected = log_topics(trial_log)
    rank = {topic: i for i, topic in enumerate(expected)}
    got: dict[str, list] = {}
    order = []
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(len(s) for _, s in expected.values())
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        assert counts == {topic: len(s) for topic, (_, s) in expected.items()}
        # File order, not re-sorted by the reader: it must already be log-time order.
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert schema.name == expected[channel.topic][0] and schema.encoding == "ros2msg"
            assert message.log_time == message.publish_time
            order.append((message.log_time, rank[channel.topic]))
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
        attachments = [(a.name, a.media_type, a.data) for a in reader.iter_attachments()]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert order == sorted(order)  # log time, ties in the fixed topic order
    assert len({t for t, _ in order}) < len(order)  # topics share some log times: ties were ordered
    for topic, (schema_name, s) in expected.items():
        times = np.array([t for t, _ in got[topic]])
        assert np.array_equal(times, s.t_ns), topic
        decoded = [ros_values(schema_name, m) for _, m in got[topic]]
        assert same(np.array([v for _, _, v in decoded]), s.values), topic
        if schema_name != topics.FLOAT64:
            assert np.array_equal([st for st, _, _ in decoded], s.t_ns), topic
            assert {fr for _, fr, _ in decoded} == {"world"}
    assert attachments == [(name, *ATTACHMENTS[name]) for name in sorted(ATTACHMENTS)]
    assert metadata["cutlab.trial"]["cutlab_log_format"] == topics.LOG_FORMAT_VERSION
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        by_ros2 = {}
        for m in read_ros2_messages(str(path)):
            by_ros2.setdefault(m.channel.topic, []).append(ros_values(m.schema.name, m.ros_msg)[2])
    for topic, (_, s) in expected.items():
        assert same(np.array(by_ros2[topic]), s.values), topic


def test_write_log_is_deterministic(tmp_path, log_file, trial_log, record):
    assert write_log(tmp_path / "again.mcap", trial_log) == log_file[1]
    # Equal logs built in another dict order give the same bytes.
    shuffled = TrialLog(
        series=dict(reversed(trial_log.series.items())),
        sim=dict(reversed(trial_log.sim.items())),
        aux=dict(reversed(trial_log.aux.items())),
        metadata=dict(reversed(trial_log.metadata.items())),
        attachments=dict(reversed(trial_log.attachments.items())),
    )
    assert write_log(tmp_path / "shuffled.mcap", shuffled) == log_file[1]
    # A rig trial is the one-clock case of write_log.
    assert write_trial(tmp_path / "a.mcap", record, mjcf=MJCF) == write_log(
        tmp_path / "b.mcap", record_to_log(record, MJCF)
    )


def test_many_chunks(tmp_path, trial_log, monkeypatch):
    monkeypatch.setattr(mcap_write, "CHUNK_SIZE", 4096)
    path = tmp_path / "chunky.mcap"
    write_log(path, trial_log)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary().statistics.chunk_count > 20
        n = sum(1 for _ in reader.iter_messages())
    assert n == sum(len(s) for _, s in log_topics(trial_log).values())
    assert_logs_equal(read_log(path), trial_log)


def test_read_trial_needs_one_clock(log_file):
    with pytest.raises(InputError, match="/cutlab/ee_pose: 250 messages whose stamps differ from the 500"):
        read_trial(log_file[0])


def test_version_1_logs_still_read(tmp_path, log, record):
    path = tmp_path / "v1.mcap"
    with open(log[0], "rb") as f:
        meta = next(iter(make_reader(f).iter_metadata())).metadata
    rewrite(log[0], path, metadata={"cutlab.trial": {**meta, "cutlab_log_format": "1"}})
    assert read_metadata(path)["cutlab_log_format"] == "1"
    assert_records_equal(read_trial(path)[0], record)
    rewrite(log[0], path, metadata={"cutlab.trial": {**meta, "cutlab_log_format": "9"}})
    with pytest.raises(InputError, match="unsupported cutlab log format '9'"):
        read_log(path)


def write_small_log(path: Path, metadata: dict, bad: tuple[str, str, bytes] | None = None) -> None:
    """A one-message-per-topic cutlab-like log by mcap's Writer; ``bad`` = (topic, schema,
    payload) replaces that topic's message (or adds the topic)."""
    messages = {
        topic: (name, cdr.encode(name, np.zeros((1, cdr.MESSAGE_TYPES[name].n_values)), np.array([5]))[0])
        for topic, name in ((topics.WRENCH, topics.WRENCH_STAMPED), (topics.EE_POSE, topics.POSE_STAMPED))
    }
    if bad is not None:
        messages[bad[0]] = bad[1:]
    with open(path, "wb") as out:
        w = Writer(out)
        w.start(profile="ros2")
        for topic, (name, payload) in messages.items():
            schema_id = w.register_schema(name, "ros2msg", msgdefs.schema_data(name))
            cid = w.register_channel(topic, "cdr", schema_id)
            w.add_message(cid, 5, bytes(payload), 5)
        for name, record in metadata.items():
            w.add_metadata(name, record)
        w.finish()


def test_read_log_rejects_malformed_files(tmp_path):
    path = tmp_path / "small.mcap"
    meta = {"cutlab.trial": {"cutlab_log_format": topics.LOG_FORMAT_VERSION}}
    write_small_log(path, meta)
    assert len(read_log(path).series["wrench"]) == 1
    # A ROS 2 recording without the cutlab.trial record.
    write_small_log(path, {"rosbag2": {"serialized_metadata": ""}})
    with pytest.raises(InputError, match=f"^{path}: expected one 'cutlab.trial' metadata record, found 0"):
        read_log(path)
    for bad, match in [
        ((topics.WRENCH, topics.WRENCH_STAMPED, b"\x00\x01\x00\x00tooshort"), "/cutlab/wrench: .*too short"),
        ((topics.EE_POSE, topics.POSE_STAMPED, bytes(84)), "/cutlab/ee_pose: .*encapsulation header 00 00"),
        ((topics.EE_POSE, topics.WRENCH_STAMPED, bytes(4)), "/cutlab/ee_pose: schema .*WrenchStamped"),
        (("/cutlab/sim/x", topics.TWIST_STAMPED, bytes(4)), "/cutlab/sim/x: schema .*TwistStamped"),
        (("/cutlab/aux/y", topics.FLOAT64, cdr.ENCAPSULATION_LE + bytes(5)), "/cutlab/aux/y: .*9 bytes"),
    ]:
        write_small_log(path, meta, bad)
        with pytest.raises(InputError, match=f"^{path}: {match}"):
            read_log(path)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda log: log.series.update(force=log.series["wrench"]), "unknown roles"),
        (lambda log: log.series.update(wrench=Series(np.arange(3), np.zeros((3, 5)))), "shape"),
        (lambda log: log.series.update(wrench=Series(np.arange(-1, 2), np.zeros((3, 6)))), ">= 0"),
        (lambda log: log.aux.update({"a b": log.sim["cut_depth"]}), "topic name token"),
        (lambda log: log.aux.update(wide=Series(np.arange(3), np.zeros((3, 2)))), "width 1 or 3"),
        (lambda log: log.attachments.update(x=("text/plain", "str")), "attachments"),
        (lambda log: log.metadata.update(peak=float("inf")), "metadata"),
    ],
)
def test_write_log_rejects_invalid_logs(tmp_path, change, match):
    log = make_log()
    change(log)
    with pytest.raises(ValueError, match=match):
        write_log(tmp_path / "x.mcap", log)
    assert os.listdir(tmp_path) == []


def test_writer_encodes_payloads_a_chunk_at_a_time(tmp_path, trial_log, monkeypatch):
    """A long log is never encoded whole: the writer asks each series for the rows of one chunk at
    a time (so peak memory is bounded), and the bytes are those of the eager layout: the same
    file whatever the chunk boundaries cut through."""
    monkeypatch.setattr(mcap_write, "CHUNK_SIZE", 4096)
    asked: list[int] = []
    real = mcap_write._records

    def spy(streams, order, a, b, done):
        asked.append(b - a)
        return real(streams, order, a, b, done)

    monkeypatch.setattr(mcap_write, "_records", spy)
    path = tmp_path / "lazy.mcap"
    write_log(path, trial_log)
    total = sum(len(s) for _, s in log_topics(trial_log).values())
    assert len(asked) > 20 and sum(asked) == total
    # 4096 bytes of records of at least 31 + 12 bytes each: never more than ~96 messages.
    assert max(asked) <= 4096 // 43 + 1
    assert_logs_equal(read_log(path), trial_log)
    # The eager reference: every payload encoded up front, one chunk (same file with CHUNK_SIZE big).
    monkeypatch.setattr(mcap_write, "CHUNK_SIZE", 1 << 30)
    one = tmp_path / "one.mcap"
    write_log(one, trial_log)
    with open(one, "rb") as f:
        assert make_reader(f).get_summary().statistics.chunk_count == 1
    assert_logs_equal(read_log(one), trial_log)


def test_reader_transform_sees_bounded_batches(tmp_path, trial_log, monkeypatch):
    """With a transform, read_mcap hands over one chunk's messages at a time (indexed files) or
    _LINEAR_BATCH messages at a time (files without indexes), and keeps no payloads."""
    monkeypatch.setattr(mcap_write, "CHUNK_SIZE", 4096)
    path = tmp_path / "chunky.mcap"
    write_log(path, trial_log)
    sizes: list[int] = []

    def count(channel, schema, log_time, payloads):
        sizes.append(len(log_time))
        return len(payloads)

    contents = mcap_read.read_mcap(path, transform=count)
    assert max(sizes) <= 4096 // 43 + 1
    for data in contents.channels.values():
        assert len(data.payloads) == 0 and sum(data.parts) == len(data.log_time)
    # An unindexed file (mcap's writer without indexes) is read linearly, in batches.
    monkeypatch.setattr(mcap_read, "_LINEAR_BATCH", 7)
    bare = tmp_path / "bare.mcap"
    with open(bare, "wb") as f:
        w = Writer(f, index_types=IndexType.NONE, use_summary_offsets=False, use_chunking=False)
        w.start("ros2", "test")
        sid = w.register_schema(topics.WRENCH_STAMPED, "ros2msg", msgdefs.schema_data(topics.WRENCH_STAMPED))
        cid = w.register_channel("/w", "cdr", sid)
        rows = cdr.encode(topics.WRENCH_STAMPED, np.ones((30, 6)), np.arange(30) + 10**9)
        for i, row in enumerate(rows):
            w.add_message(cid, 10**9 + i, row.tobytes(), 10**9 + i)
        w.finish()
    sizes.clear()
    contents = mcap_read.read_mcap(bare, transform=count)
    assert sizes == [7, 7, 7, 7, 2] and contents.channels[cid].parts == sizes


def test_batch_errors_number_messages_over_the_topic(tmp_path, trial_log, monkeypatch):
    """A bad payload deep in a long topic is named by its place in the topic, not in its batch."""
    monkeypatch.setattr(mcap_write, "CHUNK_SIZE", 4096)
    bad = TrialLog(series={"ee_pose": trial_log.series["ee_pose"], "wrench": trial_log.series["wrench"]},
                   metadata=trial_log.metadata)
    path = tmp_path / "bad.mcap"
    write_log(path, bad)
    n = len(bad.series["wrench"])
    # The check fails for the topic's last message only when it is given the topic's numbering.
    monkeypatch.setattr(cdr, "_check_encapsulation", _fail_at(n - 1))
    with pytest.raises(InputError, match=rf"/cutlab/wrench: .*message {n - 1}\b"):
        read_log(path)


def _fail_at(index: int):
    def check(rows, idx, schema_name):
        hit = np.flatnonzero(idx == index)
        if hit.size:
            raise ValueError(f"{schema_name}: message {idx[hit[0]]}: encapsulation header is bad")
    return check


def test_tf_is_written_at_about_100_hz_whatever_the_pose_rate(tmp_path):
    """/tf is a frame for viewers: every pose sample at 100 Hz, every 10th at 1 kHz."""
    from mcap.reader import make_reader

    for rate, every in ((100, 1), (1000, 10)):
        n = 2000
        t = np.arange(n, dtype=np.int64) * (10**9 // rate)
        pose = np.hstack([np.random.default_rng(0).normal(size=(n, 3)), np.tile([0, 0, 0, 1.0], (n, 1))])
        log = TrialLog(series={"ee_pose": Series(t, pose), "wrench": Series(t, np.zeros((n, 6)))})
        path = tmp_path / f"{rate}.mcap"
        write_log(path, log)
        with open(path, "rb") as f:
            times = [m.log_time for _, _, m in make_reader(f).iter_messages(topics=[topics.TF])]
        assert times == t[::every].tolist()
