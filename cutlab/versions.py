"""Versions of cutlab and the libraries a result depends on, as recorded in its documents."""

from __future__ import annotations

import importlib.metadata
import platform

from cutlab import __version__


def library_versions(*names: str) -> dict[str, str]:
    """``{"cutlab": ..., name: version, ...}`` for distributions (``"python"``: the interpreter);
    a distribution that is not installed reads ``"missing"``."""
    out = {"cutlab": __version__}
    for name in names:
        if name == "python":
            out[name] = platform.python_version()
            continue
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "missing"
    return out
