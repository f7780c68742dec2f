"""ROS 1 bags (issue 29 item 1): written with rosbags' own ROS 1 writer, ingested with the written
values; /tf and aux topics as for rosbag2; a folder of bags ingests each; a broken bag is rejected
by name."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.errors import InputError
from cutlab.ingest.ros1 import read_ros1

TS = get_typestore(Stores.ROS1_NOETIC)
# ROS 1's /tf message (tf2_msgs is not in rosbags' noetic store); the bag carries its definition.
TS.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
# A lab's own message: the aux path must learn it from the definition the bag carries.
GRIPPER = "lab_msgs/msg/Gripper"
TS.register(get_types_from_msg("float64 width\nfloat64 force", GRIPPER))
T0 = 1_700_000_000_000_000_000
N = 200
runner = CliRunner()


def _t(name: str):
    return TS.types[name]


def _header(i: int, frame: str):
    t = T0 + i * 10_000_000
    return _t("std_msgs/msg/Header")(seq=i, stamp=_t("builtin_interfaces/msg/Time")(sec=t // 10**9,
                                     nanosec=t % 10**9), frame_id=frame)


def _vec(x, y, z):
    return _t("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def _signals(i: int) -> tuple[np.ndarray, np.ndarray]:
    """The wrench (6) and the position (3) of sample i."""
    return (np.array([0.01 * i, 0.2 * np.sin(i / 9), 1.0 + 0.013 * i, 0.0, 0.001 * i, 0.0]),
            np.array([0.0, 0.02 * np.sin(i / 17), 0.1 - 1e-4 * i]))


#: Pose topics of ``write_bag``: kind -> (topic, message type).
POSE_TOPICS = {"pose": ("/pose", "geometry_msgs/msg/PoseStamped"), "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
               "transform": ("/tool_pose", "geometry_msgs/msg/TransformStamped"),
               "covariance": ("/pose_estimate", "geometry_msgs/msg/PoseWithCovarianceStamped"),
               "odometry": ("/odom", "nav_msgs/msg/Odometry")}


def quaternion(i: int) -> np.ndarray:
    """Sample i's orientation (x, y, z, w) for the pose kinds that carry one of their own: a turn
    about Z, so that a reader mixing up the fields is caught."""
    a = 0.003 * i
    return np.array([0.0, 0.0, np.sin(a / 2), np.cos(a / 2)])


def write_bag(path: Path, pose: str = "pose", aux: bool = False, pose_frame: str = "base") -> Path:
    """A ROS 1 bag: /wrench (WrenchStamped) and the pose as one of :data:`POSE_TOPICS` (``"tf"``:
    base -> tool on /tf; ``"none"``: no pose, a force-only log), optionally /gripper (a lab's own
    message) for an aux series. PoseStamped and /tf carry the identity orientation, the other
    kinds :func:`quaternion`."""
    W = _t("geometry_msgs/msg/WrenchStamped")
    TF, TFS = _t("tf2_msgs/msg/TFMessage"), _t("geometry_msgs/msg/TransformStamped")
    with Writer(path) as w:
        cw = w.add_connection("/wrench", W.__msgtype__, typestore=TS)
        topic, msgtype = POSE_TOPICS.get(pose, (None, None))
        cp = w.add_connection(topic, msgtype, typestore=TS) if topic else None
        ca = w.add_connection("/gripper", GRIPPER, typestore=TS) if aux else None
        for i in range(N):
            t = T0 + i * 10_000_000
            f, p = _signals(i)
            wrench = _t("geometry_msgs/msg/Wrench")(force=_vec(*f[:3]), torque=_vec(*f[3:]))
            w.write(cw, t, TS.serialize_ros1(W(header=_header(i, "ft"), wrench=wrench), W.__msgtype__))
            q = _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0)
            if pose not in ("pose", "tf"):
                q = _t("geometry_msgs/msg/Quaternion")(*quaternion(i))
            point = _t("geometry_msgs/msg/Point")(x=p[0], y=p[1], z=p[2])
            if pose == "pose":
                msg = _t(msgtype)(header=_header(i, pose_frame), pose=_t("geometry_msgs/msg/Pose")(
                    position=point, orientation=q))
            elif pose == "tf":
                tr = TFS(header=_header(i, "base"), child_frame_id="tool",
                         transform=_t("geometry_msgs/msg/Transform")(translation=_vec(*p), rotation=q))
                msg = TF(transforms=[tr])
            elif pose == "transform":
                msg = TFS(header=_header(i, pose_frame), child_frame_id="tool",
                          transform=_t("geometry_msgs/msg/Transform")(translation=_vec(*p), rotation=q))
            elif pose in ("covariance", "odometry"):
                cov = _t("geometry_msgs/msg/PoseWithCovariance")(
                    pose=_t("geometry_msgs/msg/Pose")(position=point, orientation=q),
                    covariance=np.full(36, 1e-6))
                if pose == "covariance":
                    msg = _t(msgtype)(header=_header(i, pose_frame), pose=cov)
                else:
                    twist = _t("geometry_msgs/msg/TwistWithCovariance")(
                        twist=_t("geometry_msgs/msg/Twist")(linear=_vec(1, 2, 3), angular=_vec(4, 5, 6)),
                        covariance=np.zeros(36))
                    msg = _t(msgtype)(header=_header(i, pose_frame), child_frame_id="tool", pose=cov,
                                      twist=twist)
            if cp is not None:
                w.write(cp, t, TS.serialize_ros1(msg, msgtype))
            if ca is not None:
                w.write(ca, t, TS.serialize_ros1(_t(GRIPPER)(width=0.5 * i, force=2.0), GRIPPER))
    return path


def _expected() -> tuple[np.ndarray, np.ndarray]:
    f, p = zip(*(_signals(i) for i in range(N)), strict=True)
    return np.array(f), np.array(p)


def test_a_ros1_bag_reads_with_the_written_values(tmp_path):
    log = read_ros1(write_bag(tmp_path / "run.bag"), object_name="potato")
    f, p = _expected()
    np.testing.assert_array_equal(log.series["wrench"].values, f)
    np.testing.assert_array_equal(log.series["ee_pose"].values[:, :3], p)
    np.testing.assert_array_equal(log.series["wrench"].t_ns, T0 + np.arange(N) * 10_000_000)
    prov = log.metadata["provenance"]
    assert prov["format"] == "rosbag1" and prov["source_name"] == "run.bag"
    assert prov["topics"] == {"ee_pose": "/pose", "wrench": "/wrench"} and prov["time"]["wrench"] == "header"
    assert log.metadata["object"] == "potato" and not log.attachments


def test_a_ros1_pose_on_tf_and_an_aux_topic(tmp_path):
    bag = write_bag(tmp_path / "tf.bag", pose="tf", aux=True)
    with pytest.raises(InputError, match=r"tf\.bag: .*ee_pose"):
        read_ros1(bag)
    log = read_ros1(bag, tf_frames=("base", "tool"), aux_topics={"gripper": "/gripper"})
    _, p = _expected()
    np.testing.assert_array_equal(log.series["ee_pose"].values[:, :3], p)
    width = [k for k in log.aux if k.startswith("gripper") and "width" in k]
    assert len(width) == 1, sorted(log.aux)
    np.testing.assert_array_equal(log.aux[width[0]].values[:, 0], 0.5 * np.arange(N))


@pytest.mark.parametrize("kind", ["transform", "covariance", "odometry"])
def test_a_pose_of_any_common_type_reads_with_the_written_values(tmp_path, kind):
    """TransformStamped, PoseWithCovarianceStamped and Odometry topics are tool poses too: position
    and orientation as written, the header's frame kept."""
    bag = write_bag(tmp_path / f"{kind}.bag", pose=kind, pose_frame="iiwa_link_0")
    topic = POSE_TOPICS[kind][0]
    log = read_ros1(bag, topic_map={"ee_pose": topic}, object_name="potato")
    f, p = _expected()
    np.testing.assert_array_equal(log.series["ee_pose"].values[:, :3], p)
    np.testing.assert_allclose(log.series["ee_pose"].values[:, 3:], [quaternion(i) for i in range(N)],
                               rtol=0, atol=1e-15)
    np.testing.assert_array_equal(log.series["ee_pose"].t_ns, T0 + np.arange(N) * 10_000_000)
    np.testing.assert_array_equal(log.series["wrench"].values, f)
    prov = log.metadata["provenance"]
    assert prov["topics"]["ee_pose"] == topic and prov["frame_ids"]["ee_pose"] == ["iiwa_link_0"]
    # Found without being named, except Odometry, which is more often a mobile base's.
    if kind == "odometry":
        with pytest.raises(InputError, match=r"ee_pose.*--pose-topic"):
            read_ros1(bag)
    else:
        assert read_ros1(bag).series["ee_pose"].values.tobytes() == log.series["ee_pose"].values.tobytes()


