"""``cutlab train`` and ``cutlab runs list|show``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import emit, fail, sets_section, state
from cutlab.cli._track import TrackOption, TrackUriOption, tracked_lines, tracking_of
from cutlab.errors import CutlabError
from cutlab.paths import Home

runs_app = typer.Typer(no_args_is_help=True)


def train_command(
    ctx: typer.Context,
    dataset: Annotated[str | None, typer.Option("--dataset", help="Dataset version NAME@vK.")] = None,
    config: Annotated[Path | None, typer.Option(
        "--config", help="TOML with \\[model] and \\[train] tables (defaults: the paper's network).")] = None,
    stages: Annotated[str, typer.Option("--stages", help="Stages to run, a subset of ae,single,full.")] = (
        "ae,single,full"),
    name: Annotated[str | None, typer.Option("--name", help="Run name (prefix of the run id).")] = None,
    preprocessing: Annotated[str | None, typer.Option(
        "--pre", help="Config hash (prefix) of the preprocessing.")] = None,
    resume: Annotated[str | None, typer.Option(
        "--resume", help="Continue this run id from its last checkpoints (other options ignored).")] = None,
    cv: Annotated[bool, typer.Option(
        "--cv", help="Cross-validate a k-fold preprocessing: one model per held-out fold "
        "(runs/<run-id>/folds/<k>/, mean table in cv.json).")] = False,
    threads: Annotated[int | None, typer.Option(
        "--threads", help="Torch threads while training (default 1: fastest for this network; "
        "0: torch's default).", min=0)] = None,
    warm_start: Annotated[str | None, typer.Option(
        "--warm-start", help="Start from this finished run's model weights (same model table).")] = None,
    seeds: Annotated[str | None, typer.Option(
        "--seeds", help="Train one replica run per seed (e.g. 0,1,2; overrides train.seed); finished "
        "replicas are found, an interrupted one resumed.")] = None,
    tracking_backend: TrackOption = "none",
    tracking_uri: TrackUriOption = None,
) -> None:
    """Train the dynamics network in stages (autoencoder, single step, full) into runs/<run-id>/.

    When the full stage ran and the data has a test split (or, with --cv, a held-out fold) the run is
    evaluated there: evaluation.json and error_vs_horizon.png."""
    from cutlab.model.stages import parse_stages
    from cutlab.workflows.train import TrainRequest, train

    home = Home(state(ctx).home)
    sets_section(ctx, "model", "--config [model]")
    sets_section(ctx, "train", "--config [train]")
    try:
        req = TrainRequest(dataset=dataset, pre=preprocessing, config=config, stages=parse_stages(stages),
                           name=name, resume=resume, cv=cv,
                           seeds=parse_seeds(seeds) if seeds is not None else None, warm_start=warm_start,
                           threads=threads,
                           tracking=tracking_of(tracking_backend, tracking_uri))
        with progress_bars(ctx) as tick:
            outcome = train(home, req, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    if outcome.replicas:
        docs = [r.run for r in outcome.runs]
        emit(ctx, {"runs": docs, "tracked": [r.tracked for r in outcome.runs]}, "\n".join(
            f"{d.run_id} (seed {d.seed}): " + ", ".join(
                f"{s} best val {r.best_val:.4g}" for s, r in d.ordered_stages()) for d in docs))
        return
    (one,) = outcome.runs
    doc, run_dir, ev, cvd, tracked = one.run, one.folder, one.evaluation, one.cv, one.tracked
    if doc.kind == "cv":
        lines = [f"cross-validated {doc.run_id} on {doc.dataset.ref}: {doc.folds} folds "
                 f"in {run_dir / 'folds'}"]
        if cvd:
            lines += [f"mean RMSE mm over {len(cvd.per_fold)} folds per block "
                      f"1..{doc.config.train.horizon}:", *_table_lines(cvd.mean_horizon_rmse_mm)]
        lines += tracked_lines(tracked)
        emit(ctx, {"run_id": doc.run_id, "folder": str(run_dir), "run": doc, "cv": cvd, "tracked": tracked},
             "\n".join(lines))
        return
    parts = ", ".join(f"{s} best val {d.best_val:.4g} (epoch {d.best_epoch}/{d.epochs})"
                      for s, d in doc.ordered_stages())
    text = f"trained {doc.run_id} on {doc.dataset.ref}: {parts}"
    if ev:
        text += "\n" + "\n".join(_eval_lines(ev))
    text += "".join("\n" + line for line in tracked_lines(tracked))
    emit(ctx, {"run_id": doc.run_id, "folder": str(run_dir), "run": doc, "evaluation": ev,
               "tracked": tracked}, text)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds 0,1,2`` -> (0, 1, 2): distinct non-negative integers, in the given order."""
    from cutlab.config import ConfigError

    try:
        found = tuple(dict.fromkeys(int(x) for x in text.split(",") if x.strip()))
    except ValueError:
        raise ConfigError("train.seeds", f" = {text!r}: expected comma-separated integers, "
                          "e.g. 0,1,2") from None
    if not found or min(found) < 0:
        raise ConfigError("train.seeds", f" = {text!r}: expected one or more non-negative integers")
    return found


