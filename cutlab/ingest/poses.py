"""Pose sources other than ``PoseStamped``: a tool pose as ``TransformStamped`` (common for Cartesian
controllers), ``PoseWithCovarianceStamped`` (estimators, motion capture) or ``nav_msgs/Odometry``.

Each becomes the same 7 columns as a PoseStamped (position m, then quaternion x, y, z, w) with its
header stamp and frame. These types carry variable-length strings after the header (the child frame)
or a covariance block, so they are decoded message by message with ``rosbags``' typestore rather
than by the fixed-layout bulk decoder; a pose topic runs at ~100-1000 Hz, so this is not a hot path.
"""

from __future__ import annotations

import numpy as np

from cutlab.logs.cdr import Batch

TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
#: The pose types read here (PoseStamped itself goes through the bulk decoder).
POSE_SOURCE_TYPES = (TRANSFORM_STAMPED, POSE_WITH_COVARIANCE_STAMPED, ODOMETRY)


def _position_orientation(type_name: str, msg: object) -> tuple[object, object]:
    if type_name == TRANSFORM_STAMPED:
        return msg.transform.translation, msg.transform.rotation  # type: ignore[attr-defined]
    pose = msg.pose.pose  # type: ignore[attr-defined]  # both wrap a PoseWithCovariance
    return pose.position, pose.orientation


def decode_poses(type_name: str, payloads: list[bytes] | np.ndarray) -> Batch:
    """Decode CDR payloads of one of :data:`POSE_SOURCE_TYPES` into an ``n x 7`` batch; a payload
    that does not decode gives a batch with the error (raised if the topic becomes a role)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    values = np.empty((len(payloads), 7), np.float64)
    stamps = np.empty(len(payloads), np.int64)
    frames: set[str] = set()
    for i, raw in enumerate(payloads):
        try:
            msg = store.deserialize_cdr(bytes(raw), type_name)
        except Exception as exc:  # rosbags raises several kinds on a corrupt payload
            return Batch(None, error=f"message {i}: {exc or type(exc).__name__}")
        p, q = _position_orientation(type_name, msg)
        values[i] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)  # type: ignore[attr-defined]
        stamps[i] = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)  # type: ignore[attr-defined]
        frames.add(msg.header.frame_id)  # type: ignore[attr-defined]
    return Batch(values, stamps, frozenset(frames))
