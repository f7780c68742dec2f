"""Errors that the CLI turns into exit codes and one-line messages."""

from __future__ import annotations

import contextlib


class CutlabError(Exception):
    """A failure that is not the user's fault (exit code 1)."""

    exit_code = 1


class InputError(CutlabError):
    """Bad usage or bad input: a file, a field or an argument is wrong (exit code 2).

    The message names the file (or argument) and the problem, so the CLI prints it as is.
    """

    exit_code = 2


def os_failure(exc: OSError) -> str:
    """A one-line account of an operating-system failure, naming the file and what to do.

    A full disk or quota says so (writes are atomic: no file was left half-written); a read-only
    file system or a permission names the file; anything else gives the system's own words.
    """
    import errno

    where = exc.filename if exc.filename is not None else "a file"
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return (f"no space left on the device writing {where}: free space and run the command again "
                "(files are written whole or not at all: what was there before is intact)")
    if exc.errno == errno.EFBIG:
        return (f"cannot write {where}: larger than this process may write (a file-size limit, "
                "ulimit -f): raise the limit and run the command again (files are written whole or not "
                "at all: what was there before is intact)")
    if exc.errno == errno.EROFS:
        return f"cannot write {where}: read-only file system (commands that only read still work)"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f"cannot use {where}: permission denied"
    return f"{where}: {exc.strerror or exc}"


class Interrupted(KeyboardInterrupt):
    """SIGTERM, raised where the process is, like Ctrl-C's ``KeyboardInterrupt``.

    A subclass of ``KeyboardInterrupt`` so that every clean-up that handles Ctrl-C (a training run
    marked ``interrupted``, a temporary file removed, pool workers stopped) handles SIGTERM alike,
    and so that ``except Exception`` never swallows it.
    """

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def raise_interrupted(signum: int, frame: object) -> None:
    """A signal handler: the signal becomes :class:`Interrupted` in the main thread."""
    raise Interrupted(signum)


#: Interrupts raised where Python could only report them (see :func:`keep_lost_interrupt`).
_LOST: list[KeyboardInterrupt] = []


def keep_lost_interrupt(exc: BaseException) -> bool:
    """Keep a Ctrl-C or SIGTERM that Python could not raise, for :func:`raise_lost_interrupt`.

    A signal's handler runs wherever the main thread is; when that is a finaliser, a weak
    reference's callback or an at-fork hook, Python prints "Exception ignored" and drops the
    exception, and the command runs on as if never interrupted (seen: a SIGTERM dropped in an
    at-fork hook as the calibrate pool started). The console entry's unraisable hook hands such an
    interrupt here (True) instead of printing it; anything else is False.
    """
    if isinstance(exc, KeyboardInterrupt):
        _LOST.append(exc)
        return True
    return False


def raise_lost_interrupt() -> None:
    """Raise the interrupt :func:`keep_lost_interrupt` kept, if any: long waits (the pool's
    driver, between in-process jobs) call it, so a dropped Ctrl-C still ends the command."""
    if _LOST:
        exc = _LOST[0]
        _LOST.clear()  # one interrupt ends the command, however many were dropped
        raise exc


def ignore_further_interrupts() -> None:
    """Once a command has ended (its work done, or its interrupt answered), the process is on its
    way out and the exit code it chose must stand.

    Two things would replace it with death by SIGINT (exit -2 to Python's subprocess; a
    supervisor sees "killed by a signal", never the command's 0, 130 or 143), both seen in
    tests/test_interrupts.py:

    * a further SIGINT or SIGTERM while exiting (a second Ctrl-C, one that lands while the
      interpreter shuts down after a command that finished, or a library that passes the signal
      on and raises its own as well, as pyarrow's cancellation does). The handlers are set to
      ignore: that also drops one already pending (Python skips a pending signal whose handler is
      SIG_IGN), and unlike a Python handler it survives the interpreter's shutdown, which resets
      those to the default (killing) action;
    * CPython's record of an unhandled KeyboardInterrupt, see :func:`_forget_unhandled_interrupt`.
    """
    import signal

    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    except ValueError:  # not the main thread: the main thread owns the exit
        return
    _forget_unhandled_interrupt()


def _forget_unhandled_interrupt() -> None:
    """Clear CPython's "a KeyboardInterrupt went unhandled" flag, so the exit code stands.

    When that flag is set at the end of ``Py_RunMain`` (``python -m cutlab``, as the tests and
    supervisors run it; the console script exits by another path), CPython kills its own process
    by SIGINT whatever exit code was asked for (``exit_sigint``, bpo-1054041), so that a shell
    sees a Ctrl-C. But the flag is set whenever a KeyboardInterrupt passes out of code that
    ``exec`` ran from a *string*, even when it is caught further up, as every command's is:
    dataclasses, namedtuple, scipy and numpy's lazy imports run such code, so a Ctrl-C during a
    lazy import (the first second of ``cutlab preprocess``) ended the command by SIGINT after its
    one line. Every
    ``exec`` of a string clears the flag before it runs (``run_eval_code_obj``), and an empty one
    raises nothing to set it again and does nothing else.
    """
    exec("")


def interrupt_exit_code(exc: KeyboardInterrupt) -> int:
    """The shell's code for a process ended by the signal: 128 + its number (130 SIGINT, 143 SIGTERM)."""
    import signal

    return 128 + (exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT))


def interrupted_message(exc: KeyboardInterrupt, command: str | None) -> str:
    """The one line an interrupted command prints: what stopped it, what is kept, how to go on."""
    import signal

    name = signal.Signals(exc.signum).name if isinstance(exc, Interrupted) else "SIGINT"
    doing = f"cutlab {command}" if command else "cutlab"
    resume = getattr(exc, RESUME, None)
    if resume:
        return f"{doing}: interrupted ({name}); {resume}"
    return (f"{doing}: interrupted ({name}); what it finished is stored and nothing half-written was "
            "kept: run the same command again to go on from there")


#: The attribute of an interrupt that says how to resume what it stopped, where that is not
#: "the same command again" (a training run: ``train --resume RUN``); the outermost setter wins.
RESUME = "cutlab_resume"


def say_how_to_resume(exc: BaseException, how: str) -> None:
    """Attach ``how`` to an interrupt or a resource error passing through, for
    :func:`interrupted_message` and :func:`resource_message`."""
    with contextlib.suppress(AttributeError, TypeError):  # a built-in exception without a __dict__
        setattr(exc, RESUME, how)


def resource_message(exc: BaseException, command: str | None) -> str | None:
    """A one-line account of the machine running out of something (memory, threads) while
    ``command`` ran, or None when ``exc`` is not such a failure."""
    doing = f"cutlab {command}" if command else "cutlab"
    then = getattr(exc, RESUME, None) or "what it finished is stored: run the same command again"
    if isinstance(exc, MemoryError):
        return (f"{doing}: out of memory ({type(exc).__name__}); free memory (or raise the process's "
                f"memory limit); {then}")
    text = str(exc)
    if isinstance(exc, ImportError) and exc.name:
        return (f"{doing}: could not load the package {exc.name!r} ({text}); if it is installed, the "
                f"process may be short of memory (a ulimit -v): raise the limit; {then}")
    threads = isinstance(exc, RuntimeError) or type(exc).__module__.startswith("pyarrow")
    low = text.lower()
    if threads and "thread" in low and any(w in low for w in ("launch", "start new", "create")):
        return (f"{doing}: could not start a thread ({text}); the process is at a limit on threads or "
                f"memory: raise it (ulimit -u, ulimit -v); {then}")
    return None
