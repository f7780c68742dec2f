"""Checks of the environment: Python, cutlab's packages and their ranges, the rerun viewer, headless
MuJoCo, and the home folder (there, writable, room on its disk)."""

from __future__ import annotations

import errno
import importlib
import importlib.metadata
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from packaging.utils import canonicalize_name

from cutlab.doctor.check import FAIL, OK, WARN, Check
from cutlab.doctor.requirements import requirements, requires_python, satisfies

#: Distributions checked against cutlab's requirements, and the module each one installs.
PACKAGES: dict[str, str] = {
    "torch": "torch", "mujoco": "mujoco", "rerun-sdk": "rerun", "mcap": "mcap", "numpy": "numpy",
    "pandas": "pandas", "pyarrow": "pyarrow", "typer": "typer", "rosbags": "rosbags",
}
#: Optional distributions: reported when installed, a note (not a failure) when not.
OPTIONAL: dict[str, tuple[str, str]] = {
    "mcap-ros2-support": ("mcap_ros2", "the ROS 2 decoder the tests and benchmarks compare against"),
    "gymnasium": ("gymnasium", "cutlab.envs (the gym extra)"),
    "mlflow": ("mlflow", "--track mlflow (the track extra)"),
    "ray": ("ray", "--backend ray (the ray extra)"),
}


# -- versions ------------------------------------------------------------------------------------


def check_python() -> Check:
    spec = requires_python()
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
    out = [check_package(dist, module, reqs.get(canonicalize_name(dist), ""))
           for dist, module in PACKAGES.items()]
    for dist, (module, used_by) in OPTIONAL.items():
        try:
            importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out.append(Check(dist, OK, f"optional, not installed (for {used_by})"))
            continue
        out.append(check_package(dist, module, ""))
    return out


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
    broken = next((p for p in (root, *root.parents) if os.path.lexists(p) and not p.exists()), None)
    if broken is not None:  # a link to nothing, or links in a loop: nothing can be made there
        target = os.readlink(broken) if broken.is_symlink() else "?"
        return [Check("home", FAIL, f"{broken.absolute()} is a link that leads nowhere (to {target}: "
                                    "missing, or a loop of links)", f"point it at a folder {other}")]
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
        reader = ("the commands that only read (trials list/show/verify, dataset list/show, blocks show, "
                  "runs evaluate, view) work on it")
        if exc.errno == errno.EROFS:  # an archived or shared store: fine for reading
            checks.append(Check("home-writable", WARN, f"{target.absolute()} is on a read-only file system; "
                                                       f"{reader}",
                                "to write (ingest, train, eval), remount it read-write or copy the home "
                                "to a writable disk"))
        else:
            checks.append(Check("home-writable", FAIL, f"cannot write in {target.absolute()}: "
                                                       f"{exc.strerror or exc}; {reader}",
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
