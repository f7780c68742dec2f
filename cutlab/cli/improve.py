"""``cutlab improve``: the data flywheel (MPC trials -> data -> a warm-started model -> evaluation)."""

from __future__ import annotations

from typing import Annotated

import typer

from cutlab.cli._backend import AddressOption, BackendOption, WorkersOption, backend_of
from cutlab.cli._progress import progress_bars
from cutlab.cli._state import compile_notice, csv_items, emit, fail, parse_params, state
from cutlab.errors import CutlabError
from cutlab.paths import Home


def improve_command(
    ctx: typer.Context,
    run: Annotated[str, typer.Option("--run", help="The starting run (round 0's model).")],
    rounds: Annotated[int, typer.Option("--rounds", help="Rounds after round 0.")] = 2,
    name: Annotated[str, typer.Option("--name", help="Flywheel name (its id's prefix, its dataset's name).")
                    ] = "flywheel",
    mpc_trials: Annotated[int, typer.Option(
        "--mpc-trials", help="MPC trials per training class and round.")] = 4,
    explore_trials: Annotated[int, typer.Option(
        "--explore-trials", help="Reference-force trials per training class and round.")] = 2,
    objects: Annotated[str, typer.Option(
        "--objects", help="Classes each round evaluates, or 'all'.")] = "all",
    eval_trials: Annotated[int, typer.Option("--trials", help="Evaluation seeds per class.")] = 3,
    tuning_candidates: Annotated[int, typer.Option(
        "--tuning-candidates", help="Candidates of each round's tuning search (as `cutlab eval`).")] = 32,
    tuning_seeds: Annotated[int, typer.Option(
        "--tuning-seeds", help="Tuning seeds per class of each round's campaign.")] = 3,
    tuning_method: Annotated[str, typer.Option("--tuning-method", help="random or halving.")] = "halving",
    horizon: Annotated[int, typer.Option("--horizon", help="Blocks of the prediction-error check.")] = 10,
    mpc: Annotated[list[str] | None, typer.Option(
        "--mpc", help="MPC override KEY=VALUE (repeatable).")] = None,
    param: Annotated[list[str] | None, typer.Option("--param", help="Rig override KEY=VALUE (repeatable).")
                     ] = None,
    real: Annotated[str | None, typer.Option(
        "--real", help="A dataset version of real runs (recorded with the last round's model) that joins "
        "each round this command makes.")] = None,
    workers: WorkersOption = 0,
    backend: BackendOption = "process",
    address: AddressOption = None,
) -> None:
    """Rounds of: the current MPC's trials (and exploration) on the training classes -> a new dataset
    version -> a warm-started run -> a campaign. Resumable: run it again to finish or extend it."""
    from cutlab.eval.tuning import TuningConfig
    from cutlab.mpc.controller import MpcConfig
    from cutlab.rig.config import rig_config
    from cutlab.workflows.improve import FlywheelConfig, improve

    try:
        cfg = FlywheelConfig(
            run=run, rounds=rounds, name=name, mpc_trials=mpc_trials, explore_trials=explore_trials,
            eval_objects=() if objects.strip() == "all" else csv_items(objects), eval_trials=eval_trials,
            tuning=TuningConfig(candidates=tuning_candidates, seeds=tuning_seeds, method=tuning_method),
            mpc=MpcConfig.from_dict(parse_params(ctx, mpc, "--mpc", "mpc")), horizon=horizon,
            backend=backend_of(backend, workers, address), rig=rig_config(parse_params(ctx, param)),
            real=real)
        compile_notice()
        with progress_bars(ctx) as tick:
            doc, folder = improve(cfg, Home(state(ctx).home), tick)
    except CutlabError as exc:
        fail(ctx, exc)
    n = len(doc.rounds) - 1
    lines = [f"flywheel {doc.id}: {n} round{'s' if n != 1 else ''} after round 0 in {folder}"]
    for rec in doc.rounds:
        mpc_rates = ", ".join(f"{c.object} {c.rate_mean_mm_s:.2f} ({c.completed}/{c.trials})"
                              for c in rec.rates if c.controller == "mpc")
        err = f"; H={cfg.horizon} RMSE {rec.learnt_rmse_mm['model'][-1]:.2f} mm" if rec.learnt_rmse_mm else ""
        lines.append(f"round {rec.round}: run {rec.run}, dataset {rec.dataset}{err}; MPC {mpc_rates}")
    emit(ctx, {"id": doc.id, "folder": str(folder), "flywheel": doc}, "\n".join(lines))