def _table_lines(table: dict) -> list[str]:
    from cutlab.model.evaluate import format_table

    return format_table(table)


def _eval_lines(ev: Any) -> list[str]:
    where = f"fold {ev.fold}" if ev.fold is not None else ev.split
    return [f"evaluation on {ev.dataset} {where} ({ev.windows} windows), RMSE mm per block "
            f"1..{ev.horizon}:", *_table_lines(ev.horizon_rmse_mm)]


@runs_app.command("list")
def runs_list(ctx: typer.Context) -> None:
    """Training runs: status, dataset, best validation loss per stage."""
    from cutlab.model.stored import list_runs

    try:
        rows = list_runs(Home(state(ctx).home))
    except CutlabError as exc:
        fail(ctx, exc)
    def line(r: Any) -> str:
        best = ", ".join(f"{s} {v:.4g}" if v is not None else f"{s} -" for s, v in r.best_val.items())
        return f"{r.run_id:<40} {r.status:<12} {r.dataset:<16} {best}"

    header = f"{'run':<40} {'status':<12} {'dataset':<16} best validation loss per stage"
    lines = [header, *map(line, rows)] if rows else ["no runs"]
    emit(ctx, {"runs": rows}, "\n".join(lines))


@runs_app.command("show")
def runs_show(ctx: typer.Context, run: Annotated[str, typer.Argument(help="Run id.")]) -> None:
    """A run's configuration, dataset, versions and per-stage results."""
    from cutlab.model.stored import show_run

    try:
        view = show_run(Home(state(ctx).home), run)
    except CutlabError as exc:
        fail(ctx, exc)
    doc, ev, cvd = view.run, view.evaluation, view.cv
    d0 = doc.dataset
    lines = [f"{doc.run_id}: {doc.status}, dataset {d0.ref} {d0.pre} "
             f"(M={d0.block_size} at {d0.rate_hz:g} Hz), seed {doc.seed}"]
    for s, d in doc.ordered_stages():
        if d.best_val is not None:
            lines.append(f"  {s:<7} {d.status:<12} best val {d.best_val:.4g} "
                         f"at epoch {d.best_epoch} of {d.epochs} ({d.seconds or 0.0:.1f} s)")
        else:
            lines.append(f"  {s:<7} {d.status}")
    out = doc.to_dict()
    if view.training_curves is not None:  # beside the stages it pictures
        lines.append(f"training curves: {view.training_curves}")
        out["training_curves"] = str(view.training_curves)
    table = doc.config.table()
    lines.append("model: " + ", ".join(f"{k}={v}" for k, v in table["model"].items()))
    lines.append("train: " + ", ".join(f"{k}={v}" for k, v in table["train"].items()))
    lines.append("versions: " + ", ".join(f"{k} {v}" for k, v in doc.versions.items()))
    if ev:
        lines += _eval_lines(ev)
        out["evaluation"] = ev.to_dict()
    if doc.kind == "cv":
        lines.append(f"cross-validation: {doc.folds} folds in folds/<k>/; {doc.holdout}")
        if cvd:
            lines.append(f"mean RMSE mm over {len(cvd.per_fold)} folds per block "
                         f"1..{len(next(iter(cvd.mean_horizon_rmse_mm.values())))}:")
            lines += _table_lines(cvd.mean_horizon_rmse_mm)
            out["cv"] = cvd.to_dict()
    emit(ctx, out, "\n".join(lines))


