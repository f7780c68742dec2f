"""read_ros2: bags written on the fly by the third-party ``rosbags`` package (and bare MCAP files
written with ``mcap`` / ``mcap_ros2``) read back with the values that were written."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from cutlab.errors import InputError
from cutlab.ingest import identity
from cutlab.ingest.ros2 import read_ros2
from cutlab.ingest.validate import validate_log
from cutlab.logs import msgdefs
from cutlab.logs.trial_mcap import read_log, write_log

TS = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_712_000_000_250_000_000
LATENCY_NS = 1_234_567  # log time = header stamp + latency: tells which one was used
WRENCH_TOPIC, POSE_TOPIC = "/ft_sensor/wrench", "/tool/pose"


def _header(t_ns: int, frame_id: str):
    time = TS.types["builtin_interfaces/msg/Time"](sec=int(t_ns // 10**9), nanosec=int(t_ns % 10**9))
    return TS.types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


def _vector3(v) -> object:
    return TS.types["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def make_msg(msgtype: str, t_ns: int, v: np.ndarray, frame_id: str = "tool0") -> object:
    """A message of ``msgtype`` whose float fields are ``v`` (in cdr value order)."""
    t = TS.types
    h = _header(t_ns, frame_id)
    if msgtype == "geometry_msgs/msg/WrenchStamped":
        wrench = t["geometry_msgs/msg/Wrench"](force=_vector3(v[:3]), torque=_vector3(v[3:]))
        return t[msgtype](header=h, wrench=wrench)
    if msgtype == "geometry_msgs/msg/PoseStamped":
        p = t["geometry_msgs/msg/Point"](x=float(v[0]), y=float(v[1]), z=float(v[2]))
        q = t["geometry_msgs/msg/Quaternion"](x=float(v[3]), y=float(v[4]), z=float(v[5]), w=float(v[6]))
        return t[msgtype](header=h, pose=t["geometry_msgs/msg/Pose"](position=p, orientation=q))
    if msgtype == "geometry_msgs/msg/Vector3Stamped":
        return t[msgtype](header=h, vector=_vector3(v))
    if msgtype == "geometry_msgs/msg/PointStamped":
        p = t["geometry_msgs/msg/Point"](x=float(v[0]), y=float(v[1]), z=float(v[2]))
        return t[msgtype](header=h, point=p)
    if msgtype == "geometry_msgs/msg/TwistStamped":
        twist = t["geometry_msgs/msg/Twist"](linear=_vector3(v[:3]), angular=_vector3(v[3:]))
        return t[msgtype](header=h, twist=twist)
    if msgtype == "geometry_msgs/msg/TransformStamped":
        q = t["geometry_msgs/msg/Quaternion"](x=float(v[3]), y=float(v[4]), z=float(v[5]), w=float(v[6]))
        return t[msgtype](header=h, child_frame_id="tool_tip_of_varying_length" * (1 + int(t_ns) % 3),
                          transform=t["geometry_msgs/msg/Transform"](translation=_vector3(v), rotation=q))
    raise AssertionError(msgtype)


@dataclass
class Signal:
    """What was written on one topic."""

    topic: str
    msgtype: str
    stamps: np.ndarray
    values: np.ndarray
    frame_ids: list[str] | None = None


def signal(topic: str, msgtype: str, rate_hz: float, width: int, seconds: float = 2.0, seed: int = 0,
           t0: int = T0) -> Signal:
    n = int(seconds * rate_hz)
    rng = np.random.default_rng(seed)
    stamps = t0 + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64) + rng.integers(0, 1000, n)
    return Signal(topic, msgtype, stamps, rng.normal(size=(n, width)))


def write_bag(path: Path, signals: list[Signal], version: int = 9,
              storage: StoragePlugin = StoragePlugin.MCAP, extra_string_topic: bool = True) -> Path:
    """A rosbag2 written by ``rosbags``, messages in log-time order, plus an unsupported topic."""
    with Writer(path, version=version, storage_plugin=storage) as w:
        conns = [w.add_connection(s.topic, s.msgtype, typestore=TS) for s in signals]
        events = []
        for k, s in enumerate(signals):
            frames = s.frame_ids or ["tool0"] * len(s.stamps)
            for i, (t, v) in enumerate(zip(s.stamps, s.values, strict=True)):
                data = TS.serialize_cdr(make_msg(s.msgtype, int(t), v, frames[i]), s.msgtype)
                events.append((int(t) + LATENCY_NS, k, data))
        if extra_string_topic:
            string = TS.types["std_msgs/msg/String"]
            conn = w.add_connection("/robot/status", string.__msgtype__, typestore=TS)
            conns.append(conn)
            for i in range(10):
                data = TS.serialize_cdr(string(data=f"state {i}"), string.__msgtype__)
                events.append((T0 + i * 100_000_000, len(signals), data))
        for t, k, data in sorted(events, key=lambda e: (e[0], e[1])):
            w.write(conns[k], t, data)
    return path


def the_mcap(bag: Path) -> Path:
    (f,) = sorted(bag.glob("*.mcap"))
    return f


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def bits(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.uint64)


def assert_series(s, sig: Signal) -> None:
    assert s.t_ns.dtype == np.int64 and np.array_equal(s.t_ns, sig.stamps)
    assert np.array_equal(bits(s.values), bits(sig.values))


@pytest.fixture(scope="module")
def robot_signals() -> list[Signal]:
    return [
        signal(WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", 250.0, 6, seed=1),
        signal(POSE_TOPIC, "geometry_msgs/msg/PoseStamped", 125.0, 7, seed=2),
    ]


@pytest.fixture(scope="module", params=[8, 9])
def bag(request, tmp_path_factory, robot_signals) -> Path:
    return write_bag(tmp_path_factory.mktemp(f"v{request.param}") / "cut_run", robot_signals,
                     version=request.param)


# ------------------------------------------------------------------------------- good input


@pytest.mark.parametrize("topic_map", [None, {"wrench": WRENCH_TOPIC, "ee_pose": POSE_TOPIC},
                                       {"wrench": WRENCH_TOPIC}])
def test_rosbags_bag_reads_with_and_without_a_topic_map(bag, robot_signals, topic_map):
    log = read_ros2(bag, topic_map, object_name="potato")
    assert set(log.series) == {"wrench", "ee_pose"} and not log.sim and not log.aux
    assert_series(log.series["wrench"], robot_signals[0])
    assert_series(log.series["ee_pose"], robot_signals[1])
    assert log.series["wrench"].rate_hz == pytest.approx(250.0, rel=1e-3)
    assert log.series["ee_pose"].rate_hz == pytest.approx(125.0, rel=1e-3)
    meta_yaml = (bag / "metadata.yaml").read_bytes()
    digest = hashlib.sha256((sha(the_mcap(bag)) + hashlib.sha256(meta_yaml).hexdigest()).encode())
    assert log.metadata == {
        "source": "real",
        "object": "potato",
        "controller": {"name": "unknown", "params": {}},
        "provenance": {
            "format": "rosbag2",
            "source_sha256": digest.hexdigest(),
            "source_name": "cut_run",
            "topics": {"ee_pose": POSE_TOPIC, "wrench": WRENCH_TOPIC},
            "time": {"ee_pose": "header", "wrench": "header"},
            "frame_ids": {"ee_pose": ["tool0"], "wrench": ["tool0"]},
            # over the decoded messages: the same for the bare MCAP (test_same_recording_...)
            "messages_sha256": identity.messages_sha256(log),
        },
    }
    assert log.attachments == {"rosbag2/metadata.yaml": ("application/yaml", meta_yaml)}
    validate_log(log, str(bag))


def test_a_transform_stamped_topic_is_a_pose_in_a_bag_and_a_bare_mcap(tmp_path, robot_signals):
    """A tool pose published as TransformStamped (its child frame's length varying from message to
    message) reads with the written values, found by type, from the bag and from its bare MCAP."""
    wrench, pose = robot_signals[:2]
    tool = Signal("/iiwa/tool_pose", "geometry_msgs/msg/TransformStamped", pose.stamps, pose.values)
    bag = write_bag(tmp_path / "iiwa", [wrench, tool])
    for source in (bag, the_mcap(bag)):
        log = read_ros2(source)
        assert_series(log.series["ee_pose"], tool)
        assert log.metadata["provenance"]["topics"]["ee_pose"] == "/iiwa/tool_pose"


def test_bare_mcap_of_the_bag_reads(bag, robot_signals):
    f = the_mcap(bag)
    log = read_ros2(f)
    assert_series(log.series["wrench"], robot_signals[0])
    assert_series(log.series["ee_pose"], robot_signals[1])
    prov = log.metadata["provenance"]
    assert prov["format"] == "ros2-mcap" and prov["source_sha256"] == sha(f)
    assert prov["source_name"] == f.name and log.metadata["object"] == "unknown"
    assert log.attachments == {}


def test_same_recording_gives_the_same_canonical_bytes(tmp_path, bag):
    copy = tmp_path / "elsewhere" / bag.name
    shutil.copytree(bag, copy)
    a, b = read_ros2(bag), read_ros2(copy)
    assert write_log(tmp_path / "a.mcap", a) == write_log(tmp_path / "b.mcap", b)
    back = read_log(tmp_path / "a.mcap")
    assert back.metadata == a.metadata and back.attachments == a.attachments
    for role, s in a.series.items():
        assert np.array_equal(back.series[role].t_ns, s.t_ns)
        assert np.array_equal(bits(back.series[role].values), bits(s.values))


def test_header_stamps_of_zero_fall_back_to_log_times(tmp_path, robot_signals):
    w, p = robot_signals
    unstamped = Signal(p.topic, p.msgtype, np.zeros_like(p.stamps), p.values)
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        cw = writer.add_connection(w.topic, w.msgtype, typestore=TS)
        cp = writer.add_connection(p.topic, p.msgtype, typestore=TS)
        for t, v in zip(w.stamps, w.values, strict=True):
            writer.write(cw, int(t) + LATENCY_NS, TS.serialize_cdr(make_msg(w.msgtype, int(t), v), w.msgtype))
        for t, v in zip(p.stamps, unstamped.values, strict=True):
            writer.write(cp, int(t), TS.serialize_cdr(make_msg(p.msgtype, 0, v), p.msgtype))
    log = read_ros2(bag)
    assert log.metadata["provenance"]["time"] == {"ee_pose": "log", "wrench": "header"}
    assert np.array_equal(log.series["ee_pose"].t_ns, p.stamps)  # the log times written
    assert np.array_equal(log.series["wrench"].t_ns, w.stamps)


@pytest.mark.parametrize("msgtype", ["geometry_msgs/msg/Vector3Stamped", "geometry_msgs/msg/PointStamped"])
def test_position_only_pose_gets_identity_orientation(tmp_path, robot_signals, msgtype):
    position = signal("/robot/position", msgtype, 200.0, 3, seed=3)
    bag = write_bag(tmp_path / "bag", [robot_signals[0], position])
    log = read_ros2(bag)
    pose = log.series["ee_pose"]
    assert pose.values.shape == (len(position.stamps), 7)
    assert np.array_equal(bits(pose.values[:, :3]), bits(position.values))
    assert np.array_equal(pose.values[:, 3:], np.tile([0.0, 0.0, 0.0, 1.0], (len(pose), 1)))
    assert log.metadata["pose_orientation"] == "not recorded"
    assert log.metadata["provenance"]["topics"]["ee_pose"] == "/robot/position"
    validate_log(log, "bag")


def test_optional_roles_come_through_the_map_and_twist_by_type(tmp_path, robot_signals):
    position = signal("/robot/position", "geometry_msgs/msg/Vector3Stamped", 300.0, 3, seed=4)
    f_ref = signal("/controller/f_ref", "geometry_msgs/msg/Vector3Stamped", 300.0, 3, seed=5)
    twist = signal("/controller/cmd", "geometry_msgs/msg/TwistStamped", 100.0, 6, seed=6)
    target = signal("/controller/target", "geometry_msgs/msg/PoseStamped", 50.0, 7, seed=7)
    bag = write_bag(tmp_path / "bag", [robot_signals[0], position, f_ref, twist, target])
    # Two Vector3Stamped topics: the position is ambiguous until f_ref is mapped; the one
    # PoseStamped topic is named as the desired pose, so it is no candidate for ee_pose.
    with pytest.raises(InputError, match="cannot tell which topic is role 'ee_pose'"):
        read_ros2(bag, {"desired_pose": target.topic})
    log = read_ros2(bag, {"reference_force": f_ref.topic, "desired_pose": target.topic})
    assert log.metadata["provenance"]["topics"] == {
        "ee_pose": position.topic,
        "wrench": WRENCH_TOPIC,
        "reference_force": f_ref.topic,
        "cmd_vel": twist.topic,
        "desired_pose": target.topic,
    }
    assert_series(log.series["reference_force"], f_ref)
    assert_series(log.series["cmd_vel"], twist)
    assert_series(log.series["desired_pose"], target)
    validate_log(log, "bag")


def test_frame_ids_may_vary_in_length(tmp_path, robot_signals):
    w = robot_signals[0]
    frames = ["tool0", "ft_sensor_link", "", "w"] * (len(w.stamps) // 4)
    varied = Signal(w.topic, w.msgtype, w.stamps, w.values, frames)
    log = read_ros2(write_bag(tmp_path / "bag", [varied, robot_signals[1]]))
    assert_series(log.series["wrench"], w)
    assert log.metadata["provenance"]["frame_ids"]["wrench"] == ["", "ft_sensor_link", "tool0", "w"]


def test_split_bag_reads_its_files_in_metadata_order(tmp_path, robot_signals):
    w, p = robot_signals
    half = len(w.stamps) // 2
    later = [Signal(w.topic, w.msgtype, w.stamps[half:], w.values[half:]), p]
    bag = write_bag(tmp_path / "bag", [Signal(w.topic, w.msgtype, w.stamps[:half], w.values[:half])],
                    extra_string_topic=False)
    first = the_mcap(bag).name
    second = write_bag(tmp_path / "second", later, extra_string_topic=False)
    shutil.copy(the_mcap(second), bag / "bag_1.mcap")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = [first, "bag_1.mcap"]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    log = read_ros2(bag)
    assert_series(log.series["wrench"], w)
    assert_series(log.series["ee_pose"], p)
    joined = sha(bag / first) + sha(bag / "bag_1.mcap") + sha(bag / "metadata.yaml")
    assert log.metadata["provenance"]["source_sha256"] == hashlib.sha256(joined.encode()).hexdigest()


def _ros2_mcap(path: Path, topics_types: dict[str, str], n: int = 20, *, encoding: str = "cdr",
               payload: bytes | None = None, swap_at: int | None = None) -> Path:
    """A bare MCAP with mcap's own Writer: ``n`` messages per topic at 100 Hz (CDR via mcap_ros2
    unless ``payload`` is given)."""
    stamps = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    if swap_at is not None:  # stamps and log times, as a clock that stepped back would
        stamps[[swap_at, swap_at + 1]] = stamps[[swap_at + 1, swap_at]]
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2")
        for topic, msgtype in topics_types.items():
            sid = w.register_schema(msgtype, "ros2msg", msgdefs.MSGDEFS[msgtype].encode())
            cid = w.register_channel(topic, encoding, sid)
            k = {"WrenchStamped": 6, "PoseStamped": 7}[msgtype.rsplit("/", 1)[1]]
            values = np.random.default_rng(0).normal(size=(n, k))
            for t, v in zip(stamps.tolist(), values, strict=True):
                data = TS.serialize_cdr(make_msg(msgtype, t, v), msgtype) if payload is None else payload
                w.add_message(cid, t, data, t)
        w.finish()
    return path


def test_schema_names_without_msg_are_accepted(tmp_path):
    f = _ros2_mcap(tmp_path / "short.mcap", {"/w": "geometry_msgs/msg/WrenchStamped",
                                             "/p": "geometry_msgs/msg/PoseStamped"})
    # mcap_ros2's writer registers pkg/Type names.
    g = tmp_path / "pkg_type.mcap"
    with open(g, "wb") as stream:
        w = Ros2Writer(stream)
        for topic, name in (("/w", "geometry_msgs/WrenchStamped"), ("/p", "geometry_msgs/PoseStamped")):
            schema = w.register_msgdef(name, msgdefs.MSGDEFS[name.replace("/", "/msg/")])
            for i in range(20):
                t = T0 + i * 10_000_000
                header = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}}
                w.write_message(topic, schema, {"header": header}, log_time=t, publish_time=t)
        w.finish()
    for path in (f, g):
        log = read_ros2(path)
        assert len(log.series["wrench"]) == 20 and len(log.series["ee_pose"]) == 20
        validate_log(log, str(path))


def test_recorded_order_is_kept_so_validation_sees_stamps_go_back(tmp_path):
    f = _ros2_mcap(tmp_path / "swap.mcap", {"/w": "geometry_msgs/msg/WrenchStamped",
                                            "/p": "geometry_msgs/msg/PoseStamped"}, swap_at=7)
    log = read_ros2(f)
    for s in log.series.values():
        assert np.array_equal(np.flatnonzero(np.diff(s.t_ns) <= 0), [7])
    with pytest.raises(InputError, match=r"timestamps not monotonic in 'ee_pose' at sample 8"):
        validate_log(log, str(f))


# -------------------------------------------------------------------------------- bad input


def test_ambiguous_wrench_topics_need_a_map(tmp_path, robot_signals):
    other = signal("/ft_sensor/wrench_raw", "geometry_msgs/msg/WrenchStamped", 500.0, 6, seed=9)
    bag = write_bag(tmp_path / "bag", [*robot_signals, other])
    with pytest.raises(InputError) as info:
        read_ros2(bag)
    text = str(info.value)
    assert text.startswith(f"{bag}: cannot tell which topic is role 'wrench'")
    assert WRENCH_TOPIC in text and other.topic in text and "--wrench-topic TOPIC" in text
    log = read_ros2(bag, {"wrench": other.topic})
    assert_series(log.series["wrench"], other)


def test_missing_role(tmp_path, robot_signals):
    bag = write_bag(tmp_path / "bag", [robot_signals[1]])
    expected = f"{bag}: missing role 'wrench': no geometry_msgs/msg/WrenchStamped"
    with pytest.raises(InputError, match="^" + re.escape(expected)):
        read_ros2(bag)
    bag = write_bag(tmp_path / "nopose", [robot_signals[0]])
    with pytest.raises(InputError, match="missing role 'ee_pose'") as info:
        read_ros2(bag)
    assert "/robot/status (std_msgs/msg/String)" in str(info.value)
    assert "name it with --pose-topic TOPIC" in str(info.value)


@pytest.mark.parametrize(
    "topic_map, match",
    [
        ({"wrench": "/nope"}, "topic /nope for role 'wrench' is not in the recording"),
        ({"wrench": POSE_TOPIC}, "topic /tool/pose for role 'wrench' has type geometry_msgs/msg/PoseStamped"),
        ({"ee_pose": "/robot/status"}, "has type std_msgs/msg/String, expected"),
        ({"force": WRENCH_TOPIC}, "unknown role 'force' in the topic map"),
        ({"wrench": WRENCH_TOPIC, "ee_pose": WRENCH_TOPIC}, "gives /ft_sensor/wrench for both"),
    ],
)
def test_bad_topic_maps(bag, topic_map, match):
    with pytest.raises(InputError, match=match):
        read_ros2(bag, topic_map)


@pytest.mark.parametrize(("storage", "compression"), [
    (StoragePlugin.SQLITE3, None), (StoragePlugin.SQLITE3, CompressionMode.FILE),
    (StoragePlugin.SQLITE3, CompressionMode.MESSAGE), (StoragePlugin.MCAP, CompressionMode.FILE),
    (StoragePlugin.MCAP, CompressionMode.MESSAGE)])  # uncompressed mcap: the fast path, tested above
def test_sqlite3_and_compressed_bags_read_the_written_values(tmp_path, robot_signals, storage, compression):
    """(issue 17, defect 2) rosbag2's sqlite3 storage and zstd file or message compression, each
    written by rosbags, read through rosbags' storage reader and our decoder, values exact."""
    bag = tmp_path / "bag"
    writer = Writer(bag, version=9, storage_plugin=storage)
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer as w:
        conns = [w.add_connection(s.topic, s.msgtype, typestore=TS) for s in robot_signals]
        events = sorted((int(t) + LATENCY_NS, k, TS.serialize_cdr(make_msg(s.msgtype, int(t), v), s.msgtype))
                        for k, s in enumerate(robot_signals) for t, v in zip(s.stamps, s.values, strict=True))
        for t, k, data in events:
            w.write(conns[k], t, data)
    log = read_ros2(bag)
    assert_series(log.series["wrench"], robot_signals[0])
    assert_series(log.series["ee_pose"], robot_signals[1])
    assert log.metadata["provenance"]["format"] == "rosbag2"
    validate_log(log, "bag")
    assert read_ros2(bag).metadata == log.metadata  # the same source hash each time


