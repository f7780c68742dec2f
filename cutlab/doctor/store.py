"""Checks of the store and the runs under a home: the catalog's integrity and schema, every trial's
hash, files the catalog lacks, leftover temporaries in the scratch folder, and training runs left
interrupted. Nothing is changed: each problem comes with the command that fixes it."""

from __future__ import annotations

import os
import platform
import shlex
import sqlite3
from pathlib import Path

from cutlab.atomic import dead_temporaries, pid_alive
from cutlab.doctor.check import FAIL, OK, WARN, Check
from cutlab.errors import CutlabError, InputError
from cutlab.paths import Home, is_trial_id
from cutlab.store.catalog import SCHEMA_VERSION
from cutlab.store.trials import TrialStore

_LISTED = 3  # problems named one by one in a fix; the rest are counted


# -- the store -----------------------------------------------------------------------------------


def _cli(home: Home) -> str:
    """The command prefix that reaches this home."""
    return "cutlab" if home.root == Path(".") else f"cutlab --home {shlex.quote(str(home.root))}"


def _n(count: int, word: str) -> str:
    return f"{count} {word}{'s' * (count != 1)}"


def _some(items: list[str]) -> str:
    shown = ", ".join(items[:_LISTED])
    return shown + (f" and {len(items) - _LISTED} more" if len(items) > _LISTED else "")


def check_store(home: Home) -> list[Check]:
    """Catalog integrity, every trial's hash, orphan files and leftover temporaries."""
    if not home.catalog.exists():
        return [Check("store", OK, f"no store yet ({home.catalog} does not exist)"), check_reports(home)]
    catalog = check_catalog(home)
    if catalog.status == FAIL:
        return [catalog, check_preprocessings(home), check_scratch(home), check_reports(home)]
    return [catalog, *check_trials(home), check_preprocessings(home), check_scratch(home),
            check_reports(home), *check_labels(home)]


def check_labels(home: Home) -> list[Check]:
    """A torn last line of labels.jsonl (a relabel cut short): said, never silently skipped."""
    from cutlab.store.labels import torn_tail

    tail = torn_tail(home.labels)
    if not tail:
        return []
    return [Check("labels", WARN, f"{home.labels} ends in a torn line ({len(tail)} bytes, a relabel cut "
                  "short before it reached the catalog)", "nothing to do: the next `cutlab trials relabel` "
                  "sets it aside into labels.jsonl.torn; rebuild-catalog skips it")]


def check_reports(home: Home) -> Check:
    """Temporaries under ``reports/`` (campaigns, tuning) whose writer was killed."""
    left = dead_temporaries(home.reports, recursive=True)
    if not left:
        return Check("reports-scratch", OK, f"no leftover temporaries under {home.reports}")
    size = sum(p.stat().st_size for p in left) / 1e6
    what = "temporaries" if len(left) != 1 else "temporary"
    return Check("reports-scratch", WARN,
                 f"{len(left)} leftover {what} ({size:.1f} MB) of killed evaluations under {home.reports}: "
                 + _some([str(p.relative_to(home.reports)) for p in left]),
                 "the next `cutlab eval` of the same campaign deletes its own and redoes those trials; or "
                 "delete them: " + " ".join(shlex.quote(str(p)) for p in left[:_LISTED])
                 + (" ..." if len(left) > _LISTED else ""))


def check_preprocessings(home: Home) -> Check:
    """Every preprocessing folder's shards and stats.json against its manifest's hashes."""
    from cutlab.preprocess.manifest import Manifest, verify_preprocessing

    folders = sorted(p for p in home.datasets.glob("*/v*/pre-*") if Manifest.exists_in(p))
    damaged = []
    for folder in folders:
        try:
            verify_preprocessing(folder, cached=False)
        except InputError as exc:
            damaged.append(str(exc).split(";")[0])
    n = _n(len(folders), "preprocessing")
    if not damaged:
        return Check("store-blocks", OK, f"{n}: every shard matches its manifest")
    return Check("store-blocks", FAIL, f"{len(damaged)} of {n} damaged: " + _some(damaged),
                 "run `cutlab preprocess NAME@vK` with the same options: it moves a damaged folder aside "
                 "(kept) and rebuilds it")


