"""ROS 2 ``.msg`` definitions of the message types in a cutlab trial log.

``mcap_ros2`` (and ROS 2 tools) need each schema's full text: the type's own fields, then one
block per dependency, each block preceded by a line of 80 ``=`` and a ``MSG: pkg/Type`` header.
``builtin_interfaces/Time`` is built in and needs no block.
"""

from __future__ import annotations

from cutlab.logs import topics

_SEPARATOR = "=" * 80

_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
# ROS 2's Quaternion.msg gives defaults so that a default-constructed one is the identity.
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_POSE = "Point position\nQuaternion orientation\n"
_WRENCH = "Vector3 force\nVector3 torque\n"
_POSE_STAMPED = "std_msgs/Header header\nPose pose\n"
_TRANSFORM_STAMPED = "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
_TRANSFORM = "Vector3 translation\nQuaternion rotation\n"
_TWIST = "Vector3 linear\nVector3 angular\n"


def _msgdef(main: str, *deps: tuple[str, str]) -> str:
    """Join the main definition and its ``(pkg/Type, text)`` dependency blocks."""
    blocks = [main]
    blocks += [f"{_SEPARATOR}\nMSG: {name}\n{text}" for name, text in deps]
    return "".join(blocks)


#: Schema name (``pkg/msg/Type``) -> full ``.msg`` definition text.
MSGDEFS: dict[str, str] = {
    topics.POSE_STAMPED: _msgdef(
        "std_msgs/Header header\nPose pose\n",
        ("std_msgs/Header", _HEADER),
        ("geometry_msgs/Pose", _POSE),
        ("geometry_msgs/Point", _POINT),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
    topics.WRENCH_STAMPED: _msgdef(
        "std_msgs/Header header\nWrench wrench\n",
        ("std_msgs/Header", _HEADER),
        ("geometry_msgs/Wrench", _WRENCH),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
    topics.VECTOR3_STAMPED: _msgdef(
        "std_msgs/Header header\nVector3 vector\n",
        ("std_msgs/Header", _HEADER),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
    topics.TWIST_STAMPED: _msgdef(
        "std_msgs/Header header\nTwist twist\n",
        ("std_msgs/Header", _HEADER),
        ("geometry_msgs/Twist", _TWIST),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
    topics.FLOAT64: "float64 data\n",
    topics.BOOL: "bool data\n",
    topics.POINT_STAMPED: _msgdef(
        "std_msgs/Header header\nPoint point\n",
        ("std_msgs/Header", _HEADER),
        ("geometry_msgs/Point", _POINT),
    ),
    topics.TF_MESSAGE: _msgdef(
        "geometry_msgs/TransformStamped[] transforms\n",
        ("geometry_msgs/TransformStamped", _TRANSFORM_STAMPED),
        ("std_msgs/Header", _HEADER),
        ("geometry_msgs/Transform", _TRANSFORM),
        ("geometry_msgs/Vector3", _VECTOR3),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
    topics.PATH: _msgdef(
        "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
        ("std_msgs/Header", _HEADER),
        ("geometry_msgs/PoseStamped", _POSE_STAMPED),
        ("geometry_msgs/Pose", _POSE),
        ("geometry_msgs/Point", _POINT),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
}


def schema_data(schema_name: str) -> bytes:
    """The UTF-8 definition text to store in the MCAP schema record of ``schema_name``."""
    return MSGDEFS[schema_name].encode()
