"""Rig speed: realtime factor of full logged trials, against bare ``mj_step`` on the same model.

    python benchmarks/bench_rig.py [--object cucumber] [--trials 3]

Prints, for one core: the trial loop's realtime factor with MCAP logging, with the compiled physics
loop (:mod:`cutlab.rig.stepping`) and with the Python one it replaced, the bare ``mj_step`` loop's
realtime factor on the same MJCF, their ratios, and a breakdown per physics step (mj_step, the
cutting model and its dispatch, and the per-control-step Python work spread over its 10 steps).
Each figure is the best of ``--trials`` repeats, interleaved, because a shared machine's speed
drifts by tens of percent between seconds; the ratio is the robust figure. Targets: >= 100x
realtime for a full logged trial (issue 2), a ratio >= 0.6 to bare mj_step (issue 14).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import mujoco
import numpy as np

from cutlab.rig import stepping
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryController
from cutlab.rig.cutting import cutting_step
from cutlab.rig.objects import get_object, sample_instance
from cutlab.rig.physics import RigPhysics
from cutlab.rig.runner import run_trial


def bare_mj_step_rate(physics: RigPhysics, steps: int = 50_000) -> float:
    """Steps per second of a bare Python loop over mj_step on the rig's model."""
    m, d = physics.model, physics.data
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def kernel_rate(physics: RigPhysics, steps: int = 50_000) -> float:
    """Calls per second of the cutting kernel alone, with the edge embedded in the object."""
    c = physics.cut
    t = c.tables
    qpos = physics.data.qpos.copy()
    qpos[2] = physics.config.table_height + 0.5 * physics.instance.object_class.shape.height \
        - physics.edge_dz
    qvel = np.array([0.0, 0.02, -0.002, 0.0, 0.0])
    zc = c.zc.copy()
    state = c.state.copy()
    xfrc = np.zeros(6)
    com = physics.data.xipos[physics.knife_id].copy()
    t0 = time.perf_counter()
    for _ in range(steps):
        cutting_step(t.cells, t.nodes, t.top, zc, c.params, state, qpos, qvel, com, physics.edge_dz, xfrc,
                     physics.model.dof_damping.copy())
    return steps / (time.perf_counter() - t0)


def physics_rate(physics: RigPhysics, compiled: bool, calls: int = 2_000) -> float:
    """Physics steps per second of ``RigPhysics.step`` (10 steps per call, as between two control
    steps), cutting model included, with the edge embedded in the object."""
    step = physics.step if compiled else physics.step_python
    n = physics.config.substeps
    t0 = time.perf_counter()
    for _ in range(calls):
        step(n)
    return calls * n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="cucumber")
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    config = RigConfig()
    cls = get_object(args.object)
    if stepping.physics_steps is None:
        raise SystemExit("MuJoCo's shared library was not found: the compiled loop is off here")
    compiled = stepping.physics_steps

    def rig(embedded: bool) -> RigPhysics:
        p = RigPhysics(config, sample_instance(cls, np.random.default_rng(0), 0))
        top = config.table_height + p.instance.object_class.shape.height
        z = top - 0.5 * p.instance.object_class.shape.height if embedded else top + config.start_clearance
        p.place_edge(np.array([0.0, 0.0, z]))
        return p

    physics = rig(False)  # as a trial starts
    rtf: dict[bool, list[float]] = {True: [], False: []}
    bares, kerns, steps = [], [], {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        run_trial(cls, FixedTrajectoryController(), 0, config, log_path=os.path.join(tmp, "w.mcap"))
        for seed in range(args.trials):
            for fused in (True, False):  # interleaved: the machine's speed drifts
                stepping.physics_steps = compiled if fused else None
                out = run_trial(cls, FixedTrajectoryController(), seed, config,
                                log_path=os.path.join(tmp, f"{seed}.mcap")).outcome
                rtf[fused].append(out.sim_time_s / out.wall_time_s)
                stepping.physics_steps = compiled
                steps[fused].append(physics_rate(rig(True), fused))
            bares.append(bare_mj_step_rate(physics, 20_000))
            kerns.append(kernel_rate(physics, 20_000))
    bare, kern = max(bares), max(kerns)
    bare_rtf = bare / config.physics_rate
    print(f"object {args.object}, {args.trials} full logged trials per loop, physics "
          f"{config.physics_rate:g} Hz, control {config.control_rate:g} Hz; best of {args.trials}")
    print(f"bare mj_step loop:            {bare_rtf:.0f}x realtime ({1e6 / bare:.2f} us/step)")
    for fused, name in ((False, "Python physics loop (before)"), (True, "compiled physics loop")):
        best = float(max(rtf[fused]))
        per_step = 1e6 / (best * config.physics_rate)
        phys = 1e6 / max(steps[fused])
        print(f"trial, {name + ':':<29} {best:.0f}x realtime, ratio to bare {best / bare_rtf:.2f}; per "
              f"physics step {per_step:.2f} us = physics {phys:.2f} (mj_step {1e6 / bare:.2f} + cutting "
              f"and dispatch {phys - 1e6 / bare:.2f}) + control, sensor, task and logging "
              f"{per_step - phys:.2f}")
    print(f"cutting kernel alone, called from Python: {1e6 / kern:.2f} us")
    best = float(max(rtf[True]))
    print("target: >= 100x realtime for a full logged trial:", "met" if best >= 100 else "NOT met")
    print("target: ratio to bare mj_step >= 0.6:", "met" if best / bare_rtf >= 0.6 else "NOT met")


if __name__ == "__main__":
    main()
