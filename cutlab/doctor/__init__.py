"""Health checks of the environment and the store, as data: each :class:`Check` says what is wrong
and what to do about it.

Everything here only looks: no folder is created, nothing in the store is changed or cleaned (the
store is opened with ``TrialStore(home, read_only=True)``, which makes no scratch folder and
deletes no dead temporaries). The store's checks reuse :meth:`cutlab.store.trials.TrialStore.verify`,
which hashes every trial (O(store size)).

:mod:`cutlab.doctor.environment` checks Python, the packages (against the ranges that
:mod:`cutlab.doctor.requirements` reads), the rerun viewer, MuJoCo and the home;
:mod:`cutlab.doctor.store` the catalog, the trials, stray files, the scratch folder and the runs.
"""

from __future__ import annotations

from pathlib import Path

from cutlab.doctor.check import FAIL, OK, WARN, Check
from cutlab.doctor.environment import (
    PACKAGES,
    check_home,
    check_mujoco,
    check_package,
    check_packages,
    check_python,
    check_rerun_cli,
    requirements,
    satisfies,
)
from cutlab.doctor.store import (
    check_catalog,
    check_orphans,
    check_runs,
    check_scratch,
    check_store,
    check_trials,
)
from cutlab.paths import Home

__all__ = [
    "FAIL", "OK", "PACKAGES", "WARN", "Check", "check_catalog", "check_home", "check_mujoco",
    "check_orphans", "check_package", "check_packages", "check_python", "check_rerun_cli", "check_runs",
    "check_scratch", "check_store", "check_trials", "failed", "requirements", "run_checks", "satisfies",
]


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
