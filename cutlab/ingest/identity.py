"""A recording's identity over its decoded messages, whatever the container.

The store is content-addressed by the canonical log's bytes, and those hold the container's own
provenance (its format, the hash of its files, a bag's metadata.yaml), so one recording stored as a
sqlite3 rosbag2, as an MCAP rosbag2 and as a bare ``.mcap`` were three trials. The messages are the
same in all three: :func:`messages_sha256` hashes what cutlab reads from them, the topics each role
came from and each role's and aux series' stamps and values, so that ingest can answer "already
stored as ..." instead.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from cutlab.trial import Series, TrialLog

#: The provenance key holding the digest.
KEY = "messages_sha256"


def _update(digest: hashlib._Hash, name: str, s: Series) -> None:
    t = np.ascontiguousarray(s.t_ns, dtype="<i8")
    v = np.ascontiguousarray(s.values, dtype="<f8")
    digest.update(f"{name}\0{v.shape}\0".encode())
    digest.update(t.tobytes())
    digest.update(v.tobytes())


def messages_sha256(log: TrialLog) -> str:
    """sha256 over the role -> topic map (``provenance.topics``) and every role's and aux series'
    name, shape, stamps (int64 ns) and values (float64), in name order. Frames, the rest of the
    metadata and the container do not enter it."""
    digest = hashlib.sha256(b"cutlab messages v1\0")
    topics = log.info.provenance.get("topics") or {}
    digest.update(json.dumps(topics, sort_keys=True).encode())
    for role in sorted(log.series):
        _update(digest, role, log.series[role])
    for name in sorted(log.aux):
        _update(digest, f"aux/{name}", log.aux[name])
    return digest.hexdigest()
