"""Canonical names of a cutlab trial log: topics, schema names, metadata and attachment names.

Each topic is one series of a :class:`cutlab.trial.TrialLog` on its own clock (a rig trial has
one clock for all); a message's header stamp, log time and publish time are its sample time.
"""

from __future__ import annotations

import re

#: Version of the trial log layout, stored in the metadata record under ``META_FORMAT_KEY``.
#: "1": every topic on one clock; "2": each topic on its own clock, plus ``/cutlab/aux/*``;
#: "3": plus ``/tf`` (the knife frame) and ``/cutlab/plan`` (the MPC's plans) for viewers.
LOG_FORMAT_VERSION = "3"
#: Versions this cutlab reads ("1" files are "2" files whose topics happen to share a clock; "2"
#: files are "3" files without the viewer topics).
READABLE_FORMAT_VERSIONS = ("1", "2", "3")

#: MCAP profile and encodings (ROS 2 message definitions, CDR payloads).
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"

#: Frame of every stamped message.
FRAME_ID = "world"

# Schema names, in the ``pkg/msg/Type`` form that ROS 2 tools write.
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
FLOAT64 = "std_msgs/msg/Float64"
#: Read from foreign logs only (a position without orientation).
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
#: Written for viewers (Foxglove, RViz): the knife frame over time and the MPC's chosen plans.
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
PATH = "nav_msgs/msg/Path"
#: The MPC's per-step flags: aux series of 0/1 written as std_msgs/msg/Bool (read back as 0.0/1.0).
BOOL = "std_msgs/msg/Bool"
FLAG_SERIES = ("mpc_fallback", "mpc_stall", "mpc_escape")

#: Knife edge centre pose in the world frame (position m, orientation quaternion x, y, z, w).
EE_POSE = "/cutlab/ee_pose"
#: ``F_s`` (N) and wrist torque (N m), world frame, tared.
WRENCH = "/cutlab/wrench"
#: ``F_r`` (N).
REFERENCE_FORCE = "/cutlab/reference_force"
#: Velocity command ``u`` (m/s) as ``twist.linear``; ``twist.angular`` is zero.
CMD_VEL = "/cutlab/cmd_vel"
#: ``p_d`` (m) as ``pose.position``; ``pose.orientation`` is the identity.
DESIRED_POSE = "/cutlab/desired_pose"
#: ``world -> knife_edge`` at every ``ee_pose`` sample (TFMessage), for 3D viewers; a reader takes
#: the pose from ``/cutlab/ee_pose`` and ignores it.
TF = "/tf"
#: ``world -> object`` once (TFMessage): the object's centre, for a simulated trial that knows it.
TF_STATIC = "/tf_static"
OBJECT_FRAME = "object"
#: The MPC's chosen plan at each planning step (nav_msgs/Path of the predicted edge positions).
PLAN = "/cutlab/plan"
#: Frames of the ``/tf`` transform.
WORLD_FRAME, KNIFE_FRAME = "world", "knife_edge"
#: Prefix of simulator-only ground-truth topics, ``/cutlab/sim/<name>``.
SIM_PREFIX = "/cutlab/sim/"
#: Prefix of other recorded signals that are not canonical roles, ``/cutlab/aux/<name>``.
AUX_PREFIX = "/cutlab/aux/"

#: ``custom_data`` keys of a rosbag2 that cutlab exported (cutlab.export.rosbag2); ingest takes the
#: object class from the first.
BAG_OBJECT_KEY, BAG_TRIAL_KEY, BAG_SOURCE_KEY = "cutlab.object", "cutlab.trial_id", "cutlab.source"

#: Topic of each canonical role (``cutlab.trial.ROLE_WIDTHS``), in channel order.
ROLE_TOPICS: dict[str, str] = {
    "ee_pose": EE_POSE,
    "wrench": WRENCH,
    "reference_force": REFERENCE_FORCE,
    "cmd_vel": CMD_VEL,
    "desired_pose": DESIRED_POSE,
}

#: Schema of each canonical (non-sim) topic.
TOPIC_SCHEMAS: dict[str, str] = {
    EE_POSE: POSE_STAMPED,
    WRENCH: WRENCH_STAMPED,
    REFERENCE_FORCE: VECTOR3_STAMPED,
    CMD_VEL: TWIST_STAMPED,
    DESIRED_POSE: POSE_STAMPED,
}

#: Topics every cutlab log must have.
REQUIRED_TOPICS = (EE_POSE, WRENCH)

#: Schema of a sim or aux topic by its width: 1 or 3.
SIM_SCHEMA_SCALAR = FLOAT64
SIM_SCHEMA_VECTOR3 = VECTOR3_STAMPED
SERIES_SCHEMAS: dict[int, str] = {1: SIM_SCHEMA_SCALAR, 3: SIM_SCHEMA_VECTOR3}

#: A sim or aux name is one ROS 2 topic-name token (no slashes, not starting with a digit).
SIM_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

#: Name of the metadata record and the reserved key for the format version in it.
METADATA_NAME = "cutlab.trial"
META_FORMAT_KEY = "cutlab_log_format"

#: Attachment holding the MJCF the simulated trial ran on.
MJCF_ATTACHMENT = "rig.xml"
MJCF_MEDIA_TYPE = "application/xml"


def sim_topic(name: str) -> str:
    """Topic of the sim array ``name``: ``/cutlab/sim/<name>``."""
    return SIM_PREFIX + name
