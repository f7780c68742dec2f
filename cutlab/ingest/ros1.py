"""ROS 1 bags (``.bag``) as :class:`~cutlab.trial.TrialLog`, through ``rosbags``.

The paper's group, and many labs, record ROS 1. A bag is converted message by message to a
temporary rosbag2 (mcap storage, ROS 2 message definitions: the header loses ROS 1's ``seq``) by
``rosbags.convert`` — the reader and type system the ROS community maintains, which knows every
standard message and registers a bag's custom types from the definitions it carries — and the
result is read by :func:`cutlab.ingest.ros2.read_ros2`: the same roles, ``/tf``, ``--aux``, topic
maps and checks. The stored log's provenance names the bag (format ``rosbag1``, the sha256 of the
``.bag`` file, its base name), never the temporary copy, so the same bag always gives the same log.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from cutlab.atomic import sha256_file
from cutlab.errors import InputError
from cutlab.trial import TrialLog

FORMAT_ROSBAG1 = "rosbag1"


def read_ros1(path: str | os.PathLike, topic_map: dict[str, str] | None = None, *,
              object_name: str | None = None, tf_frames: tuple[str, str] | None = None,
              aux_topics: dict[str, str] | None = None, force_only: bool = False) -> TrialLog:
    """Read a ROS 1 bag as a TrialLog (arguments and result as :func:`cutlab.ingest.ros2.read_ros2`;
    ``provenance.format`` is ``"rosbag1"``).

    Raises:
        InputError: ``"{path}: <reason>"``: no such file, not a readable ROS 1 bag (truncated,
            another format, an unknown message type without a definition), or any of
            :func:`~cutlab.ingest.ros2.read_ros2`'s reasons.
    """
    from rosbags.convert import ConverterError, convert
    from rosbags.typesys import Stores, get_typestore

    from cutlab.ingest.ros2 import METADATA_ATTACHMENT, read_ros2

    name = str(path)
    source = Path(path)
    if not source.is_file():
        raise InputError(f"{name}: no such file")
    with tempfile.TemporaryDirectory(prefix="cutlab-rosbag1-") as tmp:
        out = Path(tmp) / "bag"
        try:
            # (srcs, dst, storage, version, compress, compress_mode, default_typestore, typestore,
            # exclude_topics, include_topics, exclude_msgtypes, include_msgtypes)
            convert([source], out, "mcap", 8, None, "file", None, get_typestore(Stores.LATEST),
                    [], [], [], [])
        except (ConverterError, OSError, ValueError, KeyError) as exc:
            raise InputError(f"{name}: not a readable ROS 1 bag ({_reason(exc)})") from None
        try:
            log = read_ros2(out, topic_map, object_name=object_name, tf_frames=tf_frames,
                            aux_topics=aux_topics, force_only=force_only)
        except InputError as exc:  # name the user's bag, not the temporary copy
            raise InputError(str(exc).replace(str(out), name)) from None
    prov: dict[str, Any] = dict(log.metadata["provenance"])
    prov.update(format=FORMAT_ROSBAG1, source_sha256=sha256_file(source),
                source_name=os.path.basename(os.path.abspath(source)))
    log.metadata["provenance"] = prov
    # The converted copy's metadata.yaml names the temporary folder: not the recording's.
    log.attachments.pop(METADATA_ATTACHMENT, None)
    return log


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text[:300]
