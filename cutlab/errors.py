"""Errors that the CLI turns into exit codes and one-line messages."""

from __future__ import annotations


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
    if exc.errno == errno.EROFS:
        return f"cannot write {where}: read-only file system (commands that only read still work)"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f"cannot use {where}: permission denied"
    return f"{where}: {exc.strerror or exc}"
