"""``cutlab eval``: an evaluation campaign of a run's MPC against the tuned baseline."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from cutlab.cli._backend import AddressOption, BackendOption, WorkersOption, backend_of
from cutlab.cli._progress import progress_bars
from cutlab.cli._state import compile_notice, csv_items, emit, fail, parse_params, sets_section, state, stderr
from cutlab.cli._track import TrackOption, TrackUriOption, tracked_lines, tracking_of
from cutlab.config import to_table
from cutlab.errors import CutlabError
from cutlab.paths import Home


def _mpc_config(ctx: typer.Context, path: Path | None, params: dict[str, Any]) -> Any:
    """The MPC configuration from a TOML file's ``[mpc]`` (or top level) table plus ``--mpc`` values."""
    from cutlab.config import load_table
    from cutlab.mpc.controller import MpcConfig

    table: dict[str, Any] = {}
    if path is not None:  # its keys' errors name both options
        sets_section(ctx, "mpc", "--mpc KEY=VALUE or --mpc-config")
        doc = load_table(path)
        table = dict(doc.get("mpc", doc))
    return MpcConfig.from_dict({**table, **params})


def eval_command(
    ctx: typer.Context,
    runs: Annotated[list[str], typer.Option(
        "--run", help="Training run id (see `cutlab runs list`); repeat for several models (e.g. replicas "
        "over training seeds): each MPC variant runs with each, and the report pools and compares them.")],
    objects: Annotated[str, typer.Option("--objects", help="Comma-separated classes, or 'all'.")] = "all",
    trials: Annotated[int, typer.Option("--trials", help="Evaluation seeds per class.")] = 5,
    controllers: Annotated[str, typer.Option(
        "--controllers", help="Comma-separated: mpc (the paper's shooting), mpc-cem, mpc-mppi (other "
        "optimizers), its controls mpc-cv, mpc-zero (model-free predictors), mpc-arx (a linear ARX "
        "predictor), push (model-free, the same force bound), baseline and baseline-bounded (the tuned "
        "fixed trajectory, unbounded and held to the MPC's bound).")
    ] = "mpc,mpc-cv,mpc-zero,mpc-arx,push,baseline,baseline-bounded",
    seed_base: Annotated[int, typer.Option(
        "--seed-base", help="The first evaluation seed (10000; tuning uses 20000 on; 70000 on were never "
        "used for a design choice).")] = 10_000,
    name: Annotated[str, typer.Option("--name", help="Campaign name (the id's prefix).")] = "eval",
    workers: WorkersOption = 0,
    backend: BackendOption = "process",
    address: AddressOption = None,
    tuning_candidates: Annotated[int, typer.Option(
        "--tuning-candidates", help="Candidates of each tuning search.")] = 32,
    tuning_seeds: Annotated[int, typer.Option("--tuning-seeds", help="Tuning seeds per class.")] = 3,
    tuning_method: Annotated[str, typer.Option(
        "--tuning-method", help="random (every candidate on every seed), halving (successive halving) or "
        "tpe (optuna's TPE, rounds until the best stops improving).")] = "random",
    tuning_eta: Annotated[int, typer.Option(
        "--tuning-eta", help="Halving: the best 1/ETA go on to ETA times the seeds.")] = 3,
    tuning_batch: Annotated[int, typer.Option(
        "--tuning-batch", help="TPE: candidates proposed per round (run in parallel).")] = 8,
    tuning_plateau: Annotated[float, typer.Option(
        "--tuning-plateau", help="TPE: stop once the best improved by less than this share over the last "
        "quarter of the candidates.")] = 0.02,
    tuning_min_candidates: Annotated[int, typer.Option(
        "--tuning-min-candidates", help="TPE: candidates before a plateau may stop the search.")] = 16,
    hold: Annotated[list[str] | None, typer.Option(
        "--hold", help="A tuned parameter (k_a, weights.c_saw, kp, ...) to leave out of every search: it "
        "keeps the value --mpc (or the defaults) gives it. Repeatable.")] = None,
    no_tune_mpc: Annotated[bool, typer.Option(
        "--no-tune-mpc", help="Use the MPC table as given (no K_a / weight search).")] = False,
    no_tune_baseline: Annotated[bool, typer.Option(
        "--no-tune-baseline", help="Evaluate the data-collection default instead of a tuned baseline.")
    ] = False,
    mpc_config: Annotated[Path | None, typer.Option(
        "--mpc-config", help="TOML with an \\[mpc] table (MpcConfig keys).")] = None,
    mpc: Annotated[list[str] | None, typer.Option(
        "--mpc", help="MPC override KEY=VALUE (repeatable), e.g. samples=500, apply_latency=true.")] = None,
    param: Annotated[list[str] | None, typer.Option(
        "--param", help="Rig override KEY=VALUE for every trial (repeatable).")] = None,
    objects_file: Annotated[list[Path] | None, typer.Option(
        "--objects-file", help="Extra object classes (TOML).")] = None,
    tracking_backend: TrackOption = "none",
    tracking_uri: TrackUriOption = None,
) -> None:
    """Tune the baseline and the MPC on tuning seeds, run objects x seeds x controllers (resumable),
    write results, report and Rerun recording to reports/<campaign-id>/."""
    from cutlab.eval.protocol import CampaignConfig
    from cutlab.eval.specs import parse_controllers
    from cutlab.eval.tuning import TuningConfig
    from cutlab.rig.config import rig_config
    from cutlab.workflows.campaign import evaluate_campaign

    home = Home(state(ctx).home)
    try:
        tracking = tracking_of(tracking_backend, tracking_uri)
        files = tuple(str(p) for p in objects_file or [])
        names = () if objects.strip() == "all" else csv_items(objects)
        cfg = CampaignConfig(
            runs=tuple(runs), objects=names, trials=trials, controllers=parse_controllers(controllers),
            name=name,
            backend=backend_of(backend, workers, address),
            tuning=TuningConfig(candidates=tuning_candidates, seeds=tuning_seeds, method=tuning_method,
                                eta=tuning_eta, batch=tuning_batch, plateau=tuning_plateau,
                                min_candidates=tuning_min_candidates, hold=tuple(hold or ())),
            mpc=_mpc_config(ctx, mpc_config, parse_params(ctx, mpc, "--mpc", "mpc")),
            tune_mpc=not no_tune_mpc,
            tune_baseline=not no_tune_baseline, rig=rig_config(parse_params(ctx, param)), objects_files=files,
            seed_base=seed_base)
        compile_notice()
        with progress_bars(ctx) as tick:
            outcome = evaluate_campaign(cfg, home, tick, tracking)
    except CutlabError as exc:
        fail(ctx, exc)
    summary, tracked = outcome.campaign, outcome.tracked
    for warning in summary.warnings:
        stderr.print(f"[yellow]warning:[/yellow] {warning}")
    head = f"campaign {summary.campaign}: {summary.ran} trials run, {summary.skipped} already there"
    emit(ctx, {**to_table(summary), "tracked": tracked},
         "\n".join([head, *result_lines(summary), *tracked_lines(tracked)]))


def rate_table_lines(summary: Any, faster: dict[str, str | None]) -> list[str]:
    """The rate table of a campaign's :class:`~cutlab.eval.protocol.SummaryRow` rows and who was faster."""
    lines = [f"{'object':<12} {'controller':<10} {'done':>5} {'rate mm/s':>14}"]
    for r in summary:
        lines.append(f"{r.object:<12} {r.controller:<10} {r.completed:>2}/{r.trials:<2} "
                     f"{r.rate_mean:>7.3f} " + (f"± {r.rate_std:.3f}" if r.rate_std is not None and
                                                math.isfinite(r.rate_std) else "(1 trial)"))
    if faster:
        lines.append("faster: " + ", ".join(f"{o} {c if c is not None else 'neither (a tie)'}"
                                            for o, c in faster.items()))
    return lines


def result_lines(summary: Any) -> list[str]:
    """The campaign's rate table, who was faster, and where the report and recording are (of a
    :class:`~cutlab.eval.protocol.CampaignResult` or the demo's result)."""
    return [*rate_table_lines(summary.summary, summary.faster),
            f"report: {summary.report_html}", f"        {summary.report_md}",
            f"rerun:  {summary.recording}  (cutlab view {summary.recording})"]
