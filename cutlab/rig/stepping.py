"""The physics steps between two control steps as one compiled loop: the cutting model and
``mj_step``, called from numba without returning to Python.

A Python loop pays, per physics step, numba's dispatch of the cutting kernel (its twelve
arguments are type-checked on every call) and the bindings' dispatch of ``mj_step``, about as
much again as the kernel's own work (``benchmarks/bench_rig.py`` prints the split). Here numba
calls MuJoCo's C ``mj_step`` directly, on the addresses of the bindings' own ``mjModel`` and
``mjData``, from the shared library the bindings loaded; the results are bit-identical to the
Python loop (a test), which stays as the fallback where the library cannot be found.

One thing differs: a fatal MuJoCo error (``mju_error``, e.g. an exhausted arena) inside the
compiled loop cannot become a Python exception; it ends the process (a worker: the stage sees a
dead worker, which Ray retries). The rig's models do not come near the arena's limits.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Callable
from typing import Any

import mujoco
from numba import njit, types

from cutlab.rig.cutting import cutting_step


def _library() -> str | None:
    """The MuJoCo shared library shipped with the bindings (None if not found)."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in (f"libmujoco.so.{mujoco.__version__}", "libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return found[0]
    return None


def _compiled() -> Callable[..., Any] | None:
    path = _library()
    if path is None:
        return None
    try:
        import llvmlite.binding as llvm

        llvm.load_library_permanently(path)  # already loaded by the bindings: the same instance
    except (OSError, RuntimeError):
        return None
    # Pointers travel as machine integers: the same in the C calling convention.
    mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))

    # No cache=True: a function calling an ExternalFunction is recompiled in every process anyway
    # (measured: the same 0.4 s with and without), and each process appended another .nbc file to
    # __pycache__ (800 files, 51 MB after a day of test runs).
    @njit
    def physics_steps(n, model, data, cells, nodes, top, zc, params, state, qpos, qvel, com,
                      edge_dz, xfrc, dof_damping):  # pragma: no cover - compiled
        for _ in range(n):
            cutting_step(cells, nodes, top, zc, params, state, qpos, qvel, com, edge_dz, xfrc,
                         dof_damping)
            mj_step(model, data)

    return physics_steps


#: ``physics_steps(n, model_address, data_address, *cutting_arrays)``, or None (use Python).
physics_steps = _compiled()
