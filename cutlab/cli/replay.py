"""``cutlab replay``: a trained model and its MPC against one recorded trial log, open loop."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import emit, fail, parse_params, state, stderr
from cutlab.config import ConfigError
from cutlab.errors import CutlabError
from cutlab.paths import Home


def replay_command(
    ctx: typer.Context,
    log: Annotated[Path, typer.Argument(help="A trial log (.mcap) or a stored trial's id (or id prefix).",
                                        dir_okay=False)],
    run: Annotated[str, typer.Option("--run", help="The training run whose model is replayed.")],
    horizon: Annotated[int, typer.Option(
        "--horizon", help="Blocks predicted per window (0: the run's).")] = 0,
    plans: Annotated[bool, typer.Option(
        "--plans/--no-plans", help="Also stream the log through the run's MPC (open loop).")] = True,
    mpc: Annotated[list[str] | None, typer.Option("--mpc", help="MPC KEY=VALUE (see `cutlab eval`).")] = None,
    threads: Annotated[int, typer.Option(
        "--threads", help="torch threads of the MPC: 1 (real-time safe on a busy machine) or more; 0: "
        "torch's default.")] = 1,
) -> None:
    """Per-horizon prediction error of a run's model on one log, and the plans its MPC would have
    chosen there; a report and a Rerun recording under reports/replay-<run>-<trial>/."""
    from cutlab.model.evaluate import format_table
    from cutlab.mpc.controller import MpcConfig
    from cutlab.workflows.replay import ReplayConfig, replay

    try:
        if threads < 0:
            raise ConfigError("replay.threads", f" = {threads}: must be 0 (torch's default) or positive")
        cfg = ReplayConfig(run=run, log=log, horizon=horizon, plans=plans,
                           mpc=MpcConfig.from_dict(parse_params(ctx, mpc, "--mpc", "mpc")), threads=threads)
        stderr.print(f"replaying {run} on {log} ...")
        with progress_bars(ctx) as tick:
            result = replay(Home(state(ctx).home), cfg, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    log = Path(result.log)
    lines = [f"{result.run} on {log.name}: {result.windows} windows, RMSE mm per block 1..{result.horizon}:",
             *format_table(result.horizon_rmse_mm)]
    if result.plans:
        lines.append(f"MPC: {result.plans} plans, latency p50 {result.plan_latency_ms_p50:.2f} ms, "
                     f"p99 {result.plan_latency_ms_p99:.2f} ms")
    if result.latency_warning:
        stderr.print(f"warning: {result.latency_warning}", markup=False)
    lines.append(f"report: {result.folder}/replay.md" + (f"\nrerun:  {result.recording}" if result.recording
                                                          else ""))
    emit(ctx, result, "\n".join(lines))
