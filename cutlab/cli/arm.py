"""``cutlab arm``: identify the real arm's velocity response from a dataset's real runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import compile_notice, emit, fail, parse_params, state
from cutlab.errors import CutlabError
from cutlab.paths import Home


def arm_command(
    ctx: typer.Context,
    dataset: Annotated[str, typer.Option("--dataset", help="Dataset version NAME@vK with real runs.")],
    out: Annotated[Path | None, typer.Option(
        "--out", help="Report folder (default: reports/arm-<dataset>).", file_okay=False)] = None,
    run: Annotated[str | None, typer.Option(
        "--run", help="The run to plot (default: the first held out).")] = None,
    replays: Annotated[bool, typer.Option(
        "--replays/--no-replays",
        help="Replay every run on the rig under both arms (the four figures).")] = True,
    start: Annotated[str, typer.Option(
        "--start", help="How replays start: contact or preload (pressed to the log's starting force).")]
        = "contact",
    param: Annotated[list[str] | None, typer.Option(
        "--param", help="Rig override KEY=VALUE of the replays.")] = None,
) -> None:
    """Fit the arm's gain, lag and dead time per axis from command vs realised velocity; report."""
    from cutlab.calibrate.arm_report import ArmRequest, run_arm
    from cutlab.rig.config import rig_config
    from cutlab.store.trials import TrialStore

    try:
        req = ArmRequest(dataset=dataset, out=out, overlay_run=run, rig=rig_config(parse_params(ctx, param)),
                         replays=replays, start=start)
        compile_notice()
        with TrialStore(Home(state(ctx).home)) as store, progress_bars(ctx) as tick:
            result = run_arm(store, req, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    ident = result.identification
    lines = [f"arm identified from {ident.dataset}: {len(ident.fit_runs)} runs fitted, "
             f"{len(ident.held_runs)} held out",
             f"{'axis':<5} {'model':<6} {'G':>6} {'tau ms':>7} {'dead ms':>8} {'held-out R2 v':>14} {'p':>6}"]
    for axis in ("y", "z"):
        for m in getattr(ident, axis):
            lines.append(f"{axis.upper():<5} {m.name:<6} {m.gain:6.3f} {1e3 * m.tau:7.0f} "
                         f"{1e3 * m.dead:8.0f} {m.held_velocity_r2:14.3f} {m.held_position_r2:6.3f}")
    for arm, by_class in result.four_figures.items():
        for obj, med in by_class.items():
            lines.append(f"{arm:<10} {obj:<8} descent {med['descent_rate']:.2f}, "
                         f"peak Fz {med['peak_fz']:.2f}, peak Fy {med['peak_fy']:.2f}, "
                         f"Y ampl {med['y_amplitude']:.2f}")
    lines.append(f"report: {result.folder / 'report.md'}")
    y, z = ident.adopted("y"), ident.adopted("z")
    lines.append(f"use it: --param robot.arm=identified (the defaults: G {y.gain:.3f}/{z.gain:.3f}, "
                 f"tau {y.tau:.3f}/{z.tau:.3f} s, dead {y.dead:.3f}/{z.dead:.3f} s on Y/Z)")
    emit(ctx, {"identification": ident.to_dict(), "folder": str(result.folder),
               "four_figures": result.four_figures}, "\n".join(lines))
