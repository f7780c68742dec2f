"""A dataset version as ROS 2 bags: one rosbag2 folder per trial (``cutlab export rosbag2``).

So that a new user has a real bag to start from, and ROS tools (``ros2 bag play``, RViz, Foxglove,
PlotJuggler) can replay cutlab data. Each bag holds the trial's canonical roles as the standard
messages on cutlab's topic names, and the knife as a transform:

=========================== ================================ ============================
topic                       type                             from
=========================== ================================ ============================
``/cutlab/ee_pose``         geometry_msgs/msg/PoseStamped    the knife edge's pose (m)
``/cutlab/wrench``          geometry_msgs/msg/WrenchStamped  the wrist force/torque (N, N m)
``/cutlab/reference_force`` geometry_msgs/msg/Vector3Stamped ``F_r`` (N), where logged
``/cutlab/cmd_vel``         geometry_msgs/msg/TwistStamped   the velocity command, where logged
``/cutlab/desired_pose``    geometry_msgs/msg/PoseStamped    ``p_d``, where logged
``/tf``                     tf2_msgs/msg/TFMessage           ``world -> knife_edge`` at every pose
=========================== ================================ ============================

Header stamps and log times are the trial's sample times, exactly; values are written bit for bit,
so ``cutlab ingest`` of the bags (which takes topics named as cutlab names them by name) gives the
same series back. The bag's ``custom_data`` holds ``cutlab.object``, ``cutlab.trial_id`` and
``cutlab.source``; ingest takes the object from it. Simulator ground truth, aux series and MPC plans
are cutlab's own and are not exported. Bag folders are named by trial id (never by a name read from
a file); ``export.json`` lists them. The export is built beside ``OUT`` and renamed into place; run
again on the same folder, it finds the same export there and writes nothing.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cutlab import __version__
from cutlab.config import ConfigError, digest
from cutlab.errors import InputError
from cutlab.logs import cdr, layouts, topics
from cutlab.progress import Progress, tell
from cutlab.trial import TrialLog

#: The file that lists the bags of an export.
MANIFEST = "export.json"
STORAGES = ("mcap", "sqlite3")


@dataclass(frozen=True)
class Rosbag2ExportConfig:
    """What to export: ``dataset`` (``NAME@vK`` or ``NAME``, the latest), into ``out`` (a new or
    empty folder, or one holding this same export), each bag with ``storage`` (mcap or sqlite3)."""

    dataset: str
    out: Path
    storage: str = "mcap"


@dataclass(frozen=True)
class Rosbag2Export:
    """What was written (``status`` "written") or found (``"exists"``): ``bags`` maps trial id to
    its bag folder's name under ``folder``."""

    folder: Path
    dataset: str
    bags: dict[str, str]
    messages: int
    storage: str
    status: str


def _streams(log: TrialLog) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(topic, type, t_ns, n x size payload rows) of every role, and /tf from the pose."""
    out = []
    for role, topic in topics.ROLE_TOPICS.items():
        s = log.series.get(role)
        if s is None or not len(s):
            continue
        schema = topics.TOPIC_SCHEMAS[topic]
        t = np.asarray(s.t_ns, np.int64)
        out.append((topic, schema, t, cdr.encode(schema, np.asarray(s.values, np.float64), t,
                                                 log.frames.get(role, topics.FRAME_ID))))
    pose = log.series.get("ee_pose")
    if pose is not None and len(pose):
        t = np.asarray(pose.t_ns, np.int64)
        # tf2 refuses a transform with an empty parent: a pose recorded in no named frame is
        # placed under 'world' there (its PoseStamped keeps the empty frame_id it was recorded with)
        rows = layouts.encode_tf(t, np.asarray(pose.values, np.float64),
                                 log.frames.get("ee_pose") or topics.WORLD_FRAME, topics.KNIFE_FRAME)
        out.append((topics.TF, topics.TF_MESSAGE, t, rows))
    return out


def write_bag(path: Path, log: TrialLog, trial_id: str, object_name: str, storage: str = "mcap") -> int:
    """Write ``log`` as a rosbag2 folder at ``path`` (which must not exist); returns its messages.
    Messages go in time order (ties: in the order of the table in the module docstring)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    streams = _streams(log)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        w.set_custom_data(topics.BAG_OBJECT_KEY, object_name)
        w.set_custom_data(topics.BAG_TRIAL_KEY, trial_id)
        w.set_custom_data(topics.BAG_SOURCE_KEY, str(log.info.source))
        conns = [w.add_connection(topic, schema, typestore=store) for topic, schema, _, _ in streams]
        t = np.concatenate([s[2] for s in streams]) if streams else np.empty(0, np.int64)
        k = np.concatenate([np.full(len(s[2]), i) for i, s in enumerate(streams)]) if streams else t
        row = np.concatenate([np.arange(len(s[2])) for s in streams]) if streams else t
        for j in np.lexsort((k, t)):
            w.write(conns[k[j]], int(t[j]), streams[k[j]][3][row[j]].tobytes())
    return len(t)


def _existing(out: Path, source_digest: str) -> Rosbag2Export | None:
    """This same export at ``out`` (None: nothing there); anything else there is refused."""
    if not out.exists():
        return None
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()
        return None
    try:
        doc = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        doc = None
    if not isinstance(doc, dict) or doc.get("source_digest") != source_digest:
        what = "another export" if isinstance(doc, dict) else "files cutlab did not write"
        raise InputError(f"{out}: exists and holds {what}; name a new folder (nothing there is touched)")
    return Rosbag2Export(out, doc["dataset"], dict(doc["bags"]), int(doc["messages"]), doc["storage"],
                         "exists")


def export_rosbag2(home: Any, cfg: Rosbag2ExportConfig, progress: Progress | None = None) -> Rosbag2Export:
    """Write dataset version ``cfg.dataset`` as one rosbag2 folder per trial under ``cfg.out``
    (module docstring)."""
    from cutlab.logs.trial_mcap import read_log
    from cutlab.store.datasets import resolve_version
    from cutlab.store.trials import TrialStore, require_store

    if cfg.storage not in STORAGES:
        raise ConfigError("export.storage", f" = {cfg.storage!r}: expected one of {', '.join(STORAGES)}")
    out = Path(cfg.out)
    with TrialStore(require_store(home), read_only=True) as store:
        name, version = resolve_version(store, cfg.dataset)
        ref = f"{name}@v{version}"
        ids: Sequence[str] = sorted(store.catalog.version_trials(name, version))
        objects = store.catalog.version_objects(name, version)
        source_digest = digest({"format": 1, "dataset": ref, "trials": list(ids), "storage": cfg.storage,
                                "objects": [objects[t] for t in ids]})
        found = _existing(out, source_digest)
        if found is not None:
            return found
        tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir()
        except OSError as exc:
            raise InputError(f"{out}: cannot write the export there ({exc.strerror or exc})") from None
        try:
            bags, messages = {}, 0
            for i, t in enumerate(ids):
                bags[t] = t[:12]
                messages += write_bag(tmp / bags[t], read_log(store.path_of(t)), t, objects[t], cfg.storage)
                tell(progress, "writing bags", i + 1, len(ids))
            doc = {"dataset": ref, "source_digest": source_digest, "storage": cfg.storage, "bags": bags,
                   "objects": {t: objects[t] for t in ids}, "messages": messages,
                   "cutlab_version": __version__}
            (tmp / MANIFEST).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
            os.replace(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return Rosbag2Export(out, ref, bags, messages, cfg.storage, "written")
