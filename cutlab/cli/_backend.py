"""The options every parallel command shares: ``--workers``, ``--backend``, ``--address``."""

from __future__ import annotations

from typing import Annotated

import typer

from cutlab.parallel import Backend

WorkersOption = Annotated[int, typer.Option(
    "--workers", help="Workers: local processes (0: all cores; 1: in this process), or the CPUs of a "
    "Ray instance started here.")]
BackendOption = Annotated[str, typer.Option(
    "--backend", help="Where the jobs run: process (a local pool) or ray (docs/scale.md).")]
AddressOption = Annotated[str | None, typer.Option(
    "--address", help="Ray cluster to join (auto: the one `ray start` runs here; HOST:PORT). "
    "Default: a local Ray instance.")]


def backend_of(name: str, workers: int, address: str | None) -> Backend:
    """The typed backend of the three options (a bad combination is a ConfigError naming its flag)."""
    return Backend(name=name, workers=workers, address=address)
