"""``cutlab train`` and ``cutlab runs list|show``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import emit, fail, state
from cutlab.cli._track import TrackOption, TrackUriOption, tracked_lines, tracking_of
from cutlab.errors import CutlabError, InputError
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
    pre: Annotated[str | None, typer.Option(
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
    track: TrackOption = "none",
    track_uri: TrackUriOption = None,
) -> None:
    """Train the dynamics network in stages (autoencoder, single step, full) into runs/<run-id>/.

    When the full stage ran and the data has a test split (or, with --cv, a held-out fold) the run is
    evaluated there: evaluation.json and error_vs_horizon.png."""
    from cutlab.cli.preprocess import pre_folder
    from cutlab.model.cv import CvDoc, create_cv, train_cv
    from cutlab.model.evaluate import EvaluationDoc
    from cutlab.model.replicas import parse_seeds, train_replicas
    from cutlab.model.runs import RunDoc, create_run, run_dir_of
    from cutlab.model.stages import RunConfig, load_config, parse_stages
    from cutlab.model.train import train_run
    from cutlab.preprocess.manifest import Manifest
    from cutlab.workflows.tracking import track_training

    home = Home(state(ctx).home)
    try:
        tracking = tracking_of(track, track_uri)
        if resume is not None:
            run_dir = run_dir_of(home, resume)
        else:
            if dataset is None:
                raise InputError("--dataset NAME@vK is required (or --resume RUN)")
            order = parse_stages(stages)
            folder = pre_folder(home, dataset, pre)
            mcfg, tcfg = load_config(config, Manifest.load(folder).block_size)
            if seeds is not None:
                if cv:
                    raise InputError("--seeds and --cv: train the replicas of one split, or cross-validate")
                with progress_bars(ctx, "replica ") as tick:
                    docs = train_replicas(home, folder, RunConfig(mcfg, tcfg), order, name,
                                          parse_seeds(seeds), threads, tick)
                tracked = [track_training(home, home.runs / d.run_id, tracking) for d in docs]
                emit(ctx, {"runs": docs, "tracked": tracked}, "\n".join(
                    f"{d.run_id} (seed {d.seed}): " + ", ".join(
                        f"{s} best val {r.best_val:.4g}" for s, r in d.ordered_stages()) for d in docs))
                return
            create = create_cv if cv else create_run
            if warm_start is not None:
                if cv:
                    raise InputError("--warm-start and --cv: warm-start a single run")
                run_dir = create_run(home, folder, RunConfig(mcfg, tcfg), order, name, parent=warm_start)
            else:
                run_dir = create(home, folder, RunConfig(mcfg, tcfg), order, name)
        with progress_bars(ctx, "stage ") as tick:
            if RunDoc.load(run_dir).kind == "cv":
                doc = train_cv(home, run_dir, progress=tick, threads=threads)
            else:
                doc = train_run(home, run_dir, progress=tick, threads=threads)
        ev = EvaluationDoc.load(run_dir) if EvaluationDoc.exists_in(run_dir) else None
        cvd = CvDoc.load(run_dir) if CvDoc.exists_in(run_dir) else None
        tracked = track_training(home, run_dir, tracking)
    except CutlabError as exc:
        fail(ctx, exc)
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
    from cutlab.model.runs import RunDoc, run_dirs

    home = Home(state(ctx).home)
    rows = []
    try:
        for d in run_dirs(home):
            doc = RunDoc.load(d)
            rows.append({"run_id": doc.run_id, "status": doc.status, "dataset": doc.dataset.ref,
                         "created": doc.created, "best_val": doc.best_val()})
    except CutlabError as exc:
        fail(ctx, exc)
    lines = [f"{r['run_id']:<40} {r['status']:<12} {r['dataset']:<16} "
             + ", ".join(f"{s} {v:.4g}" if v is not None else f"{s} -" for s, v in r["best_val"].items())
             for r in rows] or ["no runs"]
    emit(ctx, {"runs": rows}, "\n".join(lines))


@runs_app.command("show")
def runs_show(ctx: typer.Context, run: Annotated[str, typer.Argument(help="Run id.")]) -> None:
    """A run's configuration, dataset, versions and per-stage results."""
    from cutlab.model.cv import CvDoc
    from cutlab.model.evaluate import EvaluationDoc
    from cutlab.model.runs import RunDoc, run_dir_of

    try:
        run_dir = run_dir_of(Home(state(ctx).home), run)
        doc = RunDoc.load(run_dir)
        ev = EvaluationDoc.load(run_dir) if EvaluationDoc.exists_in(run_dir) else None
        cvd = CvDoc.load(run_dir) if CvDoc.exists_in(run_dir) else None
    except CutlabError as exc:
        fail(ctx, exc)
    d0 = doc.dataset
    lines = [f"{doc.run_id}: {doc.status}, dataset {d0.ref} {d0.pre} "
             f"(M={d0.block_size} at {d0.rate_hz:g} Hz), seed {doc.seed}"]
    for s, d in doc.ordered_stages():
        if d.best_val is not None:
            lines.append(f"  {s:<7} {d.status:<12} best val {d.best_val:.4g} "
                         f"at epoch {d.best_epoch} of {d.epochs} ({d.seconds or 0.0:.1f} s)")
        else:
            lines.append(f"  {s:<7} {d.status}")
    from cutlab.model.train import CURVES

    out = doc.to_dict()
    if (run_dir / CURVES).exists():  # beside the stages it pictures
        lines.append(f"training curves: {run_dir / CURVES}")
        out["training_curves"] = str(run_dir / CURVES)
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
                 runs: Annotated[list[str], typer.Argument(help="Two or more run ids.")]) -> None:
    """Runs side by side: the configuration keys that differ, datasets and best val losses."""
    from cutlab.config import differing, flatten
    from cutlab.model.runs import RunDoc, run_dir_of

    try:
        if len(runs) < 2:
            raise InputError("runs compare: name at least two runs")
        docs = [RunDoc.load(run_dir_of(Home(state(ctx).home), r)).to_dict() for r in runs]
    except CutlabError as exc:
        fail(ctx, exc)
    # The data a run learned from is part of what differs: the preprocessing and its input kind.
    data = [{"pre": d["dataset"].get("pre"), "input": d["dataset"].get("input")} for d in docs]
    differ = differing([{**flatten(dd, "dataset"), **flatten(d["config"])}
                        for dd, d in zip(data, docs, strict=True)])
    rows = [{"run": d["run_id"], "status": d["status"], "dataset": d["dataset"]["ref"],
             "best_val": {s: v.get("best_val") for s, v in d["stages"].items()}} for d in docs]
    out = {"runs": rows, "config_differences": differ}
    width = max(len(r) for r in runs) + 2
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
    emit(ctx, out, "\n".join(lines))


