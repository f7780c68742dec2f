"""``cutlab demo``: the main job end to end on a small default."""

from __future__ import annotations

from typing import Annotated

import typer

from cutlab.cli._state import emit, fail, state
from cutlab.cli.store import _progress
from cutlab.errors import CutlabError
from cutlab.paths import Home


def demo_command(
    ctx: typer.Context,
    quick: Annotated[bool, typer.Option("--quick", help="A first look in under 3 minutes.")] = False,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes (0: all cores).")] = 0,
) -> None:
    """Collect, ingest, preprocess, train, tune and evaluate on the rig (reuses what is there)."""
    import dataclasses

    from cutlab.demo import DemoConfig, run_demo

    cfg = DemoConfig.quick() if quick else DemoConfig.full()
    cfg = dataclasses.replace(cfg, workers=workers)
    home = Home(state(ctx).home)
    try:
        with _progress(ctx) as bar:
            tasks: dict[str, int] = {}

            def tick(phase: str, done: int, total: int) -> None:
                if phase not in tasks:
                    tasks[phase] = bar.add_task(phase, total=total)
                bar.update(tasks[phase], completed=done, total=total)

            out = run_demo(cfg, home, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    lines = [f"{'object':<12} {'controller':<10} {'done':>5} {'rate mm/s':>14}"]
    for r in out["summary"]:
        lines.append(f"{r['object']:<12} {r['controller']:<10} {r['completed']:>2}/{r['trials']:<2} "
                     f"{r['rate_mean']:>7.3f} ± {r['rate_std'] or 0:.3f}")
    lines += ["faster: " + ", ".join(f"{o} {c}" for o, c in out["faster"].items()),
              f"run:    {out['run']}", f"report: {out['report_html']}", f"        {out['report_md']}",
              f"rerun:  {out['recording']}  (cutlab view {out['recording']})"]
    emit(ctx, out, "\n".join(lines))
