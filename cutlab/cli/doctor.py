"""``cutlab doctor``: check the environment and the store, and say what to do about each problem."""

from __future__ import annotations

from typing import Annotated

import typer

from cutlab.cli._state import emit, state

_MARKS = {"ok": "ok", "warn": "warn", "fail": "FAIL"}


def format_checks(checks: list) -> str:
    """One line per check (mark, name, detail), a ``→ fix`` line under each problem, a summary."""
    width = max((len(c.name) for c in checks), default=0)
    lines = []
    for c in checks:
        lines.append(f"{_MARKS.get(c.status, c.status):<4}  {c.name:<{width}}  {c.detail}")
        if c.status != "ok" and c.fix:
            lines.append(f"{'':<4}  {'':<{width}}  → {c.fix}")
    n = {s: sum(c.status == s for c in checks) for s in _MARKS}
    lines.append(f"{n['ok']} ok, {n['warn']} warning{'s' * (n['warn'] != 1)}, "
                 f"{n['fail']} failed")
    return "\n".join(lines)


def doctor_command(
    ctx: typer.Context,
    no_store: Annotated[bool, typer.Option(
        "--no-store", help="Skip the store's checks (re-hashing every trial takes O(store size)).")] = False,
    min_free_gb: Annotated[float, typer.Option(
        "--min-free-gb", min=0.0, help="Warn when the home's disk has less free space (GB).")] = 2.0,
) -> None:
    """Check versions (torch, mujoco, rerun, mcap, ...), the home and the store; exit 1 if a check fails."""
    from cutlab.doctor import failed, run_checks

    checks = run_checks(state(ctx).home, store=not no_store, min_free_gb=min_free_gb)
    bad = failed(checks)
    emit(ctx, {"checks": [c.to_dict() for c in checks], "ok": not bad}, format_checks(checks))
    if bad:
        raise typer.Exit(code=1)
