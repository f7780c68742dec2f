"""The rig's compiled loops: the physics steps between two control steps (the cutting model and
``mj_step``, called from numba without returning to Python), and a whole trial under the
fixed-trajectory controller (sensor, law, logging buffers, task and physics in one loop).

A Python loop pays, per physics step, numba's dispatch of the cutting kernel (its twelve
arguments are type-checked on every call) and the bindings' dispatch of ``mj_step``, about as
much again as the kernel's own work (``benchmarks/bench_rig.py`` prints the split). Here numba
calls MuJoCo's C ``mj_step`` directly, on the addresses of the bindings' own ``mjModel`` and
``mjData``, from the shared library the bindings loaded; the results are bit-identical to the
Python loop (a test), which stays as the fallback where the library cannot be found. ``mj_step``
travels as an argument (its address in the library), so numba can cache the compiled loops on
disk like the cutting kernel: a process loads them in a fraction of a second instead of compiling
them for seconds.

The trial loop (:data:`fixed_trial`) runs the per-control-step functions the Python objects call
(:mod:`cutlab.rig.controllers`, :mod:`~cutlab.rig.sensor`, :mod:`~cutlab.rig.physics`,
:mod:`~cutlab.rig.task`) in the order :class:`cutlab.rig.runner.TrialSession` does, so a trial's log
is the same byte for byte (a test); it saves the Python work of each control step, most of a
logged trial's time beside the physics (``benchmarks/bench_rig.py``).

One thing differs: a fatal MuJoCo error (``mju_error``, e.g. an exhausted arena) inside the
compiled loop cannot become a Python exception; it ends the process (a worker: the stage sees a
dead worker, which Ray retries). The rig's models do not come near the arena's limits.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import hashlib
import math
import os
import sys
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from cutlab.rig.controllers import admittance, sawing_reference
from cutlab.rig.cutting import S_DAMPING, S_IN_CONTACT, _cut_depth, cutting_step
from cutlab.rig.physics import (
    applied_force_into,
    edge_position_into,
    is_healthy,
    kinematic_edge_into,
    knife_wrench,
    servo_command,
)
from cutlab.rig.sensor import sensor_sample
from cutlab.rig.task import task_update


def _library() -> str | None:
    """The MuJoCo shared library shipped with the bindings (None if not found)."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in (f"libmujoco.so.{mujoco.__version__}", "libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return found[0]
    return None