def test_bad_bag_folders(tmp_path, bag):
    broken = tmp_path / "broken"
    shutil.copytree(bag, broken)
    meta = broken / "metadata.yaml"
    good = meta.read_text()
    cases = {
        "rosbag2_bagfile_information: [unclosed": "metadata.yaml is not valid YAML",
        "just: text": "metadata.yaml has no rosbag2_bagfile_information",
        good.replace(the_mcap(bag).name, "gone.mcap"): "file 'gone.mcap' listed in metadata.yaml is missing",
        good.replace(the_mcap(bag).name, "../x.mcap"): "outside the bag",
        good.replace("compression_format: ''", "compression_format: lz4"): "compression 'lz4' is not",
    }
    for text, match in cases.items():
        meta.write_text(text)
        with pytest.raises(InputError, match=match):
            read_ros2(broken)
    meta.unlink()
    with pytest.raises(InputError, match=r"without metadata\.yaml is not a rosbag2 bag"):
        read_ros2(broken)
    with pytest.raises(InputError, match="no such file or folder"):
        read_ros2(tmp_path / "missing")


def test_truncated_foreign_and_corrupt_files_raise_only_input_error(tmp_path, bag):
    data = the_mcap(bag).read_bytes()
    named = {
        "empty.mcap": (b"", "not an MCAP file"),
        "text.mcap": (b"time,force\n0,1.0\n" * 10, "not an MCAP file"),
        "half.mcap": (data[: len(data) // 2], "truncated MCAP file"),
        "no_end.mcap": (data[:-3], "truncated MCAP file"),
    }
    for name, (content, match) in named.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError, match="^" + re.escape(f"{tmp_path / name}: {match}")):
            read_ros2(tmp_path / name)
    # Flipped bytes anywhere, and cuts that keep the end magic: never another exception type.
    rng = np.random.default_rng(7)
    path = tmp_path / "mangled.mcap"
    for k in range(60):
        mangled = bytearray(data)
        if k % 3 == 0:
            cut = int(rng.integers(8, len(data) - 8))
            mangled = mangled[:cut] + mangled[-8:]
        else:
            for at in rng.integers(8, len(data) - 8, size=1 + k % 4):
                mangled[at] ^= int(rng.integers(1, 256))
        path.write_bytes(bytes(mangled))
        try:
            read_ros2(path)
        except InputError as exc:
            assert str(exc).startswith(f"{path}: ")


def test_storage_file_errors_name_the_bag_and_the_file(tmp_path, bag):
    broken = tmp_path / "bag"
    shutil.copytree(bag, broken)
    f = the_mcap(broken)
    f.write_bytes(f.read_bytes()[:100])
    with pytest.raises(InputError, match="^" + re.escape(f"{broken}: {f.name}: truncated MCAP file")):
        read_ros2(broken)


def test_non_cdr_and_undecodable_payloads(tmp_path):
    types = {"/w": "geometry_msgs/msg/WrenchStamped", "/p": "geometry_msgs/msg/PoseStamped"}
    f = _ros2_mcap(tmp_path / "json.mcap", types, encoding="json")
    with pytest.raises(InputError, match=r"topic /(w|p): message encoding 'json' is not supported"):
        read_ros2(f)
    f = _ros2_mcap(tmp_path / "garbage.mcap", types, payload=b"\x00\x01\x00\x00garbage")
    with pytest.raises(InputError, match=r"^.*garbage.mcap: topic /(w|p): undecodable geometry_msgs"):
        read_ros2(f)


def test_a_topic_of_several_types_is_never_a_role(tmp_path):
    f = tmp_path / "mixed.mcap"
    with open(f, "wb") as stream:
        w = McapWriter(stream)
        w.start(profile="ros2")
        wrench, pose = "geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/PoseStamped"
        for topic, msgtype in (("/w", wrench), ("/w", pose), ("/p", pose)):
            sid = w.register_schema(msgtype, "ros2msg", msgdefs.MSGDEFS[msgtype].encode())
            cid = w.register_channel(topic, "cdr", sid)
            k = 6 if msgtype.endswith("WrenchStamped") else 7
            for i in range(5):
                t = T0 + i * 10_000_000
                w.add_message(cid, t, TS.serialize_cdr(make_msg(msgtype, t, np.zeros(k)), msgtype), t)
        w.finish()
    with pytest.raises(InputError, match="missing role 'wrench'"):
        read_ros2(f)
    with pytest.raises(InputError, match="topic /w for role 'wrench' has channels of several types"):
        read_ros2(f, {"wrench": "/w"})


def test_a_topic_with_no_messages_is_named_as_empty(tmp_path):
    """(issue 16, defect 14) A PoseStamped topic that was advertised but never published on is
    reported as empty, not as 'no PoseStamped topic'."""
    f = tmp_path / "silent.mcap"
    with open(f, "wb") as stream:
        w = McapWriter(stream)
        w.start(profile="ros2")
        wrench, pose = "geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/PoseStamped"
        ids = {}
        for topic, msgtype in (("/w", wrench), ("/tool/pose", pose)):
            sid = w.register_schema(msgtype, "ros2msg", msgdefs.MSGDEFS[msgtype].encode())
            ids[msgtype] = w.register_channel(topic, "cdr", sid)
        for i in range(5):
            t = T0 + i * 10_000_000
            w.add_message(ids[wrench], t, TS.serialize_cdr(make_msg(wrench, t, np.zeros(6)), wrench), t)
        w.finish()
    with pytest.raises(InputError, match=r"missing role 'ee_pose': topic /tool/pose \(geometry_msgs/msg/"
                                         r"PoseStamped\) has no messages"):
        read_ros2(f)


# -- a pose published only as /tf (issue 17, defect 2) -------------------------------------------------


def _rz(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _tf_bag(path: Path, wrench: Signal, n: int = 120, storage=StoragePlugin.MCAP) -> tuple[Path, dict]:
    """WrenchStamped + /tf (base -> flange, moving and turning about Z) + /tf_static (flange ->
    knife, 0.1 m below, turned 90 degrees about X), written by rosbags; the expected values."""
    t = TS.types
    stamps = T0 + np.arange(n, dtype=np.int64) * 8_000_000  # 125 Hz
    theta = 0.3 * np.sin(np.arange(n) / 20.0)
    flange = np.column_stack([0.4 + 1e-3 * np.arange(n), 0.05 * np.cos(np.arange(n) / 10.0),
                              0.3 - 5e-4 * np.arange(n)])

    def transform(stamp: int, parent: str, child: str, xyz, quat):
        return t["geometry_msgs/msg/TransformStamped"](
            header=_header(stamp, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=_vector3(xyz),
                rotation=t["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3])))

    tf_type = "tf2_msgs/msg/TFMessage"
    knife_offset, half = np.array([0.0, 0.0, -0.1]), np.sqrt(0.5)
    with Writer(path, version=9, storage_plugin=storage) as w:
        cw = w.add_connection(wrench.topic, wrench.msgtype, typestore=TS)
        ctf = w.add_connection("/tf", tf_type, typestore=TS)
        cstatic = w.add_connection("/tf_static", tf_type, typestore=TS)
        static = t[tf_type](transforms=[transform(int(stamps[0]), "flange", "knife", knife_offset,
                                                  (half, 0.0, 0.0, half))])
        w.write(cstatic, int(stamps[0]), TS.serialize_cdr(static, tf_type))
        events = [(int(s) + LATENCY_NS, 0,
                   TS.serialize_cdr(make_msg(wrench.msgtype, int(s), v), wrench.msgtype))
                  for s, v in zip(wrench.stamps, wrench.values, strict=True)]
        for i, s in enumerate(stamps):
            q = (0.0, 0.0, np.sin(theta[i] / 2), np.cos(theta[i] / 2))
            # Another arm's link in the same message: the pair is picked out of it.
            msg = t[tf_type](transforms=[transform(int(s), "world", "base", (0.0, 0.0, 0.8), (0, 0, 0, 1)),
                                         transform(int(s), "/base", "flange", flange[i], q)])
            events.append((int(s) + LATENCY_NS, 1, TS.serialize_cdr(msg, tf_type)))
        for at, k, data in sorted(events, key=lambda e: (e[0], e[1])):
            w.write((cw, ctf)[k], at, data)
    knife = np.array([flange[i] + _rz(theta[i]) @ knife_offset for i in range(n)])
    return path, {"stamps": stamps, "flange": flange, "theta": theta, "knife": knife}


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_a_pose_only_in_tf_is_composed_through_the_chain(tmp_path, robot_signals, storage):
    bag, want = _tf_bag(tmp_path / "tf_bag", robot_signals[0], storage=storage)
    with pytest.raises(InputError, match=r"missing role 'ee_pose'.*pass --tf PARENT:CHILD"):
        read_ros2(bag)
    direct = read_ros2(bag, tf_frames=("base", "flange"))
    pose = direct.series["ee_pose"]
    assert np.array_equal(pose.t_ns, want["stamps"])
    np.testing.assert_allclose(pose.values[:, :3], want["flange"], atol=1e-12)
    turned = 2 * np.arctan2(pose.values[:, 5], pose.values[:, 6])  # about Z
    np.testing.assert_allclose(turned, want["theta"], atol=1e-12)
    chain = read_ros2(bag, tf_frames=("base", "knife"))  # through the static link
    np.testing.assert_allclose(chain.series["ee_pose"].values[:, :3], want["knife"], atol=1e-12)
    assert chain.metadata["provenance"]["topics"]["ee_pose"] == "/tf+/tf_static (base -> knife)"
    assert_series(chain.series["wrench"], robot_signals[0])
    validate_log(chain, "tf bag")
    # The inverse direction: the flange seen from the knife, back again to the identity.
    back = read_ros2(bag, tf_frames=("knife", "flange")).series["ee_pose"].values
    np.testing.assert_allclose(back[:, :3], np.tile([0.0, 0.1, 0.0], (len(back), 1)), atol=1e-12)
    with pytest.raises(InputError, match=r"no chain of /tf transforms from 'base' to 'elbow'.*-> flange"):
        read_ros2(bag, tf_frames=("base", "elbow"))


# -- any message type as aux series (issue 17, defect 2) -------------------------------------------


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_an_unknown_message_type_becomes_aux_series(tmp_path, robot_signals, storage):
    """A sensor_msgs/JointState topic (no fixed layout: names and arrays) mapped to aux 'gripper'
    gives one series per numeric field, on its header stamps, with the written values."""
    joint = TS.types["sensor_msgs/msg/JointState"]
    n = 40
    stamps = T0 + np.arange(n, dtype=np.int64) * 25_000_000  # 40 Hz
    position = np.column_stack([np.linspace(0.0, 0.02, n), np.linspace(0.0, -0.02, n)])
    effort = np.column_stack([np.sin(np.arange(n)), np.cos(np.arange(n))])
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=storage) as w:
        conns = [w.add_connection(s.topic, s.msgtype, typestore=TS) for s in robot_signals]
        cj = w.add_connection("/gripper/joint_states", joint.__msgtype__, typestore=TS)
        events = [(int(t) + LATENCY_NS, k, TS.serialize_cdr(make_msg(s.msgtype, int(t), v), s.msgtype))
                  for k, s in enumerate(robot_signals) for t, v in zip(s.stamps, s.values, strict=True)]
        for i, t in enumerate(stamps):
            msg = joint(header=_header(int(t), "gripper"), name=["left", "right"], position=position[i],
                        velocity=np.zeros(2), effort=effort[i])
            events.append((int(t) + LATENCY_NS, 2, TS.serialize_cdr(msg, joint.__msgtype__)))
        for t, k, data in sorted(events, key=lambda e: (e[0], e[1])):
            w.write((*conns, cj)[k], t, data)
    log = read_ros2(bag, aux_topics={"gripper": "/gripper/joint_states"})
    assert sorted(log.aux) == ["gripper_effort_0", "gripper_effort_1", "gripper_position_0",
                               "gripper_position_1", "gripper_velocity_0", "gripper_velocity_1"]
    for j in range(2):
        assert np.array_equal(log.aux[f"gripper_position_{j}"].values[:, 0], position[:, j])
        assert np.array_equal(log.aux[f"gripper_effort_{j}"].values[:, 0], effort[:, j])
        assert np.array_equal(log.aux[f"gripper_effort_{j}"].t_ns, stamps)
    assert log.metadata["provenance"]["aux_time"] == {"gripper": "header"}
    validate_log(log, "bag")
    back = read_log(write_log(tmp_path / "stored.mcap", log) and tmp_path / "stored.mcap")
    assert np.array_equal(back.aux["gripper_position_1"].values, log.aux["gripper_position_1"].values)
    with pytest.raises(InputError, match="topic /nope for aux 'g' is not in the recording"):
        read_ros2(bag, aux_topics={"g": "/nope"})
    with pytest.raises(InputError, match="is a geometry_msgs/msg/WrenchStamped, a role's type"):
        read_ros2(bag, aux_topics={"g": WRENCH_TOPIC})
    # Through the CLI: an [aux] table in the topic map, or --aux NAME=TOPIC.
    import json as _json

    from typer.testing import CliRunner

    from cutlab.cli import app


    tmap = tmp_path / "topics.toml"
    tmap.write_text('wrench = "/ft_sensor/wrench"\n[aux]\ngripper = "/gripper/joint_states"\n')
    for extra in (["--topic-map", str(tmap)], ["--aux", "gripper=/gripper/joint_states"]):
        home = tmp_path / f"home{len(extra[0])}"
        res = CliRunner().invoke(app, ["--home", str(home), "--json", "ingest", str(bag),
                                       "--object", "carrot", *extra])
        assert res.exit_code == 0, res.output
        trial = _json.loads(res.stdout)["files"][0]["trial_id"]
        shown = CliRunner().invoke(app, ["--home", str(home), "--json", "trials", "show", trial[:10]])
        assert "aux/gripper_position_0" in _json.loads(shown.stdout)["extra"]


def test_frames_are_kept_as_recorded(tmp_path, robot_signals):
    """(issue 17, defect 3) A bag's frames (wrench in 'ft_sensor', pose in 'base') stay in the
    canonical log's headers (and /tf's parent), values untouched; world is written only for what
    was recorded in it (or in several frames)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    w, p = robot_signals
    framed = [Signal(w.topic, w.msgtype, w.stamps, w.values, ["ft_sensor"] * len(w.stamps)),
              Signal(p.topic, p.msgtype, p.stamps, p.values, ["base"] * len(p.stamps))]
    log = read_ros2(write_bag(tmp_path / "bag", framed))
    assert log.frames == {"wrench": "ft_sensor", "ee_pose": "base"}
    out = tmp_path / "canonical.mcap"
    write_log(out, log)
    frames: dict[str, set] = {}
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages():
            frame = msg.transforms[0].header.frame_id if channel.topic == "/tf" else msg.header.frame_id
            frames.setdefault(channel.topic, set()).add(frame)
    assert frames == {"/cutlab/wrench": {"ft_sensor"}, "/cutlab/ee_pose": {"base"}, "/tf": {"base"}}
    back = read_log(out)
    assert back.frames == log.frames
    assert_series(back.series["wrench"], w)
    assert_series(back.series["ee_pose"], p)


def test_one_recording_in_three_containers_is_one_trial(tmp_path, robot_signals):
    """sqlite3 rosbag2, MCAP rosbag2 and the bare .mcap of one recording: one trial, and ingest says
    which (issue 29 item 5). A recording with one value changed is another trial."""
    from typer.testing import CliRunner

    from cutlab.cli import app

    runner = CliRunner()
    sqlite = write_bag(tmp_path / "sqlite", robot_signals, storage=StoragePlugin.SQLITE3)
    mcap_bag = write_bag(tmp_path / "mcap", robot_signals)
    bare = the_mcap(mcap_bag)
    home = tmp_path / "home"
    ids, outs = [], []
    for source in (sqlite, mcap_bag, bare):
        res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(source), "--object", "potato"])
        assert res.exit_code == 0, res.output
        (row,) = json.loads(res.stdout)["files"]
        ids.append(row["trial_id"])
        outs.append(row)
    assert len(set(ids)) == 1 and outs[0]["status"] == "added"
    for row in outs[1:]:
        assert row["status"] == "duplicate"
        assert f"the same recording as trial {ids[0][:12]}, stored from sqlite (rosbag2)" in row["warning"]
    wrench = robot_signals[0]
    changed = Signal(wrench.topic, wrench.msgtype, wrench.stamps, wrench.values.copy())
    changed.values[5, 2] += 1e-9
    other = write_bag(tmp_path / "other", [changed, *robot_signals[1:]])
    res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(other), "--object", "potato"])
    assert res.exit_code == 0 and json.loads(res.stdout)["added"] == 1, res.output