@runs_app.command("evaluate")
def runs_evaluate(
    ctx: typer.Context,
    run: Annotated[str, typer.Argument(help="Run id.")],
    dataset: Annotated[str, typer.Option("--dataset", help="Dataset version NAME@vK.")],
    pre: Annotated[str | None, typer.Option(
        "--pre", help="Config hash (prefix) of the preprocessing.")] = None,
    split: Annotated[str, typer.Option(
        "--split", help="Split to evaluate on (train, val, test, or all: every block).")] = "test",
    horizon: Annotated[int | None, typer.Option("--horizon", help="Blocks (default: the run's).")] = None,
    save: Annotated[bool, typer.Option(
        "--save", help="Write the result to runs/<id>/evaluation-<name>-v<k>-<split>.json.")] = False,
) -> None:
    """Multi-step position RMSE (mm) per horizon block vs zero-motion, constant-velocity, linear ARX."""
    from cutlab.cli.preprocess import pre_folder
    from cutlab.model.evaluate import EvaluationDoc, evaluate
    from cutlab.model.package import package_path
    from cutlab.model.runs import RunDoc, run_dir_of
    from cutlab.preprocess.manifest import Manifest

    home = Home(state(ctx).home)
    try:
        run_dir = run_dir_of(home, run)
        folder = pre_folder(home, dataset, pre)
        ref = Manifest.load(folder).dataset
        own = RunDoc.load(run_dir)
        # The linear baseline learns from what the model learnt from: the run's own training split.
        out = evaluate(package_path(run_dir), folder, split, horizon, train_folder=own.blocks_folder(home),
                       train_fold=own.dataset.fold)
        doc = EvaluationDoc.of(run, ref, folder.name, out)
        result = doc.to_dict()
        if save:
            name = EvaluationDoc.file_for(ref, split)
            doc.save(run_dir, name)
            result["saved"] = str(run_dir / name)
    except CutlabError as exc:
        fail(ctx, exc)
    lines = [f"{run} on {ref} {split} ({out.windows} windows), RMSE mm per block 1..{out.horizon}:",
             *_table_lines(out.horizon_rmse_mm)]
    if save:
        lines.append(f"saved {result['saved']}")
    emit(ctx, result, "\n".join(lines))
