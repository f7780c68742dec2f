"""Bulk CDR for messages with strings and sequences whose lengths are fixed within a stream.

``tf2_msgs/msg/TFMessage`` (one transform) and ``nav_msgs/msg/Path`` (the same number of poses at
every MPC step) are variable-length types, but every message of one of cutlab's streams has the
same frame names and counts, hence the same byte layout. A :class:`Layout` is built once per
stream: the constant bytes (encapsulation header, string lengths and bytes, sequence counts,
padding) go into a template row, and each numeric field gets its byte offset; encoding is then a
copy of the template per message plus one strided column write per field, decoding one strided
read per field. Alignment follows CDR (XCDR1, little endian): a primitive of size ``n`` starts at a
multiple of ``n`` counted from the end of the 4-byte encapsulation header.
"""

from __future__ import annotations

import numpy as np

from cutlab.logs.cdr import ENCAPSULATION_LE, split_stamps

_SIZES = {"u1": 1, "i4": 4, "u4": 4, "f8": 8}


class Layout:
    """The byte layout of one stream's messages (see the module docstring)."""

    def __init__(self) -> None:
        self.template = bytearray(ENCAPSULATION_LE)
        self.fields: dict[str, tuple[int, str]] = {}

    def _align(self, n: int) -> None:
        self.template += b"\x00" * ((-(len(self.template) - len(ENCAPSULATION_LE))) % n)

    def constant_u32(self, value: int) -> Layout:
        self._align(4)
        self.template += int(value).to_bytes(4, "little")
        return self

    def string(self, text: str) -> Layout:
        data = text.encode("utf-8") + b"\x00"
        self.constant_u32(len(data))
        self.template += data
        return self

    def field(self, name: str, kind: str) -> Layout:
        self._align(_SIZES[kind])
        self.fields[name] = (len(self.template), kind)
        self.template += bytes(_SIZES[kind])
        return self

    def header(self, prefix: str, frame: str) -> Layout:
        """``std_msgs/Header``: ``<prefix>sec``, ``<prefix>nanosec``, the frame as a constant."""
        return self.field(prefix + "sec", "i4").field(prefix + "nanosec", "u4").string(frame)

    def pose(self, prefix: str) -> Layout:
        """``geometry_msgs/Pose``: ``<prefix>px .. pz`` and ``<prefix>qx .. qw``."""
        for k in ("px", "py", "pz", "qx", "qy", "qz", "qw"):
            self.field(prefix + k, "f8")
        return self

    @property
    def size(self) -> int:
        return len(self.template)

    def encode(self, n: int, values: dict[str, np.ndarray]) -> np.ndarray:
        """``n x size`` uint8 rows; ``values`` holds an ``n`` column for every field."""
        rows = np.empty((n, self.size), np.uint8)
        rows[:] = np.frombuffer(bytes(self.template), np.uint8)
        for name, (at, kind) in self.fields.items():
            column = np.ascontiguousarray(np.asarray(values[name]).astype("<" + kind).reshape(n))
            rows[:, at : at + _SIZES[kind]] = column.view(np.uint8).reshape(n, _SIZES[kind])
        return rows

    def decode(self, rows: np.ndarray, name: str) -> np.ndarray:
        """The ``n`` values of one field from ``n x size`` rows."""
        at, kind = self.fields[name]
        return np.ascontiguousarray(rows[:, at : at + _SIZES[kind]]).view("<" + kind)[:, 0]

    def matches(self, rows: np.ndarray) -> bool:
        """Whether every row has this layout's constant bytes (its frames, counts, padding)."""
        if rows.ndim != 2 or rows.shape[1] != self.size:
            return False
        constant = np.ones(self.size, bool)
        for at, kind in self.fields.values():
            constant[at : at + _SIZES[kind]] = False
        return bool(np.all(rows[:, constant] == np.frombuffer(bytes(self.template), np.uint8)[constant]))


def _stamps(prefix: str, t_ns: np.ndarray) -> dict[str, np.ndarray]:
    sec, nanosec = split_stamps(t_ns)
    return {prefix + "sec": sec, prefix + "nanosec": nanosec}


def tf_layout(parent: str, child: str) -> Layout:
    """``tf2_msgs/msg/TFMessage`` holding one ``TransformStamped`` ``parent -> child``."""
    lay = Layout().constant_u32(1).header("", parent).string(child)
    for k in ("px", "py", "pz", "qx", "qy", "qz", "qw"):  # translation, then rotation
        lay.field(k, "f8")
    return lay


def encode_tf(t_ns: np.ndarray, pose: np.ndarray, parent: str, child: str) -> np.ndarray:
    """``N`` TFMessages of the ``N x 7`` poses (position m, quaternion x, y, z, w) at ``t_ns``."""
    values = _stamps("", t_ns)
    values.update({k: pose[:, i] for i, k in enumerate(("px", "py", "pz", "qx", "qy", "qz", "qw"))})
    return tf_layout(parent, child).encode(len(t_ns), values)


def path_layout(frame: str, poses: int) -> Layout:
    """``nav_msgs/msg/Path`` of ``poses`` ``PoseStamped`` (fields ``p<i>_...``), all in ``frame``."""
    lay = Layout().header("", frame).constant_u32(poses)
    for i in range(poses):
        lay.header(f"p{i}_", frame).pose(f"p{i}_")
    return lay


def encode_path(t_ns: np.ndarray, positions: np.ndarray, frame: str, stamps_ns: np.ndarray) -> np.ndarray:
    """``S`` Paths: message ``s`` stamped ``t_ns[s]``, its ``P`` poses at ``positions[s]`` (m, ``S x P x
    3``) with the identity orientation, pose ``i`` stamped ``t_ns[s] + stamps_ns[i]``."""
    s, p = positions.shape[:2]
    values = _stamps("", t_ns)
    for i in range(p):
        values.update(_stamps(f"p{i}_", t_ns + stamps_ns[i]))
        for j, k in enumerate(("px", "py", "pz")):
            values[f"p{i}_{k}"] = positions[:, i, j]
        for k, v in (("qx", 0.0), ("qy", 0.0), ("qz", 0.0), ("qw", 1.0)):
            values[f"p{i}_{k}"] = np.full(s, v)
    return path_layout(frame, p).encode(s, values)


def decode_path(rows: np.ndarray, frame: str, poses: int) -> np.ndarray:
    """``S x P x 3`` positions of Paths written by :func:`encode_path`.

    Raises:
        ValueError: the rows do not have that layout.
    """
    lay = path_layout(frame, poses)
    if not lay.matches(rows):
        raise ValueError(f"not Paths of {poses} poses in frame {frame!r}")
    return np.stack([np.stack([lay.decode(rows, f"p{i}_{k}") for k in ("px", "py", "pz")], axis=1)
                     for i in range(poses)], axis=1)


def path_poses(row: np.ndarray) -> int:
    """The pose count of a Path payload (its sequence length, after the header)."""
    frame_len = int(np.frombuffer(bytes(row[12:16]), "<u4")[0])
    at = 16 + frame_len
    at += (-(at - 4)) % 4
    return int(np.frombuffer(bytes(row[at : at + 4]), "<u4")[0])


def bool_layout() -> Layout:
    """``std_msgs/msg/Bool``: one byte, 0 or 1."""
    return Layout().field("data", "u1")

