"""Where parallel jobs run: the embedded process pool (the default) or a Ray cluster (docs/scale.md).

Every parallel stage (collect, tuning, evaluation campaigns, calibrate) hands its jobs to
:func:`run_unordered`. A job is a top-level function and a picklable item; its result comes back to
the driver, which alone writes files (the store, the campaign folder), so what a stage resumes
from is the same whichever backend ran it. On Ray, one object shared by every job (the model
package bytes, a calibration problem) travels to the cluster once (``ray.put``), and a task lost
with its worker or node is retried (``max_retries``).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, TypeVar

from cutlab.config import ConfigError
from cutlab.errors import raise_lost_interrupt

BACKENDS = ("process", "ray")
#: Times Ray reruns a task whose worker process or node died (not one that raised).
RAY_TASK_RETRIES = 3

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Backend:
    """Where a stage's jobs run.

    Attributes:
        name: "process" (a local process pool) or "ray".
        workers: process: worker processes (0: all cores; 1: in this process). Ray, started here
            (no ``address``): the local instance's CPUs (0: all cores); ignored on a cluster,
            whose CPUs are its own.
        address: Ray only: the cluster to join ("auto": the one ``ray start`` runs on this
            machine; ``HOST:PORT``; ``ray://HOST:PORT``); None starts a local Ray instance.
    """

    name: str = "process"
    workers: int = 0
    address: str | None = None

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise ConfigError("backend", f" = {self.name!r}: not one of {', '.join(BACKENDS)}")
        if self.workers < 0:
            raise ConfigError("workers", f" = {self.workers}: must be 0 (all cores) or more")
        if self.address is not None and self.name != "ray":
            raise ConfigError("address", ": names a Ray cluster; it needs backend = 'ray'")

    def processes(self, jobs: int) -> int:
        """Worker processes of the process backend for ``jobs`` jobs (1: run in this process)."""
        return max(1, min(self.workers or os.cpu_count() or 1, jobs))


def run_unordered(fn: Callable[..., R], items: Sequence[T], backend: Backend, shared: Any = None,
                  one_thread: bool = False) -> Iterator[tuple[int, R]]:
    """``fn(item)`` (or ``fn(item, shared)`` when ``shared`` is given) for every item, yielding
    ``(index, result)`` as each finishes.

    ``one_thread``: jobs run torch on one thread (workers are the parallelism; one thread per MPC
    is also what the latency benchmark measures); in this process the count is restored after.
    An exception raised by a job is raised here (on Ray, the job's own exception, not Ray's
    wrapper); the jobs not yet started are cancelled.
    """
    if not items:
        return
    if backend.name == "ray":
        yield from _ray_unordered(fn, items, backend, shared, one_thread)
        return
    args = (shared,) if shared is not None else ()
    workers = backend.processes(len(items))
    if workers == 1:
        yield from _in_process(fn, items, args, one_thread)
        return
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                             initargs=(os.getpid(), one_thread)) as pool:
        futures = {pool.submit(fn, item, *args): i for i, item in enumerate(items)}
        try:
            yield from _as_they_finish(futures)
        except Exception:
            for f in futures:
                f.cancel()
            raise
        except BaseException:  # Ctrl-C, SIGTERM: stop the jobs now, not after them
            _stop_workers(pool)
            raise


#: Seconds the driver waits for a job before it looks at its signals again (see _as_they_finish).
SIGNAL_POLL_S = 0.2


def _as_they_finish(futures: dict[Any, int]) -> Iterator[tuple[int, Any]]:
    """``(index, result)`` of each future as it finishes (those finishing together in index order).

    Waits in slices of :data:`SIGNAL_POLL_S`, not in one blocking wait: the kernel may deliver a
    Ctrl-C or SIGTERM to any thread of the driver (the pool's manager, a progress bar's), and
    Python runs the handler in the main thread only once that thread runs again, which a blocking
    wait does not do until a job finishes (a collect's trial: seconds to minutes).
    """
    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=SIGNAL_POLL_S, return_when=FIRST_COMPLETED)
        raise_lost_interrupt()  # one that Python dropped in a finaliser or a fork hook
        for fut in sorted(done, key=futures.__getitem__):
            yield futures[fut], fut.result()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End a pool's worker processes at once (their jobs' results would be thrown away: only the
    driver writes, so nothing of theirs is half-written), so that leaving the pool does not wait for
    the running jobs to finish. The pool then fails its pending jobs as broken; they are not
    cancelled first (CPython 3.11's pool raises InvalidStateError on a cancelled one)."""
    # the executor keeps no public handle on its processes; _processes is what shutdown() joins
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(5.0)
    # A worker ended in the middle of sending its result (a collect's trial log: megabytes) leaves
    # the pool's manager thread reading a message that never completes: leaving the pool then
    # waits for that thread forever (seen: an interrupted collect hung with its workers reaped).
    # With the workers gone, this process holds the last copy of the results pipe's writing end:
    # closing it ends that read (end of file), the pool sees itself broken, and shutdown returns.
    if all(not proc.is_alive() for proc in procs):
        writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
        with contextlib.suppress(Exception):
            writer.close()


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


#: Seconds between a pool worker's checks that the process that started it is still alive.
PARENT_POLL_S = 1.0


def _worker_init(parent: int, one_thread: bool) -> None:
    """A pool worker ends when the process that started it dies (a killed ``cutlab eval`` must not
    leave workers blocked on its pipes forever): the kernel signals it where it can (Linux's
    ``PR_SET_PDEATHSIG``), and a daemon thread watches the parent everywhere."""
    import signal
    import threading
    import time

    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent:  # it died before the signal was armed
        os._exit(1)
    # Ctrl-C reaches the whole process group: the driver stops the workers, which would otherwise
    # each print a KeyboardInterrupt traceback; SIGTERM (the driver's terminate) ends a worker at
    # once, not through the driver's handler that a forked worker inherits
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="cutlab-parent-watch", daemon=True).start()
    if one_thread:
        _one_thread()


def _in_process(fn: Callable[..., R], items: Sequence[T], args: tuple[Any, ...],
                one_thread: bool) -> Iterator[tuple[int, R]]:
    from cutlab.model.threads import torch_threads  # imports torch only inside torch_threads

    with torch_threads(1) if one_thread else contextlib.nullcontext():
        for i, item in enumerate(items):
            raise_lost_interrupt()  # one that Python dropped in a finaliser between jobs
            yield i, fn(item, *args)


def _call(fn: Callable[..., Any], item: Any, one_thread: bool, *args: Any) -> Any:
    """A Ray task: the job (Ray reuses worker processes across drivers, so the thread count is
    set per task, not once per worker)."""
    if one_thread:
        _one_thread()
    return fn(item, *args)


def ray_ready(backend: Backend) -> Any:
    """The ``ray`` module, connected: joins ``backend.address``, or starts a local instance with
    ``backend.workers`` CPUs; a process already connected (``ray.init`` by the caller) stays so."""
    try:
        import ray
    except ImportError:
        raise ConfigError("backend", " = 'ray': Ray is not installed (pip install 'cutlab[ray]')") from None
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if backend.address is None:
            kwargs.update(address="local", num_cpus=backend.workers or os.cpu_count() or 1)
        else:
            kwargs.update(address=backend.address)
        try:
            ray.init(**kwargs)
        except ConnectionError as exc:
            raise ConfigError("address", f" = {backend.address}: no Ray cluster there ({exc}); start one "
                              "with 'ray start --head'") from None
    return ray


def _ray_unordered(fn: Callable[..., R], items: Sequence[T], backend: Backend, shared: Any,
                   one_thread: bool) -> Iterator[tuple[int, R]]:
    ray = ray_ready(backend)
    from ray.exceptions import RayTaskError

    task = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(_call)
    # Ray resolves top-level ObjectRef arguments on the worker: the shared object goes up once.
    args = (ray.put(shared),) if shared is not None else ()
    refs = {task.remote(fn, item, one_thread, *args): i for i, item in enumerate(items)}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                result = ray.get(done[0])
            except RayTaskError as exc:
                cause = exc.cause
                if isinstance(cause, Exception):
                    raise cause from None
                raise
            yield refs[done[0]], result
    finally:
        for ref in pending:
            ray.cancel(ref)


def run_ordered(fn: Callable[..., R], items: Sequence[T], backend: Backend, shared: Any = None,
                one_thread: bool = False) -> list[R]:
    """The results of :func:`run_unordered` in the items' order."""
    out: list[Any] = [None] * len(items)
    for i, r in run_unordered(fn, items, backend, shared, one_thread):
        out[i] = r
    return out
