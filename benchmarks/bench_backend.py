"""Per-task overhead of the backends (docs/scale.md): the process pool against Ray, same jobs.

    python benchmarks/bench_backend.py [--tasks 200] [--workers 2] [--address auto]

Each job sleeps ``--job-ms`` and returns ``--payload-kb`` of bytes (a trial log is ~1 MB), so the
overhead is (wall - tasks x job / workers) / tasks. Ray is started locally with ``--workers``
CPUs unless ``--address`` names a running cluster (then its CPUs count). Ray's start (or
connection) is timed apart: a stage pays it once per process. The figure to read is the per-task
overhead against a trial's seconds: a logged 60 s trial takes ~0.5 s on this machine.
"""

from __future__ import annotations

import argparse
import os
import time

from cutlab.parallel import Backend, ray_ready, run_unordered


def job(item: tuple[float, int]) -> bytes:
    seconds, size = item
    time.sleep(seconds)
    return os.urandom(size)


def measure(backend: Backend, tasks: int, job_s: float, payload: int, workers: int) -> dict[str, float]:
    items = [(job_s, payload)] * tasks
    t0 = time.perf_counter()
    got = sum(len(r) for _, r in run_unordered(job, items, backend))
    wall = time.perf_counter() - t0
    assert got == tasks * payload
    ideal = tasks * job_s / workers
    return {"wall_s": wall, "ideal_s": ideal, "overhead_ms": (wall - ideal) / tasks * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--job-ms", type=float, default=20.0)
    ap.add_argument("--payload-kb", type=int, default=1024)
    ap.add_argument("--address", default=None, help="a running Ray cluster (default: start one here)")
    args = ap.parse_args()
    job_s, payload = args.job_ms / 1e3, args.payload_kb * 1024

    pool = Backend("process", workers=args.workers)
    ray_backend = Backend("ray", workers=args.workers, address=args.address)
    t0 = time.perf_counter()
    ray = ray_ready(ray_backend)
    start = time.perf_counter() - t0
    cpus = int(ray.cluster_resources().get("CPU", args.workers))
    print(f"{args.tasks} tasks of {args.job_ms:g} ms returning {args.payload_kb} KiB; "
          f"{args.workers} pool processes, Ray with {cpus} CPUs")
    print(f"ray {'connect' if args.address else 'start'}: {start:.2f} s (once per process)")
    for name, backend, workers in (("process pool", pool, args.workers), ("ray", ray_backend, cpus)):
        measure(backend, min(args.tasks, 2 * workers), job_s, payload, workers)  # warm the workers
        r = measure(backend, args.tasks, job_s, payload, workers)
        print(f"{name:<13} wall {r['wall_s']:6.2f} s (ideal {r['ideal_s']:.2f} s)  "
              f"overhead {r['overhead_ms']:6.2f} ms/task")


if __name__ == "__main__":
    main()