def test_pose_topic_on_the_cli_takes_a_transform_topic(tmp_path):
    bag = write_bag(tmp_path / "iiwa.bag", pose="odometry")
    res = runner.invoke(app, ["--json", "--home", str(tmp_path / "home"), "ingest", str(bag), "--object",
                              "potato", "--pose-topic", "/odom"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["added"] == 1


def test_a_folder_of_bags_ingests_each_and_names_a_broken_one(tmp_path):
    folder = tmp_path / "bags"
    folder.mkdir()
    write_bag(folder / "a.bag")
    write_bag(folder / "b.bag", pose="tf")
    (folder / "c.bag").write_bytes(b"#ROSBAG V2.0\n not really")
    home = tmp_path / "home"
    res = runner.invoke(app, ["--home", str(home), "ingest", str(folder), "--object", "potato",
                              "--tf", "base:tool"])
    # a.bag has a pose topic and /tf is absent: with --tf it needs the tree, so it is rejected by
    # name; b.bag ingests; c.bag is not a bag.
    assert res.exit_code == 2, res.output
    assert "1 added" in res.output and "2 rejected" in res.output
    assert "c.bag: not a readable ROS 1 bag" in res.output and "a.bag" in res.output
    res = runner.invoke(app, ["--home", str(home), "ingest", str(folder / "a.bag"), "--object", "potato"])
    assert res.exit_code == 0 and "1 added" in res.output, res.output
    # The same bag again, from elsewhere: already stored (the log's bytes do not depend on the path).
    other = tmp_path / "copy.bag"
    other.write_bytes((folder / "a.bag").read_bytes())
    res = runner.invoke(app, ["--home", str(home), "ingest", str(other), "--object", "potato"])
    assert res.exit_code == 0 and "1 already stored" in res.output, res.output


def test_an_empty_frame_id_is_said_to_be_empty_never_world(tmp_path):
    bag = write_bag(tmp_path / "noframe.bag", pose_frame="")
    home = tmp_path / "home"
    res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(bag), "--object", "potato"])
    assert res.exit_code == 0, res.output
    (made,) = json.loads(res.stdout)["files"]
    assert "forces are in frame 'ft', positions in no frame (an empty frame_id)" in made["warning"]
    assert "'world'" not in made["warning"]
    # and the stored log's pose headers keep it empty (unknown), read back as such
    from cutlab.logs.trial_mcap import read_log

    (stored,) = [p for p in (home / "datasets").rglob("*.mcap") if made["trial_id"] in p.name]
    assert read_log(stored).frames == {"ee_pose": "", "wrench": "ft"}


def test_a_ros1_bag_and_its_converted_rosbag2_twin_are_one_trial(tmp_path):
    """Issue 29 item 5: the same recording as a ROS 1 bag and as the rosbag2 that `rosbags-convert`
    makes of it (sqlite3 storage, the header without ROS 1's seq) is one trial, whichever comes
    in first; the second is answered "the same recording as trial ...", and nothing is added."""
    from rosbags.convert import convert

    bag = write_bag(tmp_path / "run.bag")
    twin = tmp_path / "run2"
    convert([bag], twin, "sqlite3", 8, None, "file", None, get_typestore(Stores.LATEST), [], [], [], [])
    for first, second in ((bag, twin), (twin, bag)):
        home = tmp_path / f"home-{first.name}"
        res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(first)])
        assert res.exit_code == 0, res.output
        (made,) = json.loads(res.stdout)["files"]
        assert made["status"] == "added"
        res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(second)])
        assert res.exit_code == 0, res.output
        (again,) = json.loads(res.stdout)["files"]
        assert (again["status"], again["trial_id"]) == ("duplicate", made["trial_id"])
        assert again["warning"].startswith(f"the same recording as trial {made['trial_id'][:12]}, "
                                           f"stored from {first.name}")