def _mj_step() -> int | None:
    """The address of MuJoCo's C ``mj_step`` in the library the bindings loaded (None: not found)."""
    path = _library()
    if path is None:
        return None
    try:
        lib = ctypes.CDLL(path)  # already loaded by the bindings: the same instance
        return ctypes.cast(lib.mj_step, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None


@intrinsic
def _call_void2(typingctx, function, a, b):  # pragma: no cover - compiled
    """Call the C function at address ``function`` with two pointer-sized integers, ``void f(a, b)``
    (``mj_step(const mjModel*, mjData*)`` with the bindings' ``_address`` values: pointers are
    machine integers in the C calling convention). The address is an argument, not a constant, so
    the loops calling it can be cached."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        word = context.get_value_type(types.intp)
        fn = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [word, word]).as_pointer())
        builder.call(fn, [args[1], args[2]])
        return context.get_dummy_value()

    return sig, codegen


def _fingerprint() -> str:
    """A digest of the sources the loops compile in. numba keys its cache on this file alone, and
    the loops inline functions of five other modules; the digest in the cached name makes an edit
    of any of them compile afresh instead of running stale code."""
    digest = hashlib.sha256()
    for name in ("cutlab.rig.controllers", "cutlab.rig.cutting", "cutlab.rig.physics", "cutlab.rig.sensor",
                 "cutlab.rig.task", __name__):
        with open(sys.modules[name].__file__ or "", "rb") as f:
            digest.update(f.read())
    return digest.hexdigest()[:12]


_FINGERPRINT = _fingerprint()


def _cached(fn: Callable[..., Any] | None = None, *, nrt: bool = True) -> Any:
    """njit with an on-disk cache named by :data:`_FINGERPRINT`; ``nrt=False`` for a loop that
    allocates nothing (no reference counting of its arguments, see cutlab.rig.cutting)."""
    if fn is None:
        return lambda f: _cached(f, nrt=nrt)
    fn.__qualname__ = f"{fn.__name__}_{_FINGERPRINT}"  # the cache file's name
    _forget_other_versions(fn.__name__)
    return njit(cache=True, _nrt=nrt)(fn)


def _forget_other_versions(name: str) -> None:
    """Remove the cache files of ``name`` compiled from other sources beside this file (numba
    never prunes its cache: each edit would leave two more files). Best effort: a cache elsewhere
    or a read-only folder is left as it is."""
    folder = os.path.join(os.path.dirname(__file__), "__pycache__")
    stem = os.path.splitext(os.path.basename(__file__))[0]
    for path in glob.glob(os.path.join(folder, f"{stem}.{name}_*.nb[ci]")):
        if f"{name}_{_FINGERPRINT}-" not in os.path.basename(path):
            with contextlib.suppress(OSError):
                os.remove(path)


#: The address of MuJoCo's ``mj_step`` for the loops below, or None (use Python: the library was
#: not found).
MJ_STEP = _mj_step()


@_cached(nrt=False)
def _physics_steps(mj_step, model, data, cells, nodes, top, zc, params, state, qpos, qvel, com, edge_dz,
                   xfrc, dof_damping, n):  # pragma: no cover - compiled
    for _ in range(n):
        cutting_step(cells, nodes, top, zc, params, state, qpos, qvel, com, edge_dz, xfrc, dof_damping)
        _call_void2(mj_step, model, data)


@_cached
def _fixed_trial(mj_step, model, data, cells, nodes, top, zc, params, state, qpos, qvel, com, edge_dz, xfrc,
                 dof_damping, sensordata, force_adr, torque_adr, rotation, rotates, ctrl, act, lag, warnings,
                 bad_qacc, object_top, k, n_max, substeps, dt, offset_force, offset_torque, bias, noise,
                 levels, start, traj, gains, limits, metrics, pos, force, torque, f_ref, u_log, p_d, depth,
                 cut_force, fk_edge):  # pragma: no cover - compiled
    edge, raw_f, raw_t = np.empty(3), np.empty(3), np.empty(3)
    f, tq, pd, vd, u, fr = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    row = 0
    while True:
        # observe
        t = k * dt
        edge_position_into(qpos, edge_dz, edge)
        knife_wrench(sensordata, force_adr, torque_adr, rotation, rotates, state[S_DAMPING], qvel, raw_f,
                     raw_t)
        sensor_sample(raw_f, raw_t, offset_force, offset_torque, bias, noise[row], levels, f, tq)
        row += 1
        # act
        sawing_reference(t, start, traj, pd, vd)
        admittance(edge, f, pd, vd, gains, u, fr)
        # apply: log, end check, then the physics under the command
        if not math.isfinite(u[0] + u[1] + u[2]):
            u[:] = 0.0
        pos[k], force[k], torque[k], f_ref[k], u_log[k], p_d[k] = edge, f, tq, fr, u, pd
        depth[k] = _cut_depth(zc, top, object_top)
        applied_force_into(xfrc, state[S_DAMPING], qvel, cut_force[k])
        kinematic_edge_into(qpos, edge_dz, fk_edge[k])
        k += 1
        healthy = is_healthy(qpos, qvel, warnings, bad_qacc)
        code = task_update(t, f, healthy, state[S_IN_CONTACT] > 0.0, edge[2], depth[k - 1], limits, metrics)
        if code != 0 or k >= n_max:
            return k, code, row
        servo_command(u, ctrl, act, qpos, lag)
        _physics_steps(mj_step, model, data, cells, nodes, top, zc, params, state, qpos, qvel, com, edge_dz,
                       xfrc, dof_damping, substeps)


#: ``physics_steps(MJ_STEP, model_address, data_address, *cutting_arrays, n)`` and
#: ``fixed_trial(MJ_STEP, ...)`` (:meth:`cutlab.rig.runner.TrialSession.run_fixed`), or None
#: where MuJoCo's library is not found.
physics_steps = _physics_steps if MJ_STEP is not None else None
fixed_trial = _fixed_trial if MJ_STEP is not None else None
