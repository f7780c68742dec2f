"""The backends of :mod:`cutlab.parallel`: the process pool and Ray give the same results, a job's own
error comes back, a task whose worker dies is retried, and a campaign on Ray (killed, then resumed)
writes the same rows as one in a single process."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pandas as pd
import pytest

from cutlab.config import ConfigError
from cutlab.errors import InputError
from cutlab.eval.protocol import CampaignConfig
from cutlab.eval.tuning import TuningConfig
from cutlab.mpc.controller import MpcConfig
from cutlab.parallel import Backend, run_ordered, run_unordered
from cutlab.paths import Home
from cutlab.rig.config import RigConfig
from cutlab.workflows.campaign import run_campaign
from tests.eval.campaign_helpers import Killed, kill_after_trials, tiny_run

ray = pytest.importorskip("ray")

#: Columns that measure the machine, not the trial.
TIMING = ["wall_time_s", "mpc_latency_p50_ms", "mpc_latency_p99_ms"]


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray instance with 2 CPUs (what the tests may use), shut down after the module."""
    started = not ray.is_initialized()
    if started:
        # The workers import this module's job functions as pytest does: from the tests folder.
        here = Path(__file__).parent
        path = os.pathsep.join([str(here), str(here.parent), os.environ.get("PYTHONPATH", "")])
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield Backend("ray")
    if started:
        ray.shutdown()


def _square(x: int, offset: int = 0) -> int:
    return x * x + offset


def _refuse(x: int) -> int:
    if x == 3:
        raise InputError(f"item {x}: refused")
    return x


def _die_once(marker: str) -> int:
    """Kill this worker process the first time (as a lost node would), return its pid after."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os._exit(1)
    return os.getpid()


def test_backend_options_are_checked():
    with pytest.raises(ConfigError, match="backend"):
        Backend("dask")
    with pytest.raises(ConfigError, match="address"):
        Backend("process", address="auto")
    with pytest.raises(ConfigError, match="workers"):
        Backend(workers=-1)
    assert Backend(workers=4).processes(2) == 2 and Backend(workers=1).processes(10) == 1


@pytest.mark.parametrize("backend", [Backend(workers=1), Backend(workers=2)])
def test_process_backend_maps_with_a_shared_argument(backend):
    assert run_ordered(_square, list(range(7)), backend, shared=5) == [x * x + 5 for x in range(7)]
    done = dict(run_unordered(_square, [4, 5], backend))
    assert done == {0: 16, 1: 25}
    with pytest.raises(InputError, match="item 3: refused"):
        run_ordered(_refuse, list(range(5)), backend)


def test_ray_backend_maps_like_the_pool_and_raises_the_jobs_own_error(local_ray):
    items = list(range(9))
    assert run_ordered(_square, items, local_ray, shared=5) == run_ordered(_square, items, Backend(workers=1),
                                                                           shared=5)
    with pytest.raises(InputError, match="item 3: refused") as info:
        run_ordered(_refuse, list(range(5)), local_ray)
    assert type(info.value) is InputError  # not Ray's wrapper: the CLI reports it as bad input


def test_ray_retries_a_task_whose_worker_died(local_ray, tmp_path):
    marker = tmp_path / "died"
    [pid] = run_ordered(_die_once, [str(marker)], local_ray)
    assert marker.read_text() == "died" and pid != os.getpid()


def test_a_shipped_model_needs_no_folder(tmp_path):
    from cutlab.eval import specs as controllers
    from cutlab.eval.specs import ControllerSpec, build, install_models, ship_models

    home = tmp_path / "home"
    tiny_run(home)
    folder = str(home / "runs" / "tiny" / "model")
    shipped = ship_models({folder})
    shutil.rmtree(home)  # a worker on another machine: the driver's folder is not there
    try:
        install_models(shipped)
        ctrl = build(ControllerSpec.mpc("mpc", MpcConfig(samples=8), folder))
        assert ctrl.name == "mpc"
        net = controllers._MODELS[folder][0]
        install_models(shipped)  # the same bytes again: not reloaded
        assert controllers._MODELS[folder][0] is net
    finally:
        controllers._MODELS.pop(folder, None)
        controllers._SHIPPED.pop(folder, None)
    with pytest.raises(InputError, match="cannot read the model package"):
        ship_models({folder})


def test_a_campaign_on_ray_killed_and_resumed_writes_the_process_pools_rows(local_ray, tmp_path):
    def cfg(run: str, backend: Backend) -> CampaignConfig:
        return CampaignConfig(runs=(run,), objects=("zucchini", "carrot"), trials=2,
                              controllers=("mpc", "baseline"), backend=backend,
                              tuning=TuningConfig(candidates=2, seeds=1),
                              mpc=MpcConfig(samples=32), rig=RigConfig(time_limit=8.0))

    local, distributed = Home(tmp_path / "local"), Home(tmp_path / "ray")
    reference = run_campaign(cfg(tiny_run(local.root), Backend(workers=1)), local)

    run = tiny_run(distributed.root)
    with pytest.raises(Killed):
        run_campaign(cfg(run, local_ray), distributed, kill_after_trials(2))
    resumed = run_campaign(cfg(run, local_ray), distributed)
    assert (resumed.campaign, resumed.ran, resumed.skipped) == (reference.campaign, 6, 2)

    a, b = (pd.read_parquet(r.results).drop(columns=TIMING) for r in (reference, resumed))
    pd.testing.assert_frame_equal(a, b)
    assert len(list((resumed.folder / "trials").glob("*.mpc.npz"))) == 4


def test_a_collection_on_ray_writes_the_same_log_bytes(local_ray, tmp_path):
    from cutlab.workflows.collect import CollectConfig, collect

    def logs(out: Path, backend: Backend) -> dict[str, bytes]:
        collect(CollectConfig(objects=("zucchini", "cake"), trials_per_object=1, seed=3, out=out,
                              backend=backend, rig=RigConfig(time_limit=2.0)))
        return {p.name: p.read_bytes() for p in sorted(out.glob("*.mcap"))}

    here, there = logs(tmp_path / "local", Backend(workers=1)), logs(tmp_path / "ray", local_ray)
    assert len(here) == 2 and here == there
