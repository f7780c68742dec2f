"""The optimizers on a quadratic cost with a known minimum (no model: ``evaluate`` is the cost)."""

from __future__ import annotations

import pytest
import torch

from cutlab.mpc.optimizers import CEM, MPPI, Shooting

H = 5
TARGET = torch.tensor([3.0, -5.0])  # N, inside the ±8 N box


def quadratic(u: torch.Tensor, target: torch.Tensor = TARGET) -> torch.Tensor:
    """(n, H, 2) -> (n,): squared distance of every block's force to ``target`` (minimum 0)."""
    return (u - target).square().sum(dim=(1, 2))


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_shooting_finds_the_minimum_with_many_samples():
    sol = Shooting(20000, H, 8.0, _gen()).solve(quadratic)
    assert sol.finite and sol.index is not None
    # Constant candidates: every block holds the same force.
    assert torch.allclose(sol.u, sol.u[0].expand(H, 2))
    assert torch.linalg.norm(sol.u[0] - TARGET) < 0.25
    assert sol.cost == pytest.approx(float(quadratic(sol.u[None])[0]))


def _solve_repeatedly(opt, evaluate, solves: int) -> torch.Tensor:
    for _ in range(solves):
        sol = opt.solve(evaluate)
    return sol.u


def _err(u: torch.Tensor) -> float:
    return float(torch.linalg.norm(u - TARGET, dim=1).max())


@pytest.mark.parametrize("name, make, tol", [
    ("cem", lambda seed: CEM(100, H, 8.0, _gen(seed), iterations=4, elite_fraction=0.2), 0.25),
    ("mppi", lambda seed: MPPI(100, H, 8.0, _gen(seed), sigma=2.0, lam=0.1), 0.5),
])
def test_cem_and_mppi_converge_with_fewer_samples(name, make, tol):
    # 100 samples per solve (shooting needs thousands for the same error); warm starts carry the
    # plan between solves of a static problem, so the error must fall towards the minimum.
    seeds = range(5)
    first, last, shooting = [], [], []
    for seed in seeds:
        opt = make(seed)
        first.append(_err(opt.solve(quadratic).u))
        last.append(_err(_solve_repeatedly(opt, quadratic, 19)))
        shooting.append(_err(Shooting(100, H, 8.0, _gen(seed)).solve(quadratic).u))
    mean = sum(last) / len(last)
    assert mean < tol, (name, last)
    assert mean < sum(first) / len(first)
    assert mean < sum(shooting) / len(shooting)


def test_cem_finds_a_varying_sequence_that_constant_shooting_cannot():
    target = torch.linspace(-6.0, 6.0, H)[:, None].expand(H, 2)

    def cost(u):
        return (u - target).square().sum(dim=(1, 2))

    u = _solve_repeatedly(CEM(200, H, 8.0, _gen(), iterations=4), cost, 1)
    best_constant = float(cost(target.mean(dim=0).expand(1, H, 2)))
    assert float(cost(u[None])) < 0.2 * best_constant


def test_bounds_hold_when_the_minimum_is_outside_the_box():
    far = torch.tensor([30.0, -30.0])
    for opt in (Shooting(500, H, 8.0, _gen()), CEM(500, H, 8.0, _gen()), MPPI(500, H, 8.0, _gen())):
        for _ in range(10):
            sol = opt.solve(lambda u: quadratic(u, far))
            assert float(sol.u.abs().max()) <= 8.0 + 1e-6
        # It pushes to the corner nearest the minimum.
        assert torch.all(sol.u[:, 0] > 7.0) and torch.all(sol.u[:, 1] < -7.0)


def test_nan_costs_never_win_and_all_nan_is_reported():
    def some_nan(u):
        c = quadratic(u)
        c[::2] = float("nan")
        return c

    sol = Shooting(1000, H, 8.0, _gen()).solve(some_nan)
    assert sol.finite and sol.index % 2 == 1
    for opt in (Shooting(64, H, 8.0, _gen()), CEM(64, H, 8.0, _gen()), MPPI(64, H, 8.0, _gen())):
        sol = opt.solve(lambda u: torch.full((u.shape[0],), float("nan")))
        assert not sol.finite
        assert torch.isfinite(sol.u).all()


def test_warm_start_shifts_by_one_block():
    opt = CEM(64, 4, 8.0, _gen())
    opt.mean = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]])
    assert opt._shifted().tolist() == [[2.0, 2.0], [3.0, 3.0], [4.0, 4.0], [4.0, 4.0]]
