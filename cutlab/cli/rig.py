"""``cutlab rig run``: one trial on the simulated rig, its outcome printed."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cutlab.cli._state import compile_notice, emit, fail, parse_params, sets_section, stderr
from cutlab.errors import CutlabError

app = typer.Typer(no_args_is_help=True)


def _split_params(params: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``controller.<field>`` keys for the controller, the rest for the rig."""
    ctrl = {k.removeprefix("controller."): v for k, v in params.items()
            if k.startswith("controller.")}
    rig = {k: v for k, v in params.items() if not k.startswith("controller.")}
    return rig, ctrl


def realtime(sim_s: float, wall_s: float) -> str:
    """How much faster than real time a run was, never "0x": two significant digits below 10."""
    if wall_s <= 0:
        return "faster than the clock resolves"
    rtf = sim_s / wall_s
    return f"{rtf:.0f}x realtime" if rtf >= 10 else f"{rtf:.2g}x realtime"


@app.command("run")
def run(
    ctx: typer.Context,
    object_name: Annotated[str, typer.Option("--object", help="Object class to cut.")],
    seed: Annotated[int, typer.Option("--seed", help="Seed of the instance and sensor noise.")] = 0,
    controller: Annotated[str, typer.Option("--controller", help="Controller: fixed.")] = "fixed",
    param: Annotated[list[str] | None, typer.Option(
        "--param", help="KEY=VALUE override: a rig field (time_limit=30, robot.force_limit=25) "
                        "or controller.<field> (controller.k_a=0.008). Repeatable.")] = None,
    log: Annotated[Path | None, typer.Option(
        "--log", help="Write the trial as a canonical MCAP log here.", dir_okay=False)] = None,
    objects_file: Annotated[list[Path] | None, typer.Option(
        "--objects-file", help="Extra object classes from a TOML file (repeatable).")] = None,
) -> None:
    """Run one trial and print its outcome (cutting rate, peak force, protective stops, ...)."""
    from cutlab.rig.config import rig_config
    from cutlab.rig.runner import TrialRequest, run_request

    try:
        sets_section(ctx, "controller", "--param controller.KEY=VALUE")
        rig_params, ctrl_params = _split_params(parse_params(ctx, param))
        req = TrialRequest(object=object_name, seed=seed, controller=controller,
                           controller_params=ctrl_params, rig=rig_config(rig_params), log=log,
                           objects_files=tuple(str(p) for p in objects_file or []))
        compile_notice()
        stderr.print(f"running {object_name} seed {seed} with the {controller} controller ...")
        result = run_request(req)
    except CutlabError as exc:
        fail(ctx, exc)
    out = result.outcome.to_dict()
    out["controller"] = controller
    if log is not None:
        out["log"] = str(log)
        out["log_sha256"] = result.log_sha256
    speed = realtime(out["sim_time_s"], out["wall_time_s"])
    cut_time = f"{out['cut_time_s']:.2f} s" if out["cut_time_s"] is not None else "-"
    human = "\n".join([
        f"{out['object']} seed {seed}: {out['outcome']}"
        + (" (completed)" if out["completed"] else " (not cut through)"),
        f"  cutting rate   {out['cutting_rate_mm_s']:.2f} mm/s "
        f"({out['cut_depth_mm']:.1f} of {out['object_height_mm']:.1f} mm)",
        f"  cut time       {cut_time}",
        f"  peak |F_s|     {out['peak_force_n']:.2f} N "
        f"(above critical {out['critical_time_s']:.2f} s)",
        f"  protective stops {out['protective_stops']}",
        f"  sim {out['sim_time_s']:.2f} s in {out['wall_time_s']:.2f} s wall ({speed})",
    ] + ([f"  log            {log}"] if log is not None else []))
    emit(ctx, out, human)
