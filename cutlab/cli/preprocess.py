"""``cutlab preprocess`` and ``cutlab blocks show``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from cutlab.cli._progress import progress_bars
from cutlab.cli._state import emit, fail, state, stderr
from cutlab.errors import CutlabError
from cutlab.paths import Home

blocks_app = typer.Typer(no_args_is_help=True)


def preprocess_command(
    ctx: typer.Context,
    ref: Annotated[str, typer.Argument(help="Dataset version NAME or NAME@vK.")],
    block_size: Annotated[int, typer.Option("--block-size", help="Steps per block (M).")] = 10,
    rate_hz: Annotated[float | None, typer.Option(
        "--rate", help="Uniform grid rate (Hz); default 100, or the highest every trial supports when "
        "lower.")] = None,
    split: Annotated[str | None, typer.Option(
        "--split", help="Fractions by trial, e.g. train=0.8,val=0.1,test=0.1 (the default).")] = None,
    split_file: Annotated[Path | None, typer.Option(
        "--split-file", help="JSON {trial_id: split} instead of --split.")] = None,
    folds: Annotated[int | None, typer.Option(
        "--folds", help="Grouped k-fold by trial instead of splits (stats from all trials).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the split assignment.")] = 0,
    input_kind: Annotated[str | None, typer.Option(
        "--input", help="reference_force (the logged F_r, the MPC's action) or measured_force (the "
        "paper's; on the rig its MPC does not cut, docs/mpc.md); default: reference_force when every "
        "trial logged one, else measured_force.")] = None,
) -> None:
    """Resample, cut into blocks, split by trial, normalise, write parquet shards (pre-<hash>/)."""
    from cutlab.preprocess import PreprocessConfig
    from cutlab.preprocess.run import preprocess_stored
    from cutlab.preprocess.splits import parse_split

    try:
        cfg = PreprocessConfig(block_size=block_size, rate_hz=rate_hz,
                               split=parse_split(split) if split is not None else None, split_file=split_file,
                               folds=folds, seed=seed, input_kind=input_kind)
        with progress_bars(ctx) as tick:
            summary = preprocess_stored(Home(state(ctx).home), ref, cfg, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    parts = ", ".join(f"{s} {d['blocks']} blocks ({d['trials']} trials)" for s, d in summary.splits.items())
    if summary.warning is not None:
        stderr.print(f"[yellow]warning:[/yellow] {summary.warning}", markup=True)
    if summary.stale is not None:
        why = ("was damaged" if summary.stale.name.startswith(".damaged-")
               else "held blocks of other trials (the version was re-created)")
        stderr.print(f"[yellow]warning:[/yellow] {summary.folder} {why}; moved aside to {summary.stale} "
                     "and rebuilt")
    for option, why in summary.chosen.items():
        stderr.print(f"chose {'--rate' if option == 'rate_hz' else '--input'} {why}", markup=False)
    head = "already preprocessed" if summary.status == "exists" else "preprocessed"
    emit(ctx, summary, f"{head} {summary.dataset} -> {summary.folder}: {parts}")


@blocks_app.command("show")
def blocks_show(
    ctx: typer.Context,
    ref: Annotated[str, typer.Argument(help="Dataset version NAME or NAME@vK.")],
    preprocessing: Annotated[str | None, typer.Option(
        "--pre", help="Config hash (prefix) of the preprocessing.")] = None,
) -> None:
    """Blocks per split and object, channel statistics and the manifest of a preprocessing."""
    from cutlab.preprocess.stored import describe_blocks

    try:
        view = describe_blocks(Home(state(ctx).home), ref, preprocessing)
    except CutlabError as exc:
        fail(ctx, exc)
    folder, manifest, stats, table = view.folder, view.manifest, view.stats, view.blocks
    cfg = manifest.config.to_dict()
    lines = [f"{manifest.dataset} {folder.name}: M={cfg['block_size']} at {cfg['rate_hz']:g} Hz, "
             f"input {cfg['input']}, seed {cfg['seed']}, "
             + ", ".join(f"{k}={json.dumps(cfg[k])}"
                         for k in ("split", "split_file_sha256", "folds") if k in cfg),
             "blocks per split and object:"]
    for s, row in table.items():
        lines.append(f"  {s:<6} {sum(row.values()):7d}  " + ", ".join(f"{o} {n}" for o, n in row.items()))
    lines.append(f"channel statistics (fitted on {stats.fitted_on}):")
    lines.append(f"  {'channel':<8} {'mean':>11} {'std':>11} {'min':>11} {'q01':>11} {'q50':>11} "
                 f"{'q99':>11} {'max':>11}")
    constant = []
    for c in stats.order:
        d = stats.channels[c]
        q = d.quantiles
        flat = d.min == d.max
        shown_std = f"{0.0:10.4g}*" if flat else f"{d.std:11.4g}"
        constant += [c] if flat else []
        lines.append(f"  {c:<8} {d.mean:11.4g} {shown_std} " + " ".join(
            f"{v:11.4g}" for v in (d.min, q["q01"], q["q50"], q["q99"], d.max)))
    if constant:
        lines.append(f"  * constant ({', '.join(constant)}): std 0; the normalisation divides by 1 "
                     "(scikit-learn's convention), as stats.json's std says")
    lines.append(f"shards: {len(manifest.shards)} ("
                 + ", ".join(f"{s.file} {s.rows} rows" for s in manifest.shards) + ")")
    lines.append("versions: " + ", ".join(f"{k} {v}" for k, v in manifest.versions.items()))
    for problem in view.problems:  # shown as found; training refuses such a folder
        stderr.print(f"warning: {problem}", markup=False)
    emit(ctx, {"folder": str(folder), "blocks": table, "stats": stats.to_dict(),
               "manifest": manifest.to_dict(), "problems": list(view.problems)}, "\n".join(lines))
