"""Health checks of the environment and the store, as data: each :class:`Check` says what is wrong
and what to do about it.

Everything here only looks: no folder is created, nothing in the store is changed or cleaned (the
store's own opening deletes dead temporaries, so the store is inspected without it). The store's
checks reuse :meth:`cutlab.store.trials.TrialStore.verify`, which hashes every trial (O(store size)).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import platform
import re
import shlex
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cutlab.atomic import pid_alive
from cutlab.errors import InputError
from cutlab.paths import Home, is_trial_id
from cutlab.store.catalog import SCHEMA_VERSION, Catalog
from cutlab.store.trials import TrialStore

OK, WARN, FAIL = "ok", "warn", "fail"

#: Distributions checked against cutlab's requirements, and the module each one installs.
PACKAGES: dict[str, str] = {
    "torch": "torch", "mujoco": "mujoco", "rerun-sdk": "rerun", "mcap": "mcap",
    "mcap-ros2-support": "mcap_ros2", "numpy": "numpy", "pandas": "pandas", "pyarrow": "pyarrow",
    "typer": "typer",
}
_PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
_REQ_RE = re.compile(r"^\s*(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:\[[^\]]*\])?\s*\(?(?P<spec>[^);]*)\)?")
_LISTED = 3  # problems named one by one in a fix; the rest are counted


@dataclass(frozen=True)
class Check:
    """One check's outcome; ``fix`` says what to do (empty when ``status`` is ``ok``)."""

    name: str
    status: str  # ok | warn | fail
    detail: str
    fix: str = ""

    def to_dict(self) -> dict[str, str]:
        return asdict(self)


def run_checks(home: Path, *, store: bool = True, min_free_gb: float = 2.0) -> list[Check]:
    """Every check, in a fixed order: Python, packages, rerun viewer, MuJoCo, home, store, runs.

    ``store=False`` skips the store's checks (the trial hashes are O(store size)).
    """
    root = Path(home)
    checks = [check_python(), *check_packages(), check_rerun_cli(), check_mujoco()]
    checks += check_home(root, min_free_gb)
    checks += check_store(Home(root)) if store else [Check("store", OK, "skipped (--no-store)")]
    checks.append(check_runs(Home(root)))
    return checks


def failed(checks: list[Check]) -> bool:
    return any(c.status == FAIL for c in checks)


# -- versions ------------------------------------------------------------------------------------


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _cutlab_metadata() -> tuple[list[str], str]:
    """(requirement lines, Requires-Python) of the installed cutlab, else of the source tree's
    pyproject.toml."""
    try:
        meta = importlib.metadata.metadata("cutlab")
        return importlib.metadata.requires("cutlab") or [], meta.get("Requires-Python") or ""
    except importlib.metadata.PackageNotFoundError:
        pass
    try:
        project = tomllib.loads(_PYPROJECT.read_text(encoding="utf-8")).get("project", {})
    except (OSError, tomllib.TOMLDecodeError):
        return [], ""
    return list(project.get("dependencies", [])), str(project.get("requires-python", ""))


def requirements() -> dict[str, str]:
    """cutlab's runtime requirements: normalised distribution name -> specifier (``">=3.2,<5"``)."""
    out: dict[str, str] = {}
    for line in _cutlab_metadata()[0]:
        _, _, marker = line.partition(";")
        m = _REQ_RE.match(line)
        if m and "extra" not in marker:
            out[_norm(m["name"])] = _lower_first(m["spec"])
    return out


def _lower_first(spec: str) -> str:
    """``"<5, >=3.2"`` (the metadata's order) as ``">=3.2,<5"``."""
    return ",".join(sorted(filter(None, spec.replace(" ", "").split(",")), key=lambda c: c[0] == "<"))


def _release(version: str) -> tuple[int, ...]:
    m = re.match(r"\s*v?(\d+(?:\.\d+)*)", version)
    return tuple(int(x) for x in m[1].split(".")) if m else ()


def _pad(a: tuple[int, ...], n: int) -> tuple[int, ...]:
    return a + (0,) * (n - len(a))


def simple_satisfies(version: str, spec: str) -> bool:
    """``version`` against a PEP 440 specifier, comparing release numbers only (the fallback when
    ``packaging`` is not installed; pre-releases and local labels are ignored)."""
    have = _release(version)
    for clause in filter(None, (c.strip() for c in spec.split(","))):
        m = re.match(r"(~=|===|==|!=|<=|>=|<|>)\s*(\S+)$", clause)
        if not m:
            return False
        op, target = m.groups()
        if op in ("==", "!=") and target.endswith(".*"):
            want = _release(target[:-2])
            equal = have[: len(want)] == want
            if equal != (op == "=="):
                return False
            continue
        want = _release(target)
        n = max(len(have), len(want))
        a, b = _pad(have, n), _pad(want, n)
        ok = {"==": a == b, "===": a == b, "!=": a != b, "<=": a <= b, ">=": a >= b, "<": a < b,
              ">": a > b, "~=": a >= b and have[: len(want) - 1] == want[:-1]}[op]
        if not ok:
            return False
    return True


