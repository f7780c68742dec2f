"""Whether the rig's compiled functions are already on disk.

numba compiles the rig's kernels and loops on their first call and caches them beside their sources;
the first trial after an install or an edit of those sources spends ~30 s compiling (31.9 s cold
against 7.0 s warm for ``cutlab rig run`` on the 2-core reference machine, issue 29). Commands
that run the rig ask :func:`rig_compiled` first, so they can say so instead of sitting silent.
"""

from __future__ import annotations

import importlib
import os

from cutlab.rig.kernels import FINGERPRINT, LOOP_SOURCES

#: About how long a cold compile takes on the 2-core reference machine (s).
COMPILE_SECONDS = 30


def rig_compiled() -> bool:
    """True when the rig's loops have their compiled code on disk.

    The loops (the functions named by the sources' :data:`~cutlab.rig.kernels.FINGERPRINT`) are
    what takes the ~30 s: they inline the small kernels, so a kernel called only from inside a
    loop never gets a cache entry of its own and cannot be what is checked (the notice then showed
    on every collect). numba still recompiles for a new signature or CPU.
    """
    indices = []
    for name in LOOP_SOURCES:
        for value in vars(importlib.import_module(name)).values():
            if getattr(value, "targetoptions", {}).get("inline") == "always":
                continue  # compiled into its callers, never on its own
            cache_file = getattr(getattr(value, "_cache", None), "_cache_file", None)
            index = getattr(cache_file, "_index_path", None)
            if index is not None:
                indices.append(str(index))
    loops = [i for i in indices if FINGERPRINT in os.path.basename(i)]
    return all(os.path.exists(i) for i in loops or indices)
