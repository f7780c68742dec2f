"""MPC step latency on one core: cutlab's optimizers against pytorch_mppi and a naive batched step.

    python benchmarks/bench_mpc.py [--quick] [--steps N] [--model runs/<id>/model] [--json PATH]

At K = 1000 candidates, H_b = 10 blocks and the paper's network (``DynamicsNet(DynamicsConfig())``,
M = 10; seeded random weights and hand-set statistics unless ``--model`` loads a trained package),
with one torch thread, this times one MPC step of:

* cutlab's :class:`~cutlab.mpc.controller.MpcController` with each optimizer (shooting, the paper's;
  cem; mppi), driven with synthetic in-contact observations that change every sample, the figure
  being the controller's own ``latency_s`` (the whole plan: the measured block, the rollout, the cost,
  the choice and the RNN update);
* a naive batched shooting step written here: ``DynamicsNet.rollout`` on K expanded copies from
  block 0, then the same :func:`~cutlab.mpc.cost.trajectory_cost`, the same scope as the controller's;
* ``pytorch_mppi.MPPI`` at the same K and horizon on the same network and cost: its state is the RNN
  state, the absolute anchor position and the last predicted (normalised) block, its ``dynamics``
  advances one block through the same ``DynamicsNet.step`` with the action as the block's (Y, Z)
  reference force, its ``running_cost`` and ``terminal_state_cost`` are cost.py's terms per block
  (checked against ``trajectory_cost`` before timing). The reference figure is ``mppi.command`` alone;
  the same step with the block, the state packing and the RNN update is shown as well.

The methods run interleaved in chunks, so that a shared machine's drift and other processes' load
hit them alike; the load average is printed. Targets: the shooting step's p99 under 10 ms, cutlab
faster than pytorch_mppi at equal K and horizon, and the shooting step's median at most 0.25 of
pytorch_mppi's (issue 14). Reference measured elsewhere: pytorch_mppi median 8.8 ms, p99 11.9 ms;
a naive batched shooting step 8.1 / 9.6 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from typing import Any

import numpy as np
import torch

from cutlab.model.network import DynamicsConfig, DynamicsNet, Hidden
from cutlab.model.package import ModelPackage, TrainedOn
from cutlab.mpc.controller import MpcConfig, MpcController
from cutlab.mpc.cost import CostWeights, trajectory_cost
from cutlab.mpc.predictor import BlockPredictor, _expand
from cutlab.preprocess.manifest import CHANNELS, ChannelStats, Stats
from cutlab.rig.interface import Observation, TaskContext

TARGET_P99_MS = 10.0
TARGET_RATIO = 0.25  # issue 14: the shooting step's median at most this fraction of pytorch_mppi's
ELSEWHERE = {"pytorch_mppi": (8.8, 11.9), "naive": (8.1, 9.6)}  # median, p99 ms (issue)


# -- the model ------------------------------------------------------------------------------------
def synthetic_meta(m: int, horizon: int, rate_hz: float = 100.0) -> ModelPackage:
    mean = [0.0, 0.0, -2e-5, 0.0, 0.5, 2.0, 0.0, 0.5, 2.0]
    std = [3e-4, 1e-3, 1e-3, 0.5, 1.5, 1.5, 0.5, 2.0, 2.0]
    channels = {c: ChannelStats(mean=a, std=s, count=1, min=-1.0, max=1.0, quantiles={})
                for c, a, s in zip(CHANNELS, mean, std, strict=True)}
    return ModelPackage(run_id="bench", stage="full", architecture=DynamicsConfig(block_size=m),
                        block_size=m, rate_hz=rate_hz, input="measured_force", horizon=horizon,
                        dataset=TrainedOn("bench@v1", "pre-bench", "0" * 64),
                        stats=Stats(fitted_on="train", channels=channels), code_version="bench")


def make_model(model_dir: str | None, horizon: int, seed: int) -> tuple[DynamicsNet, ModelPackage, str]:
    if model_dir:
        from cutlab.model.package import load_model

        net, meta = load_model(model_dir)
        return net, meta, f"trained package {model_dir}"
    torch.manual_seed(seed)
    net = DynamicsNet(DynamicsConfig()).eval()
    meta = synthetic_meta(net.config.block_size, horizon)
    return net, meta, f"DynamicsConfig() random weights (seed {seed})"


# -- synthetic observations -----------------------------------------------------------------------
class Stream:
    """In-contact observations at the control rate: a slow descent with a sawing motion on Y and
    noisy forces, different at every sample (nothing can be cached between MPC steps)."""

    def __init__(self, seed: int, dt: float):
        self.rng = np.random.default_rng(seed)
        self.dt = dt
        self.k = 0

    def next(self) -> Observation:
        k, r = self.k, self.rng
        self.k += 1
        t = k * self.dt
        z = 0.03 - 0.01 * ((2e-4 * k) % 1.0)  # 0.2 mm/s down, wrapping every 10 mm
        pos = np.array([0.0, 0.004 * np.sin(2.0 * t), z]) + r.normal(0.0, 2e-5, 3)
        force = np.array([0.1, 1.5 * np.cos(2.0 * t), 3.0]) + r.normal(0.0, 0.3, 3)
        return Observation(t=t, position=pos, force=force, torque=np.zeros(3))


CTX = dict(table_height=0.0, saw_centre_y=0.0, object_top=0.03)


# -- methods: each runs n MPC steps and returns their latencies (s) --------------------------------
class CutlabMethod:
    """An MpcController; the latency is its own per-plan ``latency_s``."""

    def __init__(self, net: DynamicsNet, meta: ModelPackage, optimizer: str, k: int, horizon: int,
                 weights: CostWeights, seed: int):
        self.ctrl = MpcController(net, meta, MpcConfig(optimizer=optimizer, samples=k, horizon_blocks=horizon,
                                                       weights=weights, seed=seed))
        self.stream = Stream(seed, 1.0 / meta.rate_hz)
        self.context = TaskContext(control_dt=self.stream.dt, **CTX)
        self.started = False

    def run(self, n: int) -> list[float]:
        ctrl = self.ctrl
        first = len(ctrl.steps)
        while len(ctrl.steps) < first + n:
            obs = self.stream.next()
            if not self.started:
                ctrl.reset(obs, self.context)
                self.started = True
            ctrl.act(obs)
        return [s.latency_s for s in ctrl.steps[first:]]


class _ManualMethod:
    """The controller's bookkeeping for a hand-written plan: history, measured block, RNN state
    (carried with the predictor's ``advance``, as the controller does)."""

    def __init__(self, net: DynamicsNet, meta: ModelPackage, k: int, horizon: int, weights: CostWeights,
                 seed: int):
        self.net, self.k, self.horizon, self.weights = net, k, horizon, weights
        self.pred = BlockPredictor(net, meta)
        self.m = self.pred.m
        self.stream = Stream(seed, 1.0 / meta.rate_hz)
        self.gen = torch.Generator().manual_seed(seed)
        self.bound = 8.0
        self.pos: list[np.ndarray] = []
        self.force: list[np.ndarray] = []
        self.chosen: list[np.ndarray] = []

    def _block(self) -> tuple[torch.Tensor, np.ndarray]:
        p = np.asarray(self.pos[-self.m:])
        anchor = self.pos[-self.m - 1] if len(self.pos) > self.m else self.pos[0]
        f = np.asarray(self.force[-self.m:])
        return self.pred.measured_block(p - anchor, f), anchor

    def _inputs(self, obs: Observation) -> tuple[torch.Tensor, torch.Tensor, float, torch.Tensor]:
        """(x0 (M, 6), held force channels (M, 3), normalised held X input, anchor (3,))."""
        pr = self.pred
        x0, _ = self._block()
        f_now = torch.tensor(obs.force, dtype=torch.float32)
        held = ((f_now - pr.mean[3:6]) / pr.std[3:6]).expand(self.m, 3)
        x_in = float(obs.force[0]) if pr.input_kind == "measured_force" else float(pr.mean[6])
        x_in_n = float((x_in - pr.mean[6]) / pr.std[6])
        return x0, held, x_in_n, torch.tensor(obs.position, dtype=torch.float32)

    def plan(self, obs: Observation) -> np.ndarray:
        raise NotImplementedError

    def run(self, n: int) -> list[float]:
        out = []
        while len(out) < n:
            for _ in range(self.m):
                obs = self.stream.next()
                self.pos.append(np.asarray(obs.position, dtype=float))
                self.force.append(np.asarray(obs.force, dtype=float))
            if len(self.pos) <= self.m:  # the first block has no anchor before it: feed it, as warm-up
                with torch.inference_mode():
                    self.pred.advance(self._block()[0])
                continue
            t0 = time.perf_counter()
            u = self.plan(obs)
            out.append(time.perf_counter() - t0)
            self.chosen.append(u)
        return out


class NaiveShooting(_ManualMethod):
    """The paper's shooting, batched the plain way: every candidate runs the whole network from
    block 0 (``DynamicsNet.rollout`` on expanded copies), then ``trajectory_cost``."""

    def plan(self, obs: Observation) -> np.ndarray:
        k, h, m, pr, net = self.k, self.horizon, self.m, self.pred, self.net
        with torch.inference_mode():
            x0, held, x_in_n, anchor = self._inputs(obs)
            u = ((torch.rand(k, 1, 2, generator=self.gen) * 2.0 - 1.0) * self.bound).expand(k, h, 2)
            v = torch.empty(k, h, m, 3)
            v[..., 0] = x_in_n
            v[..., 1:] = ((u - pr.mean[7:]) / pr.std[7:])[:, :, None, :]
            p, _ = net.rollout(x0.expand(k, m, 6), v, held.expand(k, h, m, 3), _expand(pr.hidden, k))
            rel = p * pr.std[:3] + pr.mean[:3]
            last = rel[:, :, -1:, :]
            pos = anchor + torch.cumsum(last, dim=1) - last + rel
            c = trajectory_cost(pos, u, CTX["table_height"], CTX["saw_centre_y"], self.weights)
            i = int(torch.argmin(torch.where(torch.isfinite(c), c, torch.inf)))
            best = u[i, 0].numpy().astype(float)
            pr.advance(x0)
        return best


class PytorchMppiMethod(_ManualMethod):
    """pytorch_mppi's MPPI on the same network and cost.

    State (K, nx): the RNN state flattened (layers * units, twice for an LSTM), the absolute anchor
    position (3, m: the last sample of the latest block) and the latest block's normalised relative
    positions (M * 3). ``dynamics`` advances one block; the first step of a rollout feeds the measured
    block (its measured forces), later ones the prediction with the latest force held, as cutlab does.
    """

    def __init__(self, net: DynamicsNet, meta: ModelPackage, k: int, horizon: int, weights: CostWeights,
                 seed: int, lambda_: float):
        super().__init__(net, meta, k, horizon, weights, seed)
        from pytorch_mppi import MPPI

        c = net.config
        self.n_h = 0 if net.rnn is None else (2 if c.rnn_cell == "lstm" else 1) * c.rnn_layers * c.rnn_units
        self.nx = self.n_h + 3 + self.m * 3
        self.ctx: dict[str, Any] = {}
        self.command_s: list[float] = []
        bound = torch.full((2,), self.bound)
        torch.manual_seed(seed)  # MPPI samples from torch's global generator
        self.mppi = MPPI(self.dynamics, self.running_cost, self.nx, noise_sigma=torch.eye(2) * 4.0,
                         num_samples=k, horizon=horizon, device="cpu", lambda_=lambda_,
                         u_min=-bound, u_max=bound, terminal_state_cost=self.terminal_cost,
                         step_dependent_dynamics=True)

    # packing
    def _hidden_of(self, state: torch.Tensor) -> Hidden:
        net = self.net
        if net.rnn is None:
            return None
        layers, units = net.config.rnn_layers, net.config.rnn_units
        flat = state[:, :self.n_h]
        if net.config.rnn_cell == "lstm":
            a, b = flat.unflatten(1, (2, layers, units)).permute(1, 2, 0, 3).unbind(0)
            return a.contiguous(), b.contiguous()
        return flat.unflatten(1, (layers, units)).transpose(0, 1).contiguous()

    def _flat_hidden(self, hidden: Hidden, k: int) -> torch.Tensor:
        if hidden is None:
            return torch.zeros(k, 0)
        if isinstance(hidden, tuple):
            return torch.stack(hidden, dim=0).permute(2, 0, 1, 3).flatten(1)
        return hidden.transpose(0, 1).flatten(1)

    def _state(self, hidden: Hidden, anchor: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        k = p.shape[0]
        return torch.cat([self._flat_hidden(hidden, k), anchor.expand(k, 3), p.flatten(1)], dim=1)

    # the model and the cost as pytorch_mppi sees them
    def dynamics(self, state: torch.Tensor, u: torch.Tensor, t: int) -> torch.Tensor:
        pr, m, cx = self.pred, self.m, self.ctx
        k = state.shape[0]
        if t == 0:
            x = cx["x0"].expand(k, m, 6)
        else:
            p = state[:, self.n_h + 3:].view(k, m, 3)
            x = torch.cat([p, cx["held"].expand(k, m, 3)], dim=-1)
        v = torch.empty(k, m, 3)
        v[..., 0] = cx["x_in_n"]
        v[..., 1:] = ((u - pr.mean[7:]) / pr.std[7:])[:, None, :]
        p_new, hidden = self.net.step(x, v, self._hidden_of(state))
        rel_last = p_new[:, -1] * pr.std[:3] + pr.mean[:3]
        return self._state(hidden, state[:, self.n_h:self.n_h + 3] + rel_last, p_new)

    def _positions(self, state: torch.Tensor) -> torch.Tensor:
        """(K, M, 3) absolute positions of the block a state ends (from its anchor and block)."""
        pr, k = self.pred, state.shape[0]
        rel = state[:, self.n_h + 3:].view(k, self.m, 3) * pr.std[:3] + pr.mean[:3]
        return state[:, None, self.n_h:self.n_h + 3] - rel[:, -1:] + rel

    def running_cost(self, state: torch.Tensor, u: torch.Tensor, t: int) -> torch.Tensor:
        w, pos = self.weights, self._positions(state)
        dz = (pos[..., 2] - CTX["table_height"]) * 1e3
        dy = (pos[..., 1] - CTX["saw_centre_y"]) * 1e3
        return (w.c_cut * dz.square().sum(1) + w.c_saw * dy.square().sum(1)
                + (w.c_v * self.m) * u.square().sum(1))

    def terminal_cost(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """states (1, K, T, nx): c_T times the height above the table at the horizon's last sample."""
        return self.weights.c_terminal * (states[..., -1, self.n_h + 2] - CTX["table_height"]) * 1e3

    def sequence_cost(self, u: torch.Tensor) -> torch.Tensor:
        """(n, H, 2) -> (n,): this formulation's cost of action sequences (the parity check)."""
        state = self.ctx["state"].expand(u.shape[0], -1)
        total, states = torch.zeros(u.shape[0]), []
        for t in range(u.shape[1]):
            state = self.dynamics(state, u[:, t], t)
            total = total + self.running_cost(state, u[:, t], t)
            states.append(state)
        return total + self.terminal_cost(torch.stack(states, dim=1)[None], u[None])[0]

    def prepare(self, obs: Observation) -> torch.Tensor:
        x0, held, x_in_n, anchor = self._inputs(obs)
        self.ctx.update(x0=x0, held=held, x_in_n=x_in_n)
        state = self._state(self.pred.hidden, anchor, x0[None, :, :3])[0]
        self.ctx["state"] = state
        return state

    def plan(self, obs: Observation) -> np.ndarray:
        with torch.inference_mode():
            state = self.prepare(obs)
            t0 = time.perf_counter()
            u = self.mppi.command(state)
            self.command_s.append(time.perf_counter() - t0)
            self.pred.advance(self.ctx["x0"])
        return u.numpy().astype(float)


# -- checks and statistics ------------------------------------------------------------------------
def parity(net: DynamicsNet, meta: ModelPackage, k: int, horizon: int, weights: CostWeights,
           seed: int) -> dict[str, float]:
    """Max relative differences of the references' costs from cutlab's rollout + trajectory_cost
    on the same sequences (naive: constant forces; pytorch_mppi's formulation: varying forces)."""
    ref = PytorchMppiMethod(net, meta, k, horizon, weights, seed, 1.0)
    ref.run(3)  # a carried RNN state and a history
    obs = ref.stream.next()
    ref.pos.append(np.asarray(obs.position, dtype=float))
    ref.force.append(np.asarray(obs.force, dtype=float))
    gen = torch.Generator().manual_seed(seed + 1)
    u_var = (torch.rand(64, horizon, 2, generator=gen) * 2.0 - 1.0) * 8.0
    u_const = u_var[:, :1].expand(64, horizon, 2)
    pr, m = ref.pred, ref.m
    out = {}
    with torch.inference_mode():
        ref.prepare(obs)
        x0, held, x_in_n = ref.ctx["x0"], ref.ctx["held"], ref.ctx["x_in_n"]
        anchor = torch.tensor(obs.position, dtype=torch.float32)
        for name, u in (("naive", u_const), ("pytorch_mppi", u_var)):
            v = torch.empty(64, horizon, m, 3)
            v[..., 0] = x_in_n
            v[..., 1:] = ((u - pr.mean[7:]) / pr.std[7:])[:, :, None, :]
            c_cutlab = trajectory_cost(pr.rollout(x0, v, held, anchor), u, 0.0, 0.0, weights)
            if name == "naive":
                p, _ = net.rollout(x0.expand(64, m, 6), v, held.expand(64, horizon, m, 3),
                                   _expand(pr.hidden, 64))
                rel = p * pr.std[:3] + pr.mean[:3]
                last = rel[:, :, -1:, :]
                c_ref = trajectory_cost(anchor + torch.cumsum(last, dim=1) - last + rel, u, 0.0, 0.0, weights)
            else:
                c_ref = ref.sequence_cost(u)
            out[name] = float(((c_ref - c_cutlab).abs() / c_cutlab.abs().clamp_min(1e-9)).max())
    return out


def stats_ms(lat_s: list[float]) -> dict[str, float]:
    a = np.asarray(lat_s) * 1e3
    return {"n": int(a.size), "median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "min_ms": float(a.min()), "mean_ms": float(a.mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short run (120 timed steps per method)")
    ap.add_argument("--steps", type=int, default=None, help="timed MPC steps per method (default 600)")
    ap.add_argument("--warmup", type=int, default=None,
                    help="untimed MPC steps per method first (default 30)")
    ap.add_argument("--chunk", type=int, default=25, help="steps per method per interleaved round")
    ap.add_argument("--samples", type=int, default=1000, help="K (default 1000)")
    ap.add_argument("--horizon", type=int, default=10, help="H_b in blocks (default 10)")
    ap.add_argument("--model", default=None, help="a trained model package (runs/<id>/model)")
    ap.add_argument("--mppi-lambda", type=float, default=1.0, help="pytorch_mppi's lambda_ (default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, metavar="PATH",
                    help="also write the results as JSON ('-': stdout)")
    args = ap.parse_args()
    steps = args.steps or (120 if args.quick else 600)
    warmup = args.warmup if args.warmup is not None else (10 if args.quick else 30)
    torch.set_num_threads(1)
    k, horizon, seed = args.samples, args.horizon, args.seed
    load_before = os.getloadavg()
    net, meta, model_desc = make_model(args.model, horizon, seed)
    weights = CostWeights()
    check = parity(net, meta, 64, horizon, weights, seed)

    methods: dict[str, Any] = {f"cutlab {o}": CutlabMethod(net, meta, o, k, horizon, weights, seed)
                               for o in ("shooting", "cem", "mppi")}
    methods["naive shooting"] = NaiveShooting(net, meta, k, horizon, weights, seed)
    methods["pytorch_mppi"] = PytorchMppiMethod(net, meta, k, horizon, weights, seed, args.mppi_lambda)
    lat: dict[str, list[float]] = {name: [] for name in methods}
    t_start = time.perf_counter()
    for meth in methods.values():
        meth.run(warmup)
    mppi_ref = methods["pytorch_mppi"]
    mppi_ref.command_s.clear()
    done = 0
    while done < steps:  # interleaved rounds: drift and load hit every method alike
        n = min(args.chunk, steps - done)
        for name, meth in methods.items():
            lat[name] += meth.run(n)
        done += n
    wall = time.perf_counter() - t_start
    load_after = os.getloadavg()

    res = {name: stats_ms(v) for name, v in lat.items()}
    res["pytorch_mppi command"] = stats_ms(mppi_ref.command_s)
    ref = res["pytorch_mppi command"]["median_ms"]
    rows = [("cutlab shooting", "cutlab shooting (paper)"), ("cutlab cem", "cutlab cem"),
            ("cutlab mppi", "cutlab mppi"), ("naive shooting", "naive batched shooting"),
            ("pytorch_mppi command", "pytorch_mppi MPPI command()"),
            ("pytorch_mppi", "pytorch_mppi MPPI, whole step")]

    c = net.config
    print(f"machine: {platform.machine()} {platform.processor() or ''}".rstrip()
          + f", {os.cpu_count()} CPUs; python {platform.python_version()}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} torch thread(s)")
    print(f"load average (1/5/15 min): before {'/'.join(f'{x:.2f}' for x in load_before)}, "
          f"after {'/'.join(f'{x:.2f}' for x in load_after)}")
    print(f"model: {model_desc}; M={c.block_size}, {c.rnn_cell} {c.rnn_layers}x{c.rnn_units}, "
          f"{sum(p.numel() for p in net.parameters()):,} parameters")
    print(f"K={k}, H_b={horizon}; {steps} timed MPC steps per method after {warmup} warm-up, interleaved in "
          f"chunks of {args.chunk}; {wall:.1f} s")
    print(f"same model and cost: max relative cost difference from cutlab's rollout: naive "
          f"{check['naive']:.1e}, pytorch_mppi formulation {check['pytorch_mppi']:.1e}")
    print()
    heads = ("median ms", "p99 ms", "max ms", "min ms", "/ pytorch_mppi")
    print(f"{'method':<30} {heads[0]:>10} {heads[1]:>9} {heads[2]:>9} {heads[3]:>8} {heads[4]:>15}")
    for key, label in rows:
        r = res[key]
        print(f"{label:<30} {r['median_ms']:10.2f} {r['p99_ms']:9.2f} {r['max_ms']:9.2f} {r['min_ms']:8.2f} "
              f"{r['median_ms'] / ref:14.2f}x")
    (pm, pp), (nm, np_) = ELSEWHERE["pytorch_mppi"], ELSEWHERE["naive"]
    print(f"(measured elsewhere, median / p99: pytorch_mppi {pm} / {pp} ms, naive {nm} / {np_} ms)")
    print()
    shoot = res["cutlab shooting"]
    checks = {
        "shooting_p99_under_10ms": shoot["p99_ms"] < TARGET_P99_MS,
        "shooting_faster_than_pytorch_mppi": shoot["median_ms"] < ref,
        "cutlab_mppi_faster_than_pytorch_mppi": res["cutlab mppi"]["median_ms"] < ref,
        "shooting_ratio_at_most_0.25": shoot["median_ms"] / ref <= TARGET_RATIO,
    }
    print(f"{'PASS' if checks['shooting_p99_under_10ms'] else 'FAIL'}: cutlab shooting p99 "
          f"{shoot['p99_ms']:.2f} ms < {TARGET_P99_MS:g} ms")
    print(f"{'PASS' if checks['shooting_faster_than_pytorch_mppi'] else 'FAIL'}: cutlab shooting median "
          f"{shoot['median_ms']:.2f} ms < pytorch_mppi {ref:.2f} ms at K={k}, H_b={horizon}")
    print(f"{'PASS' if checks['cutlab_mppi_faster_than_pytorch_mppi'] else 'FAIL'}: cutlab mppi median "
          f"{res['cutlab mppi']['median_ms']:.2f} ms < pytorch_mppi {ref:.2f} ms at K={k}, H_b={horizon}")
    print(f"{'PASS' if checks['shooting_ratio_at_most_0.25'] else 'FAIL'}: cutlab shooting / pytorch_mppi "
          f"{shoot['median_ms'] / ref:.2f} <= {TARGET_RATIO:g}")
    cpus = os.cpu_count() or 1
    if max(load_before[0], load_after[0]) > cpus - 0.5:  # this run itself adds about 1
        print(f"note: load average {max(load_before[0], load_after[0]):.1f} on {cpus} CPUs (this run adds "
              "about 1): other processes share the cores, and the tails (p99, max) include their preemption")
    if args.json:
        doc = {"machine": {"machine": platform.machine(), "cpus": os.cpu_count(), "torch": torch.__version__,
                           "threads": torch.get_num_threads(), "python": platform.python_version(),
                           "loadavg_before": load_before, "loadavg_after": load_after},
               "model": model_desc, "samples": k, "horizon_blocks": horizon, "steps": steps, "warmup": warmup,
               "wall_s": wall, "parity": check, "results": res, "checks": checks,
               "elsewhere_ms": ELSEWHERE}
        text = json.dumps(doc, indent=2)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")


if __name__ == "__main__":
    sys.exit(main())
