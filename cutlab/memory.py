"""Giving freed memory back to the operating system.

A long recording is decoded a chunk at a time into many small arrays that are then copied into
one array per signal and freed. glibc keeps such freed blocks in its heap (its mmap threshold
rises with the sizes freed), so the process's resident size stays at the high-water mark of all the
small arrays plus the large ones, about twice the decoded data; ``malloc_trim`` hands the free
pages back. Elsewhere (macOS, musl) this is a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from typing import Any


@functools.cache
def _trim() -> Any:  # the ctypes function, or None
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


def return_free_memory() -> None:
    """Release the heap's free pages to the system (glibc ``malloc_trim(0)``), when available."""
    trim = _trim()
    if trim is not None:
        trim(0)
