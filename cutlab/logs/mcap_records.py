"""The MCAP record layout the writer and the reader share: the magic, and the message record's head
as a numpy dtype (MCAP spec; packed, little-endian)."""

from __future__ import annotations

import os

import numpy as np

MAGIC = b"\x89MCAP0\r\n"

# Message record up to its payload: opcode, record length, channel id, sequence, log time,
# publish time.
MESSAGE_HEAD = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel_id", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
MESSAGE_HEAD_SIZE = MESSAGE_HEAD.itemsize  # 31
MESSAGE_FIXED = MESSAGE_HEAD_SIZE - 9  # record body before the payload: 22 bytes

PathLike = str | os.PathLike
