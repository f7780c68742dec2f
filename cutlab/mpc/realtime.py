"""Keeping the MPC real-time safe outside the rig: one torch thread, a warm-up, a latency watch.

Measured on the 2-core reference machine with the other core busy (issue 29): ``cutlab replay
--mpc samples=200`` with torch's default threads planned in p50 96.6 ms, p99 1545.5 ms; with one
thread, p50 7.4 ms, p99 11.8 ms. torch's intra-op pool spins its threads waiting for each other, and
a busy core turns that wait into seconds; the paper's MPC plans at 10 Hz, a 100 ms budget. So every
latency-sensitive path pins torch to one thread by default (the deployment API and ``cutlab
replay`` here; campaign trials through :mod:`cutlab.parallel`; the gym env runs no network), warms
the network and the optimizer up before the first plan (the first call of a torch graph allocates
and picks kernels), and says so when the plans' p99 latency exceeds their period.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

#: torch intra-op threads of a real-time path (0: torch's default, for comparison only).
DEFAULT_THREADS = 1
#: Plans before the latency watch judges: a p99 needs some plans behind it.
MIN_PLANS = 20


class RealtimeWarning(RuntimeWarning):
    """The MPC's plans take longer than the period they must fit in."""


def pin_torch_threads(threads: int) -> int:
    """Set torch's intra-op threads for this process (``0`` leaves torch's default); returns the
    count in force. Process-wide, as torch's setting is: a deployment owns its process."""
    import torch

    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads = {threads!r}: must be 0 (torch's default) or a positive number")
    if threads:
        torch.set_num_threads(threads)
    return torch.get_num_threads()


def wait_until(deadline_s: float, spin: bool = False) -> None:
    """Return at ``deadline_s`` (``time.perf_counter`` seconds), at once if it has passed.

    ``spin=False`` sleeps; ``spin=True`` busy-waits, keeping the core out of idle between plans. On
    the 2-core reference machine with the other core busy, a plan at K = 1000, H_b = 10 driven at
    10 Hz took p50 11.3 ms, p99 13.7-14.0 ms after sleeps and p50 7.7-8.2 ms, p99 10.1-11.0 ms after
    a spin (back to back, 6.3-6.8 / 7.5-7.9 ms): a core woken from idle plans slower (its caches and
    clock cold, on a VM its vCPU descheduled). A spin costs that core in full; sleeping until 2 ms
    before the deadline and spinning the rest kept p99 at 13.2-13.4 ms, so it is all or nothing.
    """
    if not spin:
        ahead = deadline_s - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)
        return
    while time.perf_counter() < deadline_s:
        pass


def latency_ms(latencies_s: list[float]) -> tuple[float | None, float | None]:
    """(p50, p99) of plan latencies in ms; None where there are none."""
    if not latencies_s:
        return None, None
    lat = np.asarray(latencies_s, dtype=float) * 1e3
    return float(np.percentile(lat, 50)), float(np.percentile(lat, 99))


def over_budget(latencies_s: list[float], period_s: float) -> str | None:
    """The warning when the plans' p99 latency exceeds ``period_s`` (once :data:`MIN_PLANS` are in),
    else None."""
    if len(latencies_s) < MIN_PLANS:
        return None
    p50, p99 = latency_ms(latencies_s)
    assert p50 is not None and p99 is not None
    if p99 <= 1e3 * period_s:
        return None
    return (f"MPC plan latency p99 {p99:.1f} ms (p50 {p50:.1f} ms over {len(latencies_s)} plans) exceeds "
            f"the {1e3 * period_s:.0f} ms between plans: the robot would wait for its reference force "
            "(fewer samples, one torch thread, a quieter machine)")


def warn_if_over_budget(latencies_s: list[float], period_s: float) -> str | None:
    """:func:`over_budget`, raised as a :class:`RealtimeWarning` too; returns the message."""
    message = over_budget(latencies_s, period_s)
    if message is not None:
        warnings.warn(message, RealtimeWarning, stacklevel=3)
    return message
