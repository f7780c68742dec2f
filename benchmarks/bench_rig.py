"""Rig speed: realtime factor of full logged trials, against bare ``mj_step`` on the same model.

    python benchmarks/bench_rig.py [--object cucumber] [--trials 5]

Prints, for one core: a logged fixed-controller trial's realtime factor with the whole trial in
one compiled loop (:mod:`cutlab.rig.stepping`), with only the physics steps compiled (the Python
control loop the MPC and the gym environment use), and with neither; the bare ``mj_step`` loop's
realtime factor on the same MJCF and their ratios; then where the compiled trial's time goes per
physics step: ``mj_step`` as the compiled loop calls it, the cutting model over the trial's own
states (its physics steps recorded, then replayed through the kernel), the log's write, and the
rest (control, sensor, task, logging buffers, tare and outcome), with what the Python loops add.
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
from numba import njit

from cutlab.logs.trial_mcap import write_trial
from cutlab.rig import kernels, stepping
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryController
from cutlab.rig.cutting import P_ENABLED, cutting_step
from cutlab.rig.objects import ObjectClass, get_object
from cutlab.rig.runner import TrialSession, run_trial


def bare_mj_step_rate(session: TrialSession, steps: int = 50_000) -> float:
    """Steps per second of a bare Python loop over mj_step on the rig's model."""
    m, d = session.physics.model, session.physics.data
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def compiled_mj_step_rate(session: TrialSession, steps: int = 50_000) -> float:
    """Steps per second of ``mj_step`` as the compiled loops call it (the cutting model off)."""
    params = session.physics.cut.params  # the array the compiled steps read
    enabled = params[P_ENABLED]
    params[P_ENABLED] = 0.0
    try:
        t0 = time.perf_counter()
        session.physics.step(steps)
        return steps / (time.perf_counter() - t0)
    finally:
        params[P_ENABLED] = enabled


class TrialStates:
    """The cutting model's inputs at every physics step of one trial (Python control loop, one
    compiled physics step at a time, so each step's state is seen), to replay the kernel on."""

    def __init__(self, cls: ObjectClass, seed: int, config: RigConfig):
        controller = FixedTrajectoryController()
        session = TrialSession(cls, seed, config, controller.start_offset())
        p = session.physics
        self.physics, self.zc, self.state = p, p.cut.zc.copy(), p.cut.state.copy()
        self.damping = p.model.dof_damping.copy()
        qpos, qvel, com = [], [], []
        step = p.step

        def recording_step(n: int) -> None:
            for _ in range(n):
                qpos.append(p.data.qpos.copy())
                qvel.append(p.data.qvel.copy())
                com.append(p.data.xipos[p.knife_id].copy())
                step(1)

        obs = session.observe()
        controller.reset(obs, session.context)
        p.step = recording_step  # this instance only: the trial itself runs unchanged
        done = session.apply(controller.act(obs))
        while not done:
            done = session.apply(controller.act(session.observe()))
        self.qpos, self.qvel, self.com = np.array(qpos), np.array(qvel), np.array(com)

    def kernel_seconds_per_step(self) -> float:
        """The cutting kernel's time per physics step over the recorded states (s)."""
        p, t = self.physics, self.physics.cut.tables
        zc, state, damping = self.zc.copy(), self.state.copy(), self.damping.copy()
        t0 = time.perf_counter()
        _replay(t.cells, t.nodes, t.top, zc, p.cut.params, state, self.qpos, self.qvel, self.com, p.edge_dz,
                np.zeros(6), damping)
        return (time.perf_counter() - t0) / len(self.qpos)


