"""Steps per second of the gymnasium environment against the rig's own trial loop.

    python benchmarks/bench_env.py [--seconds 20] [--object cucumber]

Runs the same trials (the fixed-trajectory controller, seeds 0..2) through ``run_trial`` and through
``cutlab.envs.CuttingEnv`` with velocity actions, and prints control steps per second of each and
their ratio to ``run_trial``'s Python control loop, the loop the env steps too (the env's overhead:
action conversion, the observation vector, the reward). ``run_trial``'s compiled loop for this
controller (:mod:`cutlab.rig.stepping`) is printed beside it: an agent's actions come from Python,
so the env cannot use it.
"""

from __future__ import annotations

import argparse
import time

from cutlab.envs import CuttingEnv
from cutlab.rig import stepping
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryController
from cutlab.rig.objects import get_object
from cutlab.rig.runner import run_trial


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="time limit of each trial (s)")
    ap.add_argument("--object", default="cucumber")
    args = ap.parse_args()
    rig = RigConfig(time_limit=args.seconds)
    seeds = (0, 1, 2)
    run_trial(get_object(args.object), FixedTrajectoryController(), 9, RigConfig(time_limit=1.0))  # warm-up

    def rig_rate() -> tuple[int, float]:
        t0, steps = time.perf_counter(), 0
        for seed in seeds:
            steps += len(run_trial(get_object(args.object), FixedTrajectoryController(), seed, rig).record)
        return steps, steps / (time.perf_counter() - t0)

    steps, compiled_rate = rig_rate()
    compiled, stepping.fixed_trial = stepping.fixed_trial, None  # the Python control loop
    _, python_rate = rig_rate()
    stepping.fixed_trial = compiled

    env = CuttingEnv(args.object, rig=rig, action="velocity", max_velocity=1.0)
    t0, env_steps = time.perf_counter(), 0
    for seed in seeds:
        _, info = env.reset(seed=seed)
        ctrl = FixedTrajectoryController()
        ctrl.reset(env.session.observe(), info["context"])
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(ctrl.act(env.session.observe()).cmd_vel)
            done = terminated or truncated
            env_steps += 1
    env_rate = env_steps / (time.perf_counter() - t0)
    print(f"{len(seeds)} trials of {args.object}, {steps} control steps")
    print(f"run_trial, compiled trial loop:  {compiled_rate:8.0f} steps/s")
    print(f"run_trial, Python control loop:  {python_rate:8.0f} steps/s")
    print(f"CuttingEnv:                      {env_rate:8.0f} steps/s ({env_rate / python_rate:.2f}x the "
          "Python control loop)")


if __name__ == "__main__":
    main()
