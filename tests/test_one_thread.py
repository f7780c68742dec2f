"""Jobs that run an MPC run torch on one thread (issue 29 item 8): on a busy 2-core machine torch's
default threads turned a 12 ms plan into 1.5 s. In pool workers and in this process alike, and this
process's own count is restored after."""

from __future__ import annotations

import pytest
import torch

from cutlab.parallel import Backend, run_unordered


def _threads(_: int) -> int:
    return torch.get_num_threads()


@pytest.mark.parametrize("workers", [1, 2], ids=["in-process", "pool"])
def test_one_thread_jobs_run_torch_on_one_thread(workers):
    before = torch.get_num_threads()
    torch.set_num_threads(2)  # what a default build takes on this machine
    try:
        got = dict(run_unordered(_threads, [0, 1, 2, 3], Backend(workers=workers), one_thread=True))
        assert sorted(got) == [0, 1, 2, 3] and set(got.values()) == {1}
        assert torch.get_num_threads() == 2  # restored here
        free = dict(run_unordered(_threads, [0, 1], Backend(workers=workers)))
        assert set(free.values()) == {2}  # the control: without it, jobs keep the count
    finally:
        torch.set_num_threads(before)


def test_a_campaigns_trials_are_one_thread_jobs(monkeypatch, tmp_path):
    """A campaign's trial jobs (the MPC's and the baseline's) go through that path."""
    from cutlab.eval import jobs
    from cutlab.eval.protocol import CampaignConfig
    from cutlab.mpc.controller import MpcConfig
    from cutlab.paths import Home
    from cutlab.rig.config import RigConfig
    from cutlab.workflows.campaign import run_campaign
    from tests.eval.campaign_helpers import tiny_run

    calls = []

    def recording(fn, items, backend, shared=None, one_thread=False):
        calls.append((len(items), one_thread))
        return run_unordered(fn, items, backend, shared=shared, one_thread=one_thread)

    monkeypatch.setattr(jobs, "run_unordered", recording)
    cfg = CampaignConfig(runs=(tiny_run(tmp_path),), objects=("zucchini",), trials=1,
                         controllers=("mpc", "baseline"), name="threads", backend=Backend(workers=1),
                         tune_mpc=False, tune_baseline=False, mpc=MpcConfig(samples=16),
                         rig=RigConfig(time_limit=2.0))
    run_campaign(cfg, Home(tmp_path))
    assert calls == [(2, True)]