# Not cached: numba's cache would not notice an edit of the kernel it inlines.
@njit
def _replay(cells, nodes, top, zc, params, state, qpos, qvel, com, edge_dz, xfrc, damping):
    for s in range(qpos.shape[0]):
        cutting_step(cells, nodes, top, zc, params, state, qpos[s], qvel[s], com[s], edge_dz, xfrc, damping)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="cucumber")
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    config = RigConfig()
    cls = get_object(args.object)
    if kernels.physics_steps is None:
        raise SystemExit("MuJoCo's shared library was not found: the compiled loops are off here")
    compiled, trial_loop = kernels.physics_steps, stepping.fixed_trial
    # (label, compiled physics steps, compiled trial loop)
    loops = (("Python loop", False, False), ("compiled physics, Python control", True, False),
             ("compiled trial loop", True, True))
    reference = TrialSession(cls, 0, config, FixedTrajectoryController().start_offset())  # as a trial starts
    states = TrialStates(cls, 0, config)
    states.kernel_seconds_per_step()  # compile (or load) the replay loop first
    rtf: dict[str, list[float]] = {name: [] for name, *_ in loops}
    writes: list[float] = []
    unwritten: list[float] = []  # the compiled trial recorded in memory, its file not written
    bares: list[float] = []
    inner: list[float] = []
    kernel: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        run_trial(cls, FixedTrajectoryController(), 0, config, log_path=os.path.join(tmp, "w.mcap"))
        for seed in range(args.trials):
            for name, fused, whole in loops:  # interleaved: the machine's speed drifts
                kernels.physics_steps = compiled if fused else None
                stepping.fixed_trial = trial_loop if whole else None
                result = run_trial(cls, FixedTrajectoryController(), seed, config,
                                   log_path=os.path.join(tmp, f"{seed}.mcap"))
                out = result.outcome
                rtf[name].append(out.sim_time_s / out.wall_time_s)
                kernels.physics_steps, stepping.fixed_trial = compiled, trial_loop
            out = run_trial(cls, FixedTrajectoryController(), seed, config).outcome
            unwritten.append(out.sim_time_s / out.wall_time_s)
            t0 = time.perf_counter()
            write_trial(os.path.join(tmp, "again.mcap"), result.record, mjcf=result.mjcf)
            writes.append((time.perf_counter() - t0) / (len(result.record) * config.substeps))
            bares.append(bare_mj_step_rate(reference, 20_000))
            inner.append(compiled_mj_step_rate(reference, 20_000))
            kernel.append(states.kernel_seconds_per_step())
    bare = max(bares)
    bare_rtf = bare / config.physics_rate
    write_us, kernel_us, mj_us = 1e6 * min(writes), 1e6 * min(kernel), 1e6 / max(inner)
    print(f"object {args.object}, {args.trials} full logged trials per loop, physics "
          f"{config.physics_rate:g} Hz, control {config.control_rate:g} Hz; best of {args.trials}")
    print(f"bare mj_step loop:            {bare_rtf:.0f}x realtime ({1e6 / bare:.2f} us/step)")
    per_step = {}
    for name, *_ in loops:
        best = float(max(rtf[name]))
        per_step[name] = 1e6 / (best * config.physics_rate)
        print(f"trial, {name + ':':<34} {best:.0f}x realtime, ratio to bare {best / bare_rtf:.2f} "
              f"({per_step[name]:.2f} us per physics step)")
    best = float(max(unwritten))
    print(f"compiled trial loop, recorded, no file written: {best:.0f}x realtime, ratio to bare "
          f"{best / bare_rtf:.2f} ({1e6 / (best * config.physics_rate):.2f} us per physics step)")
    whole = per_step["compiled trial loop"]
    rest = whole - mj_us - kernel_us - write_us
    print(f"where the compiled trial's {whole:.2f} us per physics step go: mj_step from compiled code "
          f"{mj_us:.2f} + the cutting model in the trial's states {kernel_us:.2f} (its {len(states.qpos)} "
          f"steps replayed) + the log's write {write_us:.2f} + the rest (control, sensor, task, logging "
          f"buffers, tare, outcome) {rest:.2f}")
    print(f"the Python control loop adds {per_step['compiled physics, Python control'] - whole:.2f} us per "
          f"physics step; the Python physics steps (the kernel's and mj_step's Python dispatch) "
          f"{per_step['Python loop'] - per_step['compiled physics, Python control']:.2f} more")
    best = float(max(rtf["compiled trial loop"]))
    print("target: >= 100x realtime for a full logged trial:", "met" if best >= 100 else "NOT met")
    print("target: ratio of a logged trial to bare mj_step >= 0.6:",
          "met" if best / bare_rtf >= 0.6 else "NOT met")


if __name__ == "__main__":
    main()
