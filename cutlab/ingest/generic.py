"""Any ROS 2 message type as aux series: every numeric field of a mapped topic, one series each.

A topic mapped to an aux name (``--aux gripper=/gripper/joint_states``, or an ``[aux]`` table in the
topic map) is decoded message by message with ``rosbags``' typestore (its ROS 2 Humble types, or the
type defined by the recording's own schema), and each numeric leaf becomes the width-1 aux series
``<name>_<field path>`` (``gripper_position_0``, ``gripper_velocity_1``, ...): nested messages by
their field names, arrays by index; strings, and the header itself, are not series. Times are the
header stamps when the message has a header and every stamp is > 0, else the log times. Every
message of the topic must have the same fields (a variable-length array that changes its length
is refused, naming the message).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from cutlab.errors import InputError

#: Series one aux topic may give: a message with more numeric fields is refused (a point cloud is
#: no signal for this model).
MAX_FIELDS = 64


@dataclass
class GenericBatch:
    """One batch of a mapped topic's messages: header stamps (0 where none) and numeric fields."""

    stamp_ns: np.ndarray
    columns: dict[str, np.ndarray]
    error: str | None = None


def _leaves(value: Any, prefix: str, out: dict[str, float]) -> None:
    """The numeric leaves of a deserialised message, by field path."""
    if isinstance(value, bool | int | float | np.integer | np.floating):
        out[prefix] = float(value)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf":
            for i, v in enumerate(value.reshape(-1)):
                out[f"{prefix}_{i}"] = float(v)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _leaves(v, f"{prefix}_{i}", out)
    elif hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            if name.startswith("__") or (not prefix and name == "header"):
                continue
            _leaves(getattr(value, name), f"{prefix}_{name}" if prefix else name, out)


def _typestore(type_name: str, schema_text: str | None) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    if type_name not in store.types and schema_text:
        # The recording's own definition: the message itself, then its dependencies (ROS 2 mcap
        # schemas separate them by '=====' lines, each headed 'MSG: pkg/Type').
        parts = re.split(r"^=+\s*$", schema_text, flags=re.MULTILINE)
        types = get_types_from_msg(parts[0], type_name)
        for part in parts[1:]:
            head, _, body = part.strip().partition("\n")
            if head.startswith("MSG: "):
                dep = head[5:].strip()
                dep = dep if "/msg/" in dep else dep.replace("/", "/msg/", 1)
                types.update(get_types_from_msg(body, dep))
        store.register(types)
    return store


def decode_generic(type_name: str, schema_text: str | None, payloads: list[bytes]) -> GenericBatch:
    """Decode CDR payloads of ``type_name`` into numeric columns (see the module docstring)."""
    try:
        store = _typestore(type_name, schema_text)
    except Exception as exc:  # rosbags' parser raises its own kinds on a definition it cannot read
        return GenericBatch(np.empty(0, np.int64), {}, error=f"cannot read the type {type_name}: {exc}")
    if type_name not in store.types:
        return GenericBatch(np.empty(0, np.int64), {}, error=f"unknown message type {type_name} (no schema)")
    stamps = np.zeros(len(payloads), np.int64)
    rows: list[dict[str, float]] = []
    for i, raw in enumerate(payloads):
        try:
            msg = store.deserialize_cdr(bytes(raw), type_name)
        except Exception as exc:  # a corrupt payload
            return GenericBatch(stamps, {}, error=f"message {i}: {exc or type(exc).__name__}")
        header = getattr(msg, "header", None)
        stamp = getattr(header, "stamp", None)
        if stamp is not None:
            stamps[i] = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        row: dict[str, float] = {}
        _leaves(msg, "", row)
        if rows and row.keys() != rows[0].keys():
            return GenericBatch(stamps, {}, error=f"message {i} has other fields than message 0 "
                                                  f"({len(row)} vs {len(rows[0])} numeric fields)")
        rows.append(row)
    if rows and len(rows[0]) > MAX_FIELDS:
        return GenericBatch(stamps, {}, error=f"{len(rows[0])} numeric fields, more than the "
                                              f"{MAX_FIELDS} one aux topic may give")
    names = list(rows[0]) if rows else []
    return GenericBatch(stamps, {n: np.array([r[n] for r in rows]) for n in names})


def aux_series_name(aux: str, field: str) -> str:
    """``<aux>_<field>`` as a topic-name token (other characters become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_]", "_", f"{aux}_{field}")


def join_generic(name: str, topic: str, batches: list[GenericBatch], log_time: np.ndarray
                 ) -> tuple[np.ndarray, dict[str, np.ndarray], str]:
    """The batches of one topic as ``(times, columns, "header" | "log")``."""
    for b in batches:
        if b.error:
            raise InputError(f"{name}: topic {topic}: {b.error}")
    if not batches or not sum(len(b.stamp_ns) for b in batches):
        raise InputError(f"{name}: topic {topic} has no messages")
    keys = list(batches[0].columns)
    for b in batches[1:]:
        if list(b.columns) != keys:
            raise InputError(f"{name}: topic {topic}: its messages do not all have the same fields")
    if not keys:
        raise InputError(f"{name}: topic {topic}: its messages have no numeric field")
    stamps = np.concatenate([b.stamp_ns for b in batches])
    use_header = bool(np.all(stamps > 0))
    return (stamps if use_header else log_time,
            {k: np.concatenate([b.columns[k] for b in batches]) for k in keys},
            "header" if use_header else "log")
