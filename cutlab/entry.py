"""The ``cutlab`` console script: SIGTERM and Ctrl-C end it with one line from the first moment.

The CLI itself (:mod:`cutlab.cli`) turns both into a message once a command runs; this module
covers the ~0.3 s before, while the CLI's imports load and typer builds its commands, where
Python's default would print a ``KeyboardInterrupt`` traceback (issue 32). It imports nothing but
the standard library and :mod:`cutlab.errors` first. (A signal during the interpreter's own
start-up, before any of cutlab runs, is Python's to report.) Once the command has ended, further
signals are ignored: its exit code stands (:func:`cutlab.errors.ignore_further_interrupts`).
"""

from __future__ import annotations

import os
import signal
import sys

from cutlab.errors import (
    ignore_further_interrupts,
    interrupt_exit_code,
    interrupted_message,
    keep_lost_interrupt,
    raise_interrupted,
)


def _unraisable(info: sys.UnraisableHookArgs) -> None:
    """Python's report of an exception it cannot raise (in a finaliser), except a MemoryError: the
    command is then out of memory, which it reports itself in one line; a library's clean-up
    failing on the way would otherwise print a traceback before it. A Ctrl-C or SIGTERM that
    landed there is kept and raised at the next long wait (:func:`cutlab.errors.keep_lost_interrupt`)."""
    if isinstance(info.exc_value, MemoryError) or keep_lost_interrupt(info.exc_value):
        return
    sys.__unraisablehook__(info)


def main() -> None:
    """Install the SIGTERM handler, load the CLI, run it."""
    signal.signal(signal.SIGTERM, raise_interrupted)
    # The CLI never renders through MuJoCo (recordings go to Rerun). Left unset, `import mujoco`
    # loads GLFW, which starts a Python child process to probe the library's version: a Ctrl-C in
    # that moment reaches the child too, which dies with a "Fatal Python error" traceback. A user's
    # own MUJOCO_GL is kept.
    os.environ.setdefault("MUJOCO_GL", "disable")
    sys.unraisablehook = _unraisable
    try:
        from cutlab.cli import main as cli_main

        cli_main()
    except KeyboardInterrupt as exc:  # a command's own interrupt is answered inside the CLI
        ignore_further_interrupts()
        sys.stderr.write(interrupted_message(exc, None) + "\n")
        sys.exit(interrupt_exit_code(exc))
    finally:
        # The command has ended, and what it finished is stored: a Ctrl-C while the interpreter
        # shuts down (~0.1-0.3 s with torch loaded) must not turn its exit code into death by
        # SIGINT. Here, not in the CLI group: in-process callers (tests, notebooks) keep Ctrl-C.
        ignore_further_interrupts()
