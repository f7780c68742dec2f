"""The knife's pose from ``/tf``: a parent -> child frame pair, or a chain of them, composed.

Real arms often publish the tool pose only as transforms (``tf2_msgs/msg/TFMessage`` on ``/tf``,
fixed links on ``/tf_static``). Given the two frames (``--tf base:knife_edge``), the pose of the
child in the parent frame is found through the transform tree: each link is used in its own
direction or inverted, and the chain is composed at the stamps of its most frequently published
link, every other link held at its latest sample at or before that stamp (a static link at its one
value). Stamps before every link has a sample are dropped.

TFMessages are variable-length (a sequence of TransformStamped, frame names as strings), so they are
decoded message by message with ``rosbags``' typestore, not by the fixed-layout bulk decoder.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from cutlab.config import ConfigError
from cutlab.errors import InputError
from cutlab.trial import Series

TF_TYPE = "tf2_msgs/msg/TFMessage"
_MAX_PAIRS_LISTED = 12


@dataclass
class TfBatch:
    """Transforms decoded from a batch of TFMessages: one row per TransformStamped."""

    stamp_ns: np.ndarray  # n int64
    parent: list[str]
    child: list[str]
    translation: np.ndarray  # n x 3, m
    rotation: np.ndarray  # n x 4 quaternion x, y, z, w
    error: str | None = None


def decode_tf(payloads: list[bytes] | np.ndarray) -> TfBatch:
    """Decode TFMessage payloads (CDR); a payload that does not decode gives a batch with the error."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    stamps, parents, children, trans, rots = [], [], [], [], []
    for i, raw in enumerate(payloads):
        try:
            msg = store.deserialize_cdr(bytes(raw), TF_TYPE)
        except Exception as exc:  # rosbags raises several kinds on a corrupt payload
            return TfBatch(np.empty(0, np.int64), [], [], np.empty((0, 3)), np.empty((0, 4)),
                           error=f"message {i}: {exc or type(exc).__name__}")
        for t in msg.transforms:
            stamps.append(int(t.header.stamp.sec) * 1_000_000_000 + int(t.header.stamp.nanosec))
            parents.append(t.header.frame_id.lstrip("/"))
            children.append(t.child_frame_id.lstrip("/"))
            v, q = t.transform.translation, t.transform.rotation
            trans.append((v.x, v.y, v.z))
            rots.append((q.x, q.y, q.z, q.w))
    return TfBatch(np.array(stamps, np.int64), parents, children,
                   np.array(trans, np.float64).reshape(-1, 3), np.array(rots, np.float64).reshape(-1, 4))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of ``n x 4`` (x, y, z, w) quaternions."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=1)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` (n x 3) rotated by unit quaternions ``q`` (n x 4)."""
    u, w = q[:, :3], q[:, 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _normalised(q: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(q, axis=1, keepdims=True)
    return q / np.where(n > 0, n, 1.0)


@dataclass
class _Link:
    stamp_ns: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray


@dataclass
class TfTree:
    """Every parent -> child link seen, each with its samples in time order."""

    links: dict[tuple[str, str], _Link] = field(default_factory=dict)

    @classmethod
    def of(cls, batches: list[TfBatch]) -> TfTree:
        rows: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
        for b in batches:
            pairs = list(zip(b.parent, b.child, strict=True))
            for key in dict.fromkeys(pairs):
                mask = np.array([p == key for p in pairs])
                rows.setdefault(key, []).append((b.stamp_ns[mask], b.translation[mask], b.rotation[mask]))
        tree = cls()
        for key, parts in rows.items():
            t = np.concatenate([p[0] for p in parts])
            order = np.argsort(t, kind="stable")
            tree.links[key] = _Link(t[order], np.concatenate([p[1] for p in parts])[order],
                                    _normalised(np.concatenate([p[2] for p in parts])[order]))
        return tree

    def pairs(self) -> str:
        names = [f"{p} -> {c}" for p, c in sorted(self.links)]
        shown = ", ".join(names[:_MAX_PAIRS_LISTED])
        more = len(names) - _MAX_PAIRS_LISTED
        return shown + (f" and {more} more" if more > 0 else "")

    def _path(self, parent: str, child: str) -> list[tuple[tuple[str, str], bool]]:
        """Links from ``parent`` to ``child``: ``((p, c), inverted)`` each, by breadth-first search."""
        nbrs: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
        for p, c in self.links:
            nbrs.setdefault(p, []).append((c, (p, c), False))
            nbrs.setdefault(c, []).append((p, (p, c), True))
        prev: dict[str, tuple[str, tuple[str, str], bool] | None] = {parent: None}
        queue = deque([parent])
        while queue:
            here = queue.popleft()
            if here == child:
                break
            for there, key, inv in nbrs.get(here, []):
                if there not in prev:
                    prev[there] = (here, key, inv)
                    queue.append(there)
        if child not in prev or parent == child:
            raise InputError(f"no chain of /tf transforms from '{parent}' to '{child}' "
                             f"(links: {self.pairs() or 'none'})")
        path, at = [], child
        while prev[at] is not None:
            here, key, inv = prev[at]
            path.append((key, inv))
            at = here
        return path[::-1]

    def pose(self, parent: str, child: str) -> Series:
        """``child``'s pose in ``parent``'s frame: ``N x 7`` (position m, quaternion x, y, z, w)."""
        path = self._path(parent, child)
        clock = max((self.links[k] for k, _ in path), key=lambda link: len(link.stamp_ns))
        t = clock.stamp_ns
        starts = max(int(self.links[k].stamp_ns[0]) for k, _ in path)
        t = t[t >= starts] if len(path) > 1 else t
        if len(np.unique(t)) != len(t):
            raise InputError(f"/tf: the link driving '{parent}' -> '{child}' repeats stamps")
        pos = np.zeros((len(t), 3))
        rot = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
        for key, inv in path:
            link = self.links[key]
            i = np.searchsorted(link.stamp_ns, t, side="right") - 1  # the latest at or before
            lt, lq = link.translation[i], link.rotation[i]
            if inv:  # the inverse link: rotation q*, translation -(q* t q)
                lq = lq * np.array([-1.0, -1.0, -1.0, 1.0])
                lt = -_rotate(lq, lt)
            pos = pos + _rotate(rot, lt)
            rot = _normalised(_qmul(rot, lq))
        return Series(t.astype(np.int64), np.hstack([pos, rot]))


def parse_frames(text: str) -> tuple[str, str]:
    """``PARENT:CHILD`` -> ``(parent, child)`` (leading slashes dropped)."""
    parent, sep, child = text.partition(":")
    parent, child = parent.strip().lstrip("/"), child.strip().lstrip("/")
    if not sep or not parent or not child or parent == child:
        raise ConfigError("ingest.tf", f" = {text!r}: expected PARENT:CHILD, two different frame names")
    return parent, child