def check_catalog(home: Home) -> Check:
    """SQLite's own ``PRAGMA integrity_check`` on a read-only connection, and the schema version."""
    rebuild = (f"`{_cli(home)} trials rebuild-catalog` rebuilds it from the stored files, labels.jsonl "
               "and each version.json (dataset versions included; the old catalog is kept beside it)")
    try:
        # immutable: a catalog in a read-only folder, whose WAL index SQLite cannot create, still
        # reads (no process can be writing to it there).
        query = "?mode=ro" if os.access(home.catalog.parent, os.W_OK) else "?mode=ro&immutable=1"
        con = sqlite3.connect(home.catalog.resolve().as_uri() + query, uri=True, timeout=30)
        try:
            problems = [r[0] for r in con.execute("PRAGMA integrity_check").fetchall() if r[0] != "ok"]
            version = con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            n = con.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error as exc:
        return Check("store-catalog", FAIL, f"{home.catalog} cannot be read: {exc}", rebuild)
    if problems:
        return Check("store-catalog", FAIL, f"{home.catalog}: integrity check found {len(problems)} "
                                            f"problem(s): {problems[0]}", rebuild)
    if version is None or int(version[0]) > SCHEMA_VERSION:
        return Check("store-catalog", FAIL, f"{home.catalog}: schema version "
                                            f"{version[0] if version else 'missing'}, this cutlab reads "
                                            f"{SCHEMA_VERSION}", "upgrade cutlab (pip install -U cutlab)")
    return Check("store-catalog", OK, f"{home.catalog}: integrity ok, schema v{version[0]}, {_n(n, 'trial')}")


def check_trials(home: Home) -> list[Check]:
    """``TrialStore.verify``: every catalogued file present with its sha256; files it doesn't know."""
    try:
        with TrialStore(home, read_only=True) as store:
            report = store.verify()
            names = {r.id: r.source_name for r in store.catalog.trials()}
    except (sqlite3.Error, CutlabError) as exc:
        return [Check("store-trials", FAIL, f"{home.catalog} cannot be opened: {exc}",
                      "see store-catalog")]
    fixes = []
    damaged, missing = report["mismatched"], report["missing"]
    unknown = report["versions_with_unknown_trials"]
    ingest = f"`{_cli(home)} ingest`"
    if damaged:
        fixes.append(f"delete the damaged file(s) and ingest their sources again ({ingest}): "
                     + _some([f"{home.trial_path(t)} (trial {t[:12]}, from {names.get(t, '?')})"
                              for t in damaged]))
    if missing:
        fixes.append(f"ingest the sources of the missing trial(s) again ({ingest}): "
                     + _some([f"{names.get(t, '?')} (trial {t[:12]})" for t in missing]))
    if unknown:
        fixes.append("dataset versions name trials the catalog lacks (" + _some([t[:12] for t in unknown])
                     + "): the catalog was replaced by an older copy; restore the matching one")
    detail = f"{report['ok']} of {report['trials']} trials verified (sha256)"
    if damaged or missing or unknown:
        counts = [(len(damaged), "damaged"), (len(missing), "missing"),
                  (len(unknown), "named by dataset versions but not catalogued")]
        detail += ": " + ", ".join(f"{n} {what}" for n, what in counts if n)
        fix = "; ".join(fixes)
        if max(n for n, _ in counts) > _LISTED:
            fix += f" (`{_cli(home)} trials verify` lists all)"
        checks = [Check("store-trials", FAIL, detail, fix)]
    else:
        checks = [Check("store-trials", OK, detail)]
    return [*checks, check_orphans(home, report["uncatalogued_files"])]


def check_orphans(home: Home, uncatalogued: list[str]) -> Check:
    """Whole trial files the catalog lacks (an interrupted ingest) and files that are no trial."""
    stray = [home.trial_path(t) for t in uncatalogued]
    other = sorted(str(p) for p in home.trials.rglob("*")
                   if p.is_file() and home.tmp not in p.parents
                   and not (is_trial_id(p.stem) and p.suffix == ".mcap" and p.parent.name == p.stem[:2]))
    if not stray and not other:
        return Check("store-orphans", OK, f"every file in {home.trials} is a catalogued trial")
    parts, fixes = [], []
    if stray:
        parts.append(f"{len(stray)} trial file(s) not in the catalog (an interrupted ingest)")
        target = " ".join(shlex.quote(str(p)) for p in stray) if len(stray) <= _LISTED else str(home.trials)
        fixes.append(f"catalog them with `{_cli(home)} ingest {target}`, or delete them")
    if other:
        parts.append(f"{len(other)} file(s) that are no trial: {_some(other)}")
        fixes.append("move those away (the store only holds <aa>/<sha256>.mcap files)")
    return Check("store-orphans", WARN, f"{'; '.join(parts)} in {home.trials}", "; ".join(fixes))


