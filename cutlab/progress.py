"""The one progress callback every long job takes: ``progress(phase, done, total)``.

``phase`` names the step ("collect", "tuning mpc", "train ae", ...); ``done`` of ``total`` units of
it are finished. Jobs call it once at the start of a phase (``done`` may be above 0 when a resumed
job finds work already done) and after each unit. The CLI draws one bar per phase.
"""

from __future__ import annotations

from collections.abc import Callable

from cutlab.errors import raise_lost_interrupt

Progress = Callable[[str, int, int], None]


def tell(progress: Progress | None, phase: str, done: int, total: int) -> None:
    """Call ``progress`` if there is one; first raise an interrupt that Python dropped in a
    finaliser since (:func:`cutlab.errors.keep_lost_interrupt`): every long job reports here, so a
    dropped Ctrl-C still ends it at its next unit of work."""
    raise_lost_interrupt()
    if progress is not None:
        progress(phase, done, total)


def prefixed(progress: Progress | None, prefix: str) -> Progress | None:
    """``progress`` with ``prefix`` before every phase's name (None stays None)."""
    if progress is None:
        return None
    return lambda phase, done, total: progress(prefix + phase, done, total)