@runs_app.command("compare")
def runs_compare(ctx: typer.Context,
                 runs: Annotated[list[str], typer.Argument(
                     help="Two or more run ids (or unique prefixes).")]) -> None:
    """Runs side by side: the configuration keys that differ, datasets and best val losses."""
    from cutlab.model.stored import compare_runs

    try:
        cmp = compare_runs(Home(state(ctx).home), runs)
    except CutlabError as exc:
        fail(ctx, exc)
    rows, differ = cmp.runs, cmp.config_differences
    # Columns as wide as the widest cell (the whole run ids, whatever prefix named them).
    cells = [r["run"] for r in rows] + [str(v) for vals in differ.values() for v in vals]
    width = max(len(c) for c in cells) + 2
    lines = ["".ljust(28) + "".join(r["run"].ljust(width) for r in rows)]
    lines.append("dataset".ljust(28) + "".join(r["dataset"].ljust(width) for r in rows))
    for stage in ("ae", "single", "full"):
        vals = [r["best_val"].get(stage) for r in rows]
        lines.append(f"best val {stage}".ljust(28)
                     + "".join(("-" if v is None else f"{v:.4g}").ljust(width) for v in vals))
    for k, vals in differ.items():
        lines.append(k.ljust(28) + "".join(str(v).ljust(width) for v in vals))
    if not differ:
        lines.append("(same data and configuration)")
    emit(ctx, cmp, "\n".join(lines))


@runs_app.command("evaluate")
def runs_evaluate(
    ctx: typer.Context,
    run: Annotated[str, typer.Argument(help="Run id.")],
    dataset: Annotated[str, typer.Option("--dataset", help="Dataset version NAME@vK.")],
    preprocessing: Annotated[str | None, typer.Option(
        "--pre", help="Config hash (prefix) of the preprocessing.")] = None,
    split: Annotated[str, typer.Option(
        "--split", help="Split to evaluate on (train, val, test, or all: every block).")] = "test",
    horizon: Annotated[int | None, typer.Option("--horizon", help="Blocks (default: the run's).")] = None,
    save: Annotated[bool, typer.Option(
        "--save", help="Write the result to runs/<id>/evaluation-<name>-v<k>-<split>.json.")] = False,
) -> None:
    """Multi-step position RMSE (mm) per horizon block vs zero-motion, constant-velocity, linear ARX."""
    from cutlab.model.stored import evaluate_run

    try:
        with progress_bars(ctx) as tick:
            done = evaluate_run(Home(state(ctx).home), run, dataset, preprocessing, split, horizon, save,
                                tick)
    except CutlabError as exc:
        fail(ctx, exc)
    ev = done.evaluation
    result = ev.to_dict()
    lines = [f"{ev.run_id} on {ev.dataset} {split} ({ev.windows} windows), RMSE mm per block "
             f"1..{ev.horizon}:",
             *_table_lines(ev.horizon_rmse_mm)]
    if done.saved is not None:
        result["saved"] = str(done.saved)
        lines.append(f"saved {done.saved}")
    emit(ctx, result, "\n".join(lines))