def _scratch_pid(name: str) -> int | None:
    """The writer's pid in a scratch name ``tmp-<pid>-<stem>.part`` (see ``TrialStore.scratch``)."""
    try:
        return int(name.split("-", 2)[1]) if name.endswith(".part") else None
    except (IndexError, ValueError):
        return None


def check_scratch(home: Home) -> Check:
    """Temporaries in ``datasets/trials/.tmp`` whose writer is gone."""
    if not home.tmp.is_dir():
        return Check("store-scratch", OK, f"no scratch folder ({home.tmp})")
    files = sorted(home.tmp.iterdir())
    live = [p for p in files if (pid := _scratch_pid(p.name)) is not None and pid_alive(pid)]
    left = [p for p in files if p not in live]
    if not left:
        return Check("store-scratch", OK, f"no leftover temporaries in {home.tmp}"
                                          + (f" ({len(live)} of running cutlab processes)" if live else ""))
    size = sum(p.stat().st_size for p in left if p.is_file()) / 1e6
    what = "temporaries" if len(left) != 1 else "temporary"
    return Check("store-scratch", WARN, f"{len(left)} leftover {what} ({size:.1f} MB) in {home.tmp}",
                 f"safe to delete when no cutlab process runs: rm -r {shlex.quote(str(home.tmp))}/*")


# -- runs ----------------------------------------------------------------------------------------


def _resume(home: Home, runs: list[str]) -> str:
    if len(runs) == 1:
        return f"resume with `{_cli(home)} train --resume {runs[0]}`"
    return f"resume each with `{_cli(home)} train --resume RUN` (RUN: {_some(runs)})"


def check_runs(home: Home) -> Check:
    """Training runs left ``interrupted``, or ``running`` with no live process."""
    if not home.runs.is_dir():
        return Check("runs", OK, f"no runs yet ({home.runs})")
    try:
        from cutlab.documents import read_json
        from cutlab.model.runs import FORMAT, RunDoc
    except Exception as exc:
        return Check("runs", WARN, f"cannot read runs: {type(exc).__name__}: {exc}",
                     "fix the torch check above first")
    counts: dict[str, int] = {}
    stopped, unsure, corrupt = [], [], []
    for d in sorted(p for p in home.runs.iterdir() if RunDoc.exists_in(p)):
        # Only the status is looked at (not the whole typed document): doctor reports on runs that a
        # newer or damaged run.json would keep from loading.
        try:
            doc = read_json(RunDoc.path_in(d), RunDoc.FILE)
            if not isinstance(doc, dict) or doc.get("format") != FORMAT:
                raise InputError(f"{RunDoc.path_in(d)}: not a cutlab run.json of format {FORMAT}")
        except InputError as exc:
            corrupt.append(str(exc))
            continue
        status = str(doc.get("status"))
        counts[status] = counts.get(status, 0) + 1
        if status == "interrupted":
            stopped.append(d.name)
        elif status == "running" and doc.get("host") in (None, platform.node()):
            pid = doc.get("pid")
            if not isinstance(pid, int):
                unsure.append(d.name)
            elif not pid_alive(pid):
                stopped.append(d.name)
    detail = ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "none"
    if not (stopped or unsure or corrupt):
        return Check("runs", OK, f"{_n(sum(counts.values()), 'run')}: {detail}")
    parts, fixes = [], []
    if stopped:
        parts.append(f"interrupted: {_some(stopped)}")
        fixes.append(_resume(home, stopped))
    if unsure:
        parts.append(f"marked running, but run.json records no process to ask: {_some(unsure)}")
        fixes.append(f"if no `cutlab train` is running them, they were killed: {_resume(home, unsure)}")
    if corrupt:
        parts.append(f"unreadable: {_some(corrupt)}")
        fixes.append("move unreadable run folders out of runs/")
    return Check("runs", WARN, f"{_n(sum(counts.values()), 'run')} ({detail}); " + "; ".join(parts),
                 "; ".join(fixes))