def satisfies(version: str, spec: str) -> bool:
    """Whether an installed ``version`` meets ``spec`` (``packaging`` when importable)."""
    try:
        from packaging.specifiers import InvalidSpecifier, SpecifierSet
        from packaging.version import InvalidVersion, Version
    except ImportError:
        return simple_satisfies(version, spec)
    try:
        return SpecifierSet(spec).contains(Version(version), prereleases=True)
    except (InvalidSpecifier, InvalidVersion):
        return simple_satisfies(version, spec)


def check_python() -> Check:
    spec = _lower_first(_cutlab_metadata()[1]) or ">=3.10"
    have = platform.python_version()
    if satisfies(have, spec):
        return Check("python", OK, f"{have} ({sys.executable}; cutlab needs {spec})")
    return Check("python", FAIL, f"{have}, cutlab needs {spec}",
                 f"make a virtual environment with a Python {spec} and install cutlab in it")


def _torch_build(torch: Any) -> str:
    if getattr(torch.version, "cuda", None):
        gpu = "GPU available" if torch.cuda.is_available() else "no GPU visible"
        build = f"CUDA {torch.version.cuda} build ({gpu})"
    elif getattr(torch.version, "hip", None):
        build = f"ROCm {torch.version.hip} build"
    else:
        build = "CPU build"
    return f"{build}, {torch.get_num_threads()} threads"


def check_package(dist: str, module: str, spec: str) -> Check:
    """One distribution: installed, in range, importable (torch and rerun say more)."""
    need = f"'{dist}{spec}'" if spec else dist
    try:
        have = importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return Check(dist, FAIL, "not installed", f"pip install {need}")
    if spec and not satisfies(have, spec):
        return Check(dist, FAIL, f"{have} installed, cutlab needs {dist}{spec}", f"pip install {need}")
    try:
        mod = importlib.import_module(module)
    except Exception as exc:
        return Check(dist, FAIL, f"{have} installed but `import {module}` fails: "
                                 f"{type(exc).__name__}: {exc}", f"pip install --force-reinstall {need}")
    detail = f"{have}" + (f" (cutlab needs {spec})" if spec else "")
    if dist == "torch":
        detail += f"; {_torch_build(mod)}"
    elif dist == "rerun-sdk":
        imported = str(getattr(mod, "__version__", ""))
        if imported != have:
            return Check(dist, FAIL, f"`import rerun` gives {imported or 'no version'} but rerun-sdk "
                                     f"{have} is installed",
                         f"pip install --force-reinstall rerun-sdk=={have}")
    return Check(dist, OK, detail)


def check_packages() -> list[Check]:
    reqs = requirements()
    return [check_package(dist, module, reqs.get(_norm(dist), "")) for dist, module in PACKAGES.items()]


def check_rerun_cli() -> Check:
    """The viewer that rerun-sdk bundles: next to this Python (or on PATH), of the SDK's version."""
    try:
        sdk = importlib.metadata.version("rerun-sdk")
    except importlib.metadata.PackageNotFoundError:
        return Check("rerun-cli", FAIL, "rerun-sdk is not installed, so neither is its viewer",
                     f"pip install 'rerun-sdk{requirements().get('rerun-sdk', '')}'")
    fix = (f"pip install --force-reinstall rerun-sdk=={sdk} (puts the matching viewer next to "
           f"{sys.executable})")
    exe_name = "rerun.exe" if os.name == "nt" else "rerun"
    beside = Path(sys.executable).with_name(exe_name)
    exe = str(beside) if beside.exists() else shutil.which("rerun")
    if exe is None:
        return Check("rerun-cli", FAIL, f"no `rerun` executable next to {sys.executable} or on PATH", fix)
    try:
        proc = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return Check("rerun-cli", FAIL, f"`{exe} --version` failed: {exc}", fix)
    m = re.search(r"\b(\d+\.\d+\.\d+[^\s,)]*)", proc.stdout)
    if proc.returncode != 0 or m is None:
        said = (proc.stderr or proc.stdout).strip().splitlines()
        return Check("rerun-cli", FAIL, f"`{exe} --version` exited {proc.returncode}"
                                        + (f": {said[-1]}" if said else ""), fix)
    if m[1] != sdk:
        return Check("rerun-cli", FAIL, f"{exe} is rerun {m[1]}, the SDK is {sdk}", fix)
    return Check("rerun-cli", OK, f"{exe} {m[1]} (matches the SDK)")


# A ball in free fall: after 0.1 s it has dropped g t^2 / 2 = 49 mm (semi-implicit Euler: 50 mm).
_FALLING_BALL = """<mujoco><option timestep="0.002"/><worldbody><body pos="0 0 1"><freejoint/>
<geom type="sphere" size="0.05" mass="1"/></body></worldbody></mujoco>"""


