"""``cutlab collect``, ``cutlab ingest``, ``cutlab trials ...`` and ``cutlab dataset ...``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from cutlab.cli._backend import AddressOption, BackendOption, WorkersOption, backend_of
from cutlab.cli._progress import progress_bars
from cutlab.cli._state import compile_notice, csv_items, emit, fail, parse_params, state, stderr
from cutlab.errors import CutlabError, InputError
from cutlab.paths import Home

trials_app = typer.Typer(no_args_is_help=True)
dataset_app = typer.Typer(no_args_is_help=True)


def _home(ctx: typer.Context) -> Home:
    return Home(state(ctx).home)


def _store_home(ctx: typer.Context) -> Home:
    """The home of a command that only reads the store: it must have one (a mistyped --home must
    not answer with a new, empty store)."""
    from cutlab.store.trials import require_store

    return require_store(_home(ctx))


def collect_command(
    ctx: typer.Context,
    objects: Annotated[str, typer.Option("--objects", help="Comma-separated object classes.")],
    trials_per_object: Annotated[int, typer.Option("--trials-per-object", help="Trials per class.")],
    out: Annotated[Path, typer.Option("--out", help="Folder for the trial logs.", file_okay=False)],
    seed: Annotated[int, typer.Option("--seed", help="Campaign seed.")] = 0,
    workers: WorkersOption = 0,
    backend: BackendOption = "process",
    address: AddressOption = None,
    param: Annotated[list[str] | None, typer.Option(
        "--param", help="Rig override KEY=VALUE for every trial (repeatable).")] = None,
    range_: Annotated[list[str] | None, typer.Option(
        "--range", help="Controller parameter NAME=VALUE (fixed) or NAME=LO:HI (drawn per trial), e.g. "
        "k_a=0.008; names: k_a, kp, fd_z, stroke_duration, sawing_range, z_decrement, stepped_fraction.")
    ] = None,
    policy: Annotated[str, typer.Option(
        "--policy", help="fixed (the fixed-trajectory controller, drawn gains) or reference (bounded "
        "random reference forces through the admittance law: the MPC's action space).")] = "fixed",
    objects_file: Annotated[list[Path] | None, typer.Option(
        "--objects-file", help="Extra object classes (TOML).")] = None,
) -> None:
    """Collect training trials on the rig with randomised controller gains (resumable)."""
    from cutlab.rig.config import rig_config
    from cutlab.workflows.collect import CollectConfig, ParameterRanges, collect

    try:
        ranges = ParameterRanges().with_overrides(parse_params(ctx, range_, "--range", "collect.range"))
        cfg = CollectConfig(objects=csv_items(objects), trials_per_object=trials_per_object, seed=seed,
                            ranges=ranges, policy=policy, out=out,
                            backend=backend_of(backend, workers, address),
                            rig=rig_config(parse_params(ctx, param)),
                            objects_files=tuple(str(p) for p in objects_file or []))
        compile_notice()
        with progress_bars(ctx) as tick:
            summary = collect(cfg, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    human = (f"{summary.ran} trials run, {summary.skipped} already there "
             f"({summary.planned} planned) in {summary.out}; "
             f"{summary.completed} of the new ones cut through")
    emit(ctx, summary, human)


def _load_topic_map(path: Path | None, flags: dict[str, str | None], aux_items: list[str] | None = None
                    ) -> tuple[dict[str, str] | None, dict[str, str] | None]:
    """(role -> topic, aux name -> topic) from the topic map file (its ``[aux]`` table) and flags."""
    mapping: dict[str, str] = {}
    aux: dict[str, str] = {}
    if path is not None:
        from cutlab.config import load_table

        data = dict(load_table(path))
        data = data.get("topics", data)
        extra = data.pop("aux", {}) if isinstance(data, dict) else {}
        if not isinstance(extra, dict) or not all(isinstance(v, str) for v in extra.values()):
            raise InputError(f"{path}: [aux] must be a table of name = \"/topic\" entries")
        aux.update(extra)
        if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
            raise InputError(f"{path}: expected a table of role = \"/topic\" entries")
        mapping.update(data)
    for item in aux_items or []:
        key, sep, topic = item.partition("=")
        if not sep or not key.strip() or not topic.strip():
            raise InputError(f"--aux {item!r}: expected NAME=TOPIC")
        aux[key.strip()] = topic.strip()
    mapping.update({k: v for k, v in flags.items() if v})
    from cutlab.trial import ROLE_WIDTHS  # here, not at the top: numpy is not for every command

    for role in mapping:
        if role not in ROLE_WIDTHS:
            raise InputError(f"{path if path is not None else 'topic map'}: unknown role {role!r} "
                             f"(roles: {', '.join(ROLE_WIDTHS)})")
    return mapping or None, aux or None


def ingest_command(
    ctx: typer.Context,
    paths: Annotated[list[Path], typer.Argument(help="Files or folders to ingest.")],
    topic_map: Annotated[Path | None, typer.Option(
        "--topic-map", help="TOML/JSON file mapping roles (wrench, ee_pose, reference_force, "
                            "cmd_vel, desired_pose) to topics.")] = None,
    wrench_topic: Annotated[str | None, typer.Option(
        "--wrench-topic", help="The WrenchStamped topic of the wrist F/T sensor (role wrench).")] = None,
    pose_topic: Annotated[str | None, typer.Option(
        "--pose-topic", help="The knife edge's pose topic (role ee_pose): PoseStamped, TransformStamped, "
                             "PoseWithCovarianceStamped, Odometry, or a Vector3Stamped / PointStamped "
                             "position.")] = None,
    reference_force_topic: Annotated[str | None, typer.Option(
        "--reference-force-topic", help="The Vector3Stamped topic of the commanded reference force "
                                        "(role reference_force).")] = None,
    cmd_vel_topic: Annotated[str | None, typer.Option(
        "--cmd-vel-topic", help="The TwistStamped topic of the velocity command (role cmd_vel).")] = None,
    descriptions: Annotated[Path | None, typer.Option(
        "--descriptions", help="descriptions.csv of rostopic CSV runs (object and gains).")] = None,
    object_name: Annotated[str | None, typer.Option(
        "--object", help="Object class of inputs that do not name one.")] = None,
    tf: Annotated[str | None, typer.Option(
        # No ":WORD:" in the text: rich's help would render it as an emoji (":CHILD:" -> a child).
        "--tf", help="Take the pose from /tf, the CHILD frame (the knife edge) in PARENT, given as "
        "PARENT:CHILD.")
    ] = None,
    aux: Annotated[list[str] | None, typer.Option(
        "--aux", help="NAME=TOPIC: every numeric field of TOPIC (any message type) as aux series NAME_*.")
    ] = None,
    force_only: Annotated[bool, typer.Option(
        "--force-only", help="ROS recordings without a pose: store the wrench alone, marked force-only "
        "(viewable, not for commands that need positions).")] = False,
) -> None:
    """Validate and store trials: cutlab MCAP, ROS 2 bags / MCAP, ROS 1 bags, rostopic CSV run folders."""
    from cutlab.ingest.run import IngestOptions, ingest
    from cutlab.store.trials import TrialStore

    try:
        tmap, aux_map = _load_topic_map(topic_map, {"wrench": wrench_topic, "ee_pose": pose_topic,
                                                    "reference_force": reference_force_topic,
                                                    "cmd_vel": cmd_vel_topic}, aux)
        desc = None
        if descriptions is not None:
            from cutlab.ingest.rostopic_csv import read_descriptions

            desc = read_descriptions(descriptions)
        from cutlab.ingest.tf import parse_frames

        options = IngestOptions(topic_map=tmap, descriptions=desc, object_name=object_name,
                                tf_frames=parse_frames(tf) if tf is not None else None, aux_topics=aux_map,
                                force_only=force_only)
        with TrialStore(_home(ctx)) as store, progress_bars(ctx) as tick:
            def rejected(result) -> None:
                if result.status == "rejected":
                    stderr.print(f"rejected {result.path}: {result.reason}", markup=False)
                elif result.status == "ignored":
                    stderr.print(f"ignored {result.path}: {result.reason}", markup=False)
                elif result.warning:
                    stderr.print(f"warning: {result.path}: {result.warning}", markup=False)

            summary = ingest(store, paths, options, tick, rejected)
    except CutlabError as exc:
        fail(ctx, exc)
    counts = summary.counts()
    out = {**counts, "files": [r.to_dict() for r in summary.results]}
    flagged = sum(1 for r in summary.results if r.warning)
    human = (f"{counts['added']} added, {counts['duplicate']} already stored, "
             f"{counts['rejected']} rejected" + (f", {flagged} flagged" if flagged else "")
             + (f", {counts['ignored']} ignored" if counts["ignored"] else ""))
    emit(ctx, out, human)
    if summary.rejected:
        raise typer.Exit(code=2)
    if summary.stored_nothing:  # files, but none of them a recording: say so, and fail
        stderr.print(f"error: nothing to ingest in {', '.join(map(str, paths))}: no file there is a "
                     "recording", markup=False)
        raise typer.Exit(code=2)


def _row_line(r) -> str:
    return (f"{r.id[:12]}  {r.object:<12} {r.source:<5} {r.controller:<8} {r.duration_s:8.2f} s "
            f"{r.samples:7d}  {r.format:<13} {r.source_name}")


@trials_app.command("list")
def trials_list(
    ctx: typer.Context,
    object_name: Annotated[str | None, typer.Option("--object", help="Comma-separated classes.")] = None,
    source: Annotated[str | None, typer.Option("--source", help="sim or real.")] = None,
    controller: Annotated[str | None, typer.Option(
        "--controller", help="Only trials of this controller (fixed, mpc, reference, unknown, ...).")] = None,
) -> None:
    """List stored trials, filtered by object, source and controller."""
    from cutlab.store.trials import TrialStore

    try:
        with TrialStore(_store_home(ctx), read_only=True) as store:
            rows = store.catalog.trials(list(csv_items(object_name)) or None, source, controller)
    except CutlabError as exc:
        fail(ctx, exc)
    header = (f"{'id':<12}  {'object':<12} {'src':<5} {'ctrl':<8} {'duration':>10} {'samples':>7}  "
              f"{'format':<13} source")
    emit(ctx, {"trials": [r.to_dict() for r in rows]},
         "\n".join([header, *(_row_line(r) for r in rows), f"{len(rows)} trials"]))


@trials_app.command("show")
def trials_show(ctx: typer.Context, trial: Annotated[str, typer.Argument(help="Id or id prefix.")]) -> None:
    """Show a trial's metadata, topics, rates and outcome."""
    from cutlab.store.trials import show_trial

    try:
        view = show_trial(_home(ctx), trial)
    except CutlabError as exc:
        fail(ctx, exc)
    row, log = view.row, view.log
    series = {role: {"samples": len(s), "rate_hz": round(s.rate_hz, 3),
                     "span_s": round(s.duration_s, 3)} for role, s in log.series.items()}
    extra = {f"{kind}/{name}": {"samples": len(s), "rate_hz": round(s.rate_hz, 3)}
             for kind, group in (("sim", log.sim), ("aux", log.aux)) for name, s in group.items()}
    out = {**row.to_dict(), "path": str(view.path), "topics": series, "extra": extra,
           "attachments": sorted(log.attachments), "metadata": log.metadata, "force_only": log.force_only}
    lines = [f"trial {row.id}", f"  object {row.object}, source {row.source}, controller "
             f"{row.controller} {json.dumps(row.params)}",
             f"  {row.duration_s:.2f} s, {row.samples} samples, format {row.format}, from "
             f"{row.source_name}"]
    if log.force_only:
        lines.append("  force only: no pose recorded (viewable; commands that need positions refuse it)")
    lines.append("  topics:")
    w = max([16, *(len(k) for k in series), *(len(k) for k in extra)])
    lines += [f"    {k:<{w}} {v['samples']:7d} samples at {v['rate_hz']:.1f} Hz" for k, v in series.items()]
    lines += [f"    {k:<{w}} {v['samples']:7d} samples" for k, v in extra.items()]
    if log.info.outcome:
        o = log.info.outcome
        lines.append(f"  outcome {o.get('outcome')}, {o.get('cutting_rate_mm_s', 0):.2f} mm/s, "
                     f"peak {o.get('peak_force_n', 0):.2f} N")
    emit(ctx, out, "\n".join(lines))


