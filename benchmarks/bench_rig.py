"""Rig speed: realtime factor of full logged trials, against bare ``mj_step`` on the same model.

    python benchmarks/bench_rig.py [--object cucumber] [--trials 3]

Prints, for one core: a logged fixed-controller trial's realtime factor with the whole trial in
one compiled loop (:mod:`cutlab.rig.stepping`), with only the physics steps compiled (the Python
control loop the MPC and the gym environment use), and with neither; the bare ``mj_step`` loop's
realtime factor on the same MJCF, their ratios, and a breakdown per physics step (mj_step, the
cutting model and its dispatch, the log's write, and the per-control-step work spread over its 10
steps).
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

from cutlab.logs.trial_mcap import write_trial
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


def physics_rate(physics: RigPhysics, mode: str, calls: int = 2_000) -> float:
    """Physics steps per second with the edge embedded in the object, cutting model included, as
    each loop pays them: ``python`` (the Python loop, 10 steps per call as between two control
    steps), ``compiled`` (the compiled steps, 10 per call: their dispatch included) or ``in-loop``
    (the compiled steps, 1000 per call: what the compiled trial loop pays, no dispatch)."""
    n = physics.config.substeps
    step = physics.step_python if mode == "python" else physics.step
    if mode == "in-loop":
        n, calls = 1000, max(1, calls * n // 1000)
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
        raise SystemExit("MuJoCo's shared library was not found: the compiled loops are off here")
    compiled, trial_loop = stepping.physics_steps, stepping.fixed_trial
    # (label, compiled physics steps, compiled trial loop, how the loop pays for its physics)
    loops = (("Python loop", False, False, "python"),
             ("compiled physics, Python control", True, False, "compiled"),
             ("compiled trial loop", True, True, "in-loop"))

    def rig(embedded: bool) -> RigPhysics:
        p = RigPhysics(config, sample_instance(cls, np.random.default_rng(0), 0))
        top = config.table_height + p.instance.object_class.shape.height
        z = top - 0.5 * p.instance.object_class.shape.height if embedded else top + config.start_clearance
        p.place_edge(np.array([0.0, 0.0, z]))
        return p

    physics = rig(False)  # as a trial starts
    rtf: dict[str, list[float]] = {name: [] for name, *_ in loops}
    writes: list[float] = []
    unwritten: list[float] = []  # the compiled trial recorded in memory, its file not written
    bares: list[float] = []
    kerns: list[float] = []
    steps: dict[str, list[float]] = {mode: [] for *_, mode in loops}
    with tempfile.TemporaryDirectory() as tmp:
        run_trial(cls, FixedTrajectoryController(), 0, config, log_path=os.path.join(tmp, "w.mcap"))
        for seed in range(args.trials):
            for name, fused, whole, _ in loops:  # interleaved: the machine's speed drifts
                stepping.physics_steps = compiled if fused else None
                stepping.fixed_trial = trial_loop if whole else None
                result = run_trial(cls, FixedTrajectoryController(), seed, config,
                                   log_path=os.path.join(tmp, f"{seed}.mcap"))
                out = result.outcome
                rtf[name].append(out.sim_time_s / out.wall_time_s)
                stepping.physics_steps, stepping.fixed_trial = compiled, trial_loop
            out = run_trial(cls, FixedTrajectoryController(), seed, config).outcome
            unwritten.append(out.sim_time_s / out.wall_time_s)
            t0 = time.perf_counter()
            write_trial(os.path.join(tmp, "again.mcap"), result.record, mjcf=result.mjcf)
            writes.append((time.perf_counter() - t0) / (len(result.record) * config.substeps))
            for mode in steps:
                steps[mode].append(physics_rate(rig(True), mode))
            bares.append(bare_mj_step_rate(physics, 20_000))
            kerns.append(kernel_rate(physics, 20_000))
    bare, kern = max(bares), max(kerns)
    bare_rtf = bare / config.physics_rate
    write_us = 1e6 * min(writes)
    print(f"object {args.object}, {args.trials} full logged trials per loop, physics "
          f"{config.physics_rate:g} Hz, control {config.control_rate:g} Hz; best of {args.trials}")
    print(f"bare mj_step loop:            {bare_rtf:.0f}x realtime ({1e6 / bare:.2f} us/step)")
    for name, _, _, mode in loops:
        best = float(max(rtf[name]))
        per_step = 1e6 / (best * config.physics_rate)
        phys = 1e6 / max(steps[mode])
        print(f"trial, {name + ':':<34} {best:.0f}x realtime, ratio to bare {best / bare_rtf:.2f}; per "
              f"physics step {per_step:.2f} us = physics {phys:.2f} (mj_step {1e6 / bare:.2f} + cutting "
              f"and dispatch {phys - 1e6 / bare:.2f}) + the log's write {write_us:.2f} + control, sensor, "
              f"task and buffers {per_step - phys - write_us:.2f}")
    best = float(max(unwritten))
    print(f"compiled trial loop, recorded, no file written: {best:.0f}x realtime, ratio to bare "
          f"{best / bare_rtf:.2f} ({1e6 / (best * config.physics_rate):.2f} us per physics step)")
    print(f"cutting kernel alone, called from Python: {1e6 / kern:.2f} us")
    best = float(max(rtf["compiled trial loop"]))
    print("target: >= 100x realtime for a full logged trial:", "met" if best >= 100 else "NOT met")
    print("target: ratio of a logged trial to bare mj_step >= 0.6:",
          "met" if best / bare_rtf >= 0.6 else "NOT met")


if __name__ == "__main__":
    main()