def check_mujoco() -> Check:
    """MuJoCo builds and steps a model without a display."""
    gl = os.environ.get("MUJOCO_GL")
    fix = ("MuJoCo must run without a display: set MUJOCO_GL=egl (with a GPU) or MUJOCO_GL=osmesa "
           "(apt-get install libosmesa6), unset DISPLAY if it points at no server, or reinstall: "
           "pip install --force-reinstall mujoco")
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string(_FALLING_BALL)
        data = mujoco.MjData(model)
        for _ in range(50):
            mujoco.mj_step(model, data)
        z = float(data.qpos[2])
    except Exception as exc:
        return Check("mujoco-headless", FAIL, f"building and stepping a model failed: "
                                              f"{type(exc).__name__}: {exc} (MUJOCO_GL={gl or 'unset'})", fix)
    expected = 1.0 - 0.5 * 9.81 * 0.1**2
    if abs(z - expected) > 2e-3:
        return Check("mujoco-headless", FAIL, f"a ball in free fall is at z = {z:.4f} m after 0.1 s, "
                                              f"expected {expected:.4f} m", fix)
    return Check("mujoco-headless", OK, f"stepped a falling ball for 0.1 s: z = {z:.3f} m as expected "
                                        f"(MUJOCO_GL={gl or 'unset'})")


# -- the home ------------------------------------------------------------------------------------


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_home(root: Path, min_free_gb: float) -> list[Check]:
    """The home exists (or can be made), is writable and has room."""
    where = root.absolute()
    other = "or pass another --home"
    if root.exists() and not root.is_dir():
        return [Check("home", FAIL, f"{where} is a file, not a folder", f"move it away {other}")]
    if root.is_dir():
        checks, target = [Check("home", OK, str(where))], root
    else:
        target = _existing_ancestor(root)
        if os.access(target, os.W_OK | os.X_OK):
            checks = [Check("home", OK, f"{where} does not exist yet; cutlab creates it in {target}")]
        else:
            checks = [Check("home", FAIL, f"{where} does not exist and {target} is not writable",
                            f"mkdir -p {shlex.quote(str(where))} as a user who may, {other}")]
    try:
        fd, probe = tempfile.mkstemp(prefix=".cutlab-doctor-", dir=target)
        os.close(fd)
        os.unlink(probe)
        checks.append(Check("home-writable", OK, f"created and deleted a file in {target.absolute()}"))
    except OSError as exc:
        checks.append(Check("home-writable", FAIL, f"cannot write in {target.absolute()}: "
                                                   f"{exc.strerror or exc}",
                            f"chmod u+w {shlex.quote(str(target.absolute()))} {other}"))
    usage = shutil.disk_usage(target)
    free, total = usage.free / 1e9, usage.total / 1e9
    if free < min_free_gb:
        checks.append(Check("free-disk", WARN, f"{free:.1f} GB free of {total:.1f} GB, below "
                                               f"{min_free_gb:g} GB",
                            "free space on that disk (old runs/ and reports/ under the home can be "
                            f"archived elsewhere) {other} on a larger disk"))
    else:
        checks.append(Check("free-disk", OK, f"{free:.1f} GB free of {total:.1f} GB"))
    return checks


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
        return [Check("store", OK, f"no store yet ({home.catalog} does not exist)")]
    catalog = check_catalog(home)
    if catalog.status == FAIL:
        return [catalog, check_scratch(home)]
    return [catalog, *check_trials(home), check_scratch(home)]


def check_catalog(home: Home) -> Check:
    """SQLite's own ``PRAGMA integrity_check`` on a read-only connection, and the schema version."""
    rebuild = (f"move {home.catalog} aside (keep the copy) and rebuild the trial list from the stored "
               f"files: `{_cli(home)} ingest {shlex.quote(str(home.trials))}` (dataset versions and "
               "source names are not recovered)")
    try:
        con = sqlite3.connect(home.catalog.resolve().as_uri() + "?mode=ro", uri=True, timeout=30)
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


class _LookingStore(TrialStore):
    """A :class:`TrialStore` on an open catalog, without the side effects of opening one (making the
    scratch folder, deleting dead temporaries): doctor reports those instead."""

    def __init__(self, home: Home, catalog: Catalog):
        self.home = home
        self.catalog = catalog


def check_trials(home: Home) -> list[Check]:
    """``TrialStore.verify``: every catalogued file present with its sha256; files it doesn't know."""
    try:
        with Catalog(home.catalog) as catalog:
            report = _LookingStore(home, catalog).verify()
            names = {r.id: r.source_name for r in catalog.trials()}
    except sqlite3.Error as exc:
        return [Check("store-trials", FAIL, f"{home.catalog} cannot be opened: {exc}",
                      f"make {home.datasets} writable for this user (sqlite writes its journal beside "
                      "the catalog)")]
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
        from cutlab.model.train import read_run
    except Exception as exc:
        return Check("runs", WARN, f"cannot read runs: {type(exc).__name__}: {exc}",
                     "fix the torch check above first")
    counts: dict[str, int] = {}
    stopped, unsure, corrupt = [], [], []
    for d in sorted(p for p in home.runs.iterdir() if (p / "run.json").is_file()):
        try:
            doc = read_run(d)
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