@trials_app.command("relabel")
def trials_relabel(
    ctx: typer.Context,
    trial: Annotated[str, typer.Argument(help="Id or id prefix.")],
    object_name: Annotated[str, typer.Option("--object", help="The trial's correct object class.")],
) -> None:
    """Correct a trial's object class; dataset versions made before keep the label they had."""
    from cutlab.store.labels import relabel
    from cutlab.store.trials import TrialStore

    try:
        with TrialStore(_store_home(ctx)) as store:
            done = relabel(store, trial, object_name)
    except CutlabError as exc:
        fail(ctx, exc)
    if not done.changed:
        human = f"trial {done.trial_id[:12]} is already '{done.object}'"
    else:
        human = f"trial {done.trial_id[:12]}: '{done.previous}' -> '{done.object}'"
        if done.versions_keeping:
            verb = "keeps" if len(done.versions_keeping) == 1 else "keep"
            human += (f"; {', '.join(done.versions_keeping)} {verb} '{done.previous}' "
                      "(`cutlab dataset create` makes a version with the new label)")
    emit(ctx, done, human)


@trials_app.command("rebuild-catalog")
def trials_rebuild_catalog(ctx: typer.Context) -> None:
    """Rebuild a corrupt or lost catalog from the stored trials, labels.jsonl and each version.json
    (the old catalog is kept beside it)."""
    from cutlab.store.rebuild import rebuild_catalog

    try:
        home = _home(ctx)
        with progress_bars(ctx) as tick:
            result = rebuild_catalog(home, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    lines = [f"rebuilt {result.catalog}: {result.trials} trials, {result.relabelled} relabelled, "
             f"{len(result.versions)} dataset versions ({', '.join(result.versions) or 'none'})"]
    if result.moved_aside:  # the catalog and its SQLite -wal/-shm files, renamed together
        main, *rest = result.moved_aside
        extra = [Path(p).name.split(".aside-")[0].rsplit("-", 1)[-1] for p in rest]
        lines.append(f"set the old catalog aside as {main}" + (f" (with its {', '.join(extra)} files beside "
                     "it)" if extra else "") + "; delete them once the rebuilt catalog serves you")
    lines += [f"damaged, left out: {p}" for p in result.damaged]
    lines += [f"version left out: {v}" for v in result.versions_left_out]
    emit(ctx, result, "\n".join(lines))
    if result.damaged or result.versions_left_out:
        raise typer.Exit(code=1)


@trials_app.command("verify")
def trials_verify(ctx: typer.Context) -> None:
    """Re-hash every stored trial and report any mismatch (exit 1 if the store is damaged)."""
    from cutlab.store.trials import TrialStore

    try:
        with TrialStore(_store_home(ctx), read_only=True) as store:
            report = store.verify()
    except CutlabError as exc:
        fail(ctx, exc)
    lines = [f"{report['ok']} of {report['trials']} trials verified"]
    for key in ("mismatched", "missing", "versions_with_unknown_trials"):
        for t in report[key]:
            lines.append(f"{key.replace('_', ' ')}: {t}")
    if report["uncatalogued_files"]:
        lines.append(f"{len(report['uncatalogued_files'])} stored files not in the catalog "
                     "(an interrupted ingest; ingesting the same input again adopts them)")
    emit(ctx, report, "\n".join(lines))
    if not report["healthy"]:
        raise typer.Exit(code=1)


@dataset_app.command("create")
def dataset_create(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="Dataset name (a new version NAME@vK is made).")],
    object_name: Annotated[str | None, typer.Option("--object", help="Comma-separated classes.")] = None,
    source: Annotated[str | None, typer.Option("--source", help="sim or real.")] = None,
    trials: Annotated[str | None, typer.Option("--trials", help="Comma-separated trial ids.")] = None,
    base: Annotated[str | None, typer.Option("--from", help="Start from this version's trials.")] = None,
    exclude: Annotated[str | None, typer.Option("--exclude", help="Trial ids to leave out.")] = None,
    add: Annotated[str | None, typer.Option(
        "--add", help="Trial ids to add to what the other options select (e.g. --from NAME@vK --add IDS).")
    ] = None,
    include_unknown: Annotated[bool, typer.Option(
        "--include-unknown", help="Also take trials whose object is 'unknown' (left out by default).")
    ] = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Make a new version even if the latest one holds the same trials and labels.")
    ] = False,
) -> None:
    """Make an immutable version of the matching trials (all labelled ones without filters); the
    same selection as the latest version makes none (it says so) unless --force."""
    from cutlab.store.datasets import Selection, create_version
    from cutlab.store.trials import TrialStore

    try:
        sel = Selection(objects=csv_items(object_name), source=source, trial_refs=csv_items(trials),
                        base=base, exclude=csv_items(exclude), add=csv_items(add),
                        include_unknown=include_unknown)
        with TrialStore(_store_home(ctx)) as store:
            doc = create_version(store, name, sel, force=force)
    except CutlabError as exc:
        fail(ctx, exc)
    counts = f"{doc.n_trials} trials ({', '.join(f'{k} {v}' for k, v in doc.objects.items())})"
    emit(ctx, doc, f"created {doc.ref}: {counts}" if doc.created else
         f"{doc.ref} already holds these {counts} with these labels: no new version (--force makes one)")


