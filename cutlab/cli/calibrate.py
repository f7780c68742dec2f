"""``cutlab calibrate``: fit an object class to real runs by replaying them on the rig."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from cutlab.cli._backend import AddressOption, BackendOption, WorkersOption, backend_of
from cutlab.cli._state import compile_notice, emit, fail, parse_params, state, stderr
from cutlab.errors import CutlabError
from cutlab.paths import Home


def calibrate_command(
    ctx: typer.Context,
    dataset: Annotated[str, typer.Option("--dataset", help="Dataset version NAME@vK with real runs.")],
    object_names: Annotated[list[str], typer.Option(
        "--object", help="Object class to calibrate; repeat for a joint fit with rig-wide factors.")],
    fit_fraction: Annotated[float, typer.Option("--fit-fraction", help="Share of runs to fit on.")] = 0.6,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the split and the search.")] = 0,
    budget: Annotated[int, typer.Option(
        "--budget", help="Rig evaluations (each replays the fit runs).")] = 60,
    check_only: Annotated[bool, typer.Option("--check-only", help="Replay and compare, do not fit.")] = False,
    out: Annotated[Path | None, typer.Option(
        "--out", help="Folder for the fitted TOMLs (default: the report folder).")] = None,
    workers: WorkersOption = 0,
    backend: BackendOption = "process",
    address: AddressOption = None,
    objects_file: Annotated[list[Path] | None, typer.Option(
        "--objects-file", help="Priors to start from (e.g. docs/literature/carrot.toml).")] = None,
    run: Annotated[list[str] | None, typer.Option(
        "--run", help="Only this run (e.g. 12_05/25), taken as the one --object class; repeatable.")] = None,
    gain: Annotated[str, typer.Option(
        "--gain", help="K_a of the replays: identified (from the logs) or described.")] = "identified",
    start: Annotated[str, typer.Option(
        "--start", help="How replays start: contact (tared on the top) or preload (pressed to the log's "
        "starting force).")] = "contact",
    fit_rig: Annotated[bool | None, typer.Option(
        "--fit-rig/--no-fit-rig", help="Fit the rig-wide factors (default: with several classes).")] = None,
    transfer: Annotated[bool, typer.Option(
        "--transfer", help="Also fit each class alone and check it on the others (leave one out).")] = False,
    rig_factors: Annotated[str, typer.Option(
        "--rig-factors", help="Comma-separated rig-wide factors a rig fit frees.")]
        = "toughness_scale,face_pressure_scale,friction_scale",
    rig_bound: Annotated[float, typer.Option(
        "--rig-bound", help="Each rig-wide factor's bound, a multiplier either way of its value.")] = 6.0,
    param: Annotated[list[str] | None, typer.Option(
        "--param", help="Rig override KEY=VALUE of the replays (e.g. toughness_scale=0.3333).")] = None,
) -> None:
    """Replay real runs with their own controller gains; fit material and rig-wide factors."""
    from cutlab.calibrate.run import CalibrateConfig, calibrate
    from cutlab.rig.config import rig_config
    from cutlab.store.trials import TrialStore

    try:
        rig = rig_config(parse_params(ctx, param))
        where = backend_of(backend, workers, address)
    except CutlabError as exc:
        fail(ctx, exc)
    cfg = CalibrateConfig(dataset=dataset, objects=tuple(object_names), fit_fraction=fit_fraction, seed=seed,
                          budget=budget, check_only=check_only, out=out, backend=where,
                          objects_files=tuple(str(p) for p in objects_file or []), runs=tuple(run or ()),
                          gain=gain, start=start, fit_rig=fit_rig, transfer=transfer, rig=rig,
                          rig_bound=rig_bound,
                          rig_factors=tuple(f.strip() for f in rig_factors.split(",") if f.strip()))  # type: ignore[arg-type]
    try:
        compile_notice()
        with TrialStore(Home(state(ctx).home)) as store, Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                TimeRemainingColumn(), TextColumn("loss {task.fields[loss]}"), console=stderr,
                disable=check_only or state(ctx).json) as bar:  # --check-only replays once
            task = bar.add_task("calibrating", total=budget, loss="-")

            def tick(done: int, total: int, loss: float) -> None:
                bar.update(task, completed=done, total=total, loss=f"{loss:.4f}")

            doc = calibrate(store, cfg, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    for g in doc.conflicts:
        stderr.print(f"[yellow]warning:[/yellow] {g.conflict}; replayed with the {g.source} gain")
    lines = [f"{', '.join(doc.classes)} on {doc.dataset} ({doc.mode}, gains {doc.gain})"]
    if doc.rig_factors:
        lines.append("rig-wide: " + ", ".join(f"{k} x{v:.3f} -> {doc.rig_values[k]:.4g}"
                                              for k, v in doc.rig_factors.items()))
    lines.append(f"{'run':<10} {'object':<8} {'split':<6} {'descent':>8} {'peak Fz':>8} {'peak Fy':>8} "
                 f"{'Y ampl':>8}")
    for r in doc.runs:
        lines.append(f"{r.run:<10} {r.object:<8} {r.split:<6} {r.descent_rate_ratio:8.2f} "
                     f"{r.peak_fz_ratio:8.2f} {r.peak_fy_ratio:8.2f} {r.y_amplitude_ratio:8.2f}")
    for name, res in doc.classes.items():
        med = res.median_ratio
        lines.append(f"{'median':<10} {name:<8} {'check':<6} {med['descent_rate']:8.2f} "
                     f"{med['peak_fz']:8.2f} {med['peak_fy']:8.2f} {med['y_amplitude']:8.2f}")
        if res.toml:
            lines.append(f"fitted {name}: {res.toml}")
    for t in doc.transfer:
        m = t.median_ratio
        lines.append(f"transfer {t.fitted_on} -> {t.checked}: descent {m['descent_rate']:.2f}, peak Fz "
                     f"{m['peak_fz']:.2f}, peak Fy {m['peak_fy']:.2f}, Y ampl {m['y_amplitude']:.2f}")
    if doc.rig_toml:
        lines.append(f"rig-wide factors: {doc.rig_toml}")
    lines.append(f"report: {doc.report}")
    emit(ctx, doc, "\n".join(lines))
