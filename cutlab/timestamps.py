"""The one timestamp format of cutlab's documents and catalog: UTC, ISO 8601, to the second."""

from __future__ import annotations

from datetime import UTC, datetime


def utc_now() -> str:
    """Now as ``2026-12-16T07:50:44Z``."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def id_stamp() -> str:
    """Now as ``20261216-075044`` (UTC), the time part of run ids."""
    return datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