@dataset_app.command("list")
def dataset_list(ctx: typer.Context) -> None:
    """List dataset versions."""
    from cutlab.store.trials import TrialStore

    try:
        with TrialStore(_store_home(ctx), read_only=True) as store:
            versions = store.catalog.versions()
    except CutlabError as exc:
        fail(ctx, exc)
    header = f"{'version':<24} {'trials':>12}  created"
    rows = [f"{v.ref:<24} {v.n_trials:5d} trials  {v.created_at}" for v in versions]
    lines = [header, *rows] if rows else []
    emit(ctx, {"versions": versions}, "\n".join(lines) or "no datasets yet")


@dataset_app.command("show")
def dataset_show(ctx: typer.Context, ref: Annotated[str, typer.Argument(help="NAME or NAME@vK.")]) -> None:
    """Show a version: its trials per object and source, and its selection."""
    from cutlab.store.datasets import describe_version
    from cutlab.store.trials import TrialStore

    try:
        with TrialStore(_store_home(ctx), read_only=True) as store:
            doc = describe_version(store, ref)
    except CutlabError as exc:
        fail(ctx, exc)
    lines = [f"{doc.ref}: {doc.n_trials} trials, {doc.samples} samples, "
             f"{doc.duration_s:.1f} s, created {doc.created_at}",
             "  objects: " + ", ".join(f"{k} {v}" for k, v in doc.objects.items()),
             "  sources: " + ", ".join(f"{k} {v}" for k, v in doc.sources.items()),
             f"  selection: {json.dumps(doc.filters)}"]
    emit(ctx, doc, "\n".join(lines))
