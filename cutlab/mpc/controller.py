"""The MPC controller for the rig's controller interface (docs/mpc.md).

Start-up as in the paper (:mod:`cutlab.rig.startup`): the data-collection controller (fixed
trajectory) runs until the knife is in contact, detected from the measured force (``|F_s|`` above
``contact_force``, or its mean over a block above ``touch_force``), and one full block has been
measured since; then the MPC takes over. Every ``M`` control steps (one block, 10 Hz at
the defaults) it plans the reference force ``F_r`` (Y, Z) over ``H_b`` blocks and applies the first
block's force through the admittance law ``u = K_a (F_s − F_r)`` at every control step; X is held at
its set point, ``u_x = −K_p,x e_x``.

Safety: ``F_r`` is clipped to ``±force_bound`` before it is applied; a plan whose cost or forces are
not finite is replaced by the fallback ``F_r = clip(F_s)`` (the admittance law then commands no
motion on Y and Z); a stall (less than ``stall_distance`` of Z progress over ``stall_window`` while
in contact) is detected and logged. Each plan's compute time is measured; with ``apply_latency`` the
new force takes effect only once that time has passed on the trial's clock.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cutlab.config import ConfigError, from_table, nest
from cutlab.errors import InputError
from cutlab.model.arx import LinearArx
from cutlab.model.network import DynamicsNet
from cutlab.model.package import ModelPackage
from cutlab.mpc.control_predictors import PREDICTORS, ArxPredictor, EnsemblePredictor, ModelFreePredictor
from cutlab.mpc.cost import CostWeights, trajectory_cost
from cutlab.mpc.optimizers import (
    OptimizerConfig,
    ShootingConfig,
    Solution,
    controller_name,
    optimizer_config,
)
from cutlab.mpc.predictor import BlockPredictor
from cutlab.rig import admittance
from cutlab.rig.controllers import FixedTrajectoryConfig
from cutlab.rig.interface import Action, Observation, TaskContext
from cutlab.rig.startup import Startup
from cutlab.trial import Plans, Series

#: Flat optimizer keys of MPC tables before the optimizer registry: (optimizer, its setting's name).
_LEGACY_OPTIMIZER_KEYS = {
    "saw_candidates": ("shooting", "saw_fraction"), "cem_iterations": ("cem", "iterations"),
    "cem_elite_fraction": ("cem", "elite_fraction"), "cem_init_std": ("cem", "init_std"),
    "mppi_sigma": ("mppi", "sigma"), "mppi_lambda": ("mppi", "lam"),
    "mppi_iterations": ("mppi", "iterations")}


@dataclass(frozen=True)
class MpcConfig:
    """Configuration of the MPC controller (defaults: the paper's where it gives them)."""

    # The search and its settings (:mod:`cutlab.mpc.optimizers`; the paper's shooting by default).
    optimizer: OptimizerConfig = field(default_factory=ShootingConfig)
    samples: int = 1000  # K, candidates per MPC step (the same budget for every optimizer)
    horizon_blocks: int = 0  # H_b; 0: the model's training horizon
    force_bound: float = 8.0  # N, |F_r| limit on Y and Z (the paper's 8 N)
    k_a: float = admittance.K_A  # m/(s N), compliance of the admittance law on Y and Z
    kp_x: float = admittance.KP_X  # 1/s, set-point stiffness on X
    weights: CostWeights = field(default_factory=CostWeights)
    contact_force: float = 0.5  # N, |F_s| that counts as contact for the start-up at once
    # N, |mean F_s| over the last block that counts as contact too (cutlab.rig.startup: the sensor's
    # noise averages to 0.016 N over a block; free air never reaches 0.1 N on the rig). Soft classes
    # press less than contact_force for seconds after touching (docs/mpc.md, measured).
    touch_force: float = 0.1
    # What the MPC plans with: the run's learned model (the paper's), or a model-free stand-in on the
    # same cost and sampling (cutlab.mpc.control_predictors: the controls of docs/evaluation.md).
    predictor: str = "model"
    stall_window: float = 5.0  # s
    stall_distance: float = 0.0005  # m of Z progress below which a window is a stall
    # On a detected stall, saw for escape_duration s: F_r,y a square wave of ±force_bound with
    # escape_period s, F_r,z the plan's (off, the paper's MPC: a stalled blade stays where the model
    # leaves it; docs/mpc.md, measured).
    stall_escape: bool = True
    escape_duration: float = 2.0  # s
    escape_period: float = 0.4  # s
    apply_latency: bool = False  # apply each plan only once its compute time has passed
    carry_hidden: bool = True  # carry the RNN state over measured blocks (False: zeros each step)
    seed: int = 0  # the optimizers' sampling

    def __post_init__(self) -> None:
        if isinstance(self.optimizer, str):  # MpcConfig(optimizer="cem"): that optimizer's defaults
            object.__setattr__(self, "optimizer", optimizer_config(self.optimizer))

    def validate(self) -> MpcConfig:
        self.optimizer.validate()
        # Upper bounds keep a plan's batch in memory (K x H_b x M x 3 floats).
        if not 2 <= self.samples <= 1_000_000:
            raise InputError(f"mpc.samples = {self.samples!r}: must be from 2 to 1000000")
        if not 0 <= self.horizon_blocks <= 1000:
            raise InputError(f"mpc.horizon_blocks = {self.horizon_blocks!r}: must be from 0 to 1000")
        for key in ("force_bound", "k_a", "contact_force", "touch_force", "stall_window", "stall_distance"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"mpc.{key} = {v!r}: must be a positive number")
        if self.predictor not in PREDICTORS:
            raise InputError(f"mpc.predictor = {self.predictor!r}: expected one of {', '.join(PREDICTORS)}")
        for key in ("escape_duration", "escape_period"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"mpc.{key} = {v!r}: must be a positive number")
        self.weights.validate()
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def upgrade_table(cls, doc: Mapping[str, Any]) -> dict[str, Any]:
        """A table of the flat layout before the optimizer registry (``optimizer = "cem"``,
        ``cem_iterations = 4``, ``mppi_sigma = 2.0``, ``saw_candidates = 0.3``, ...) as the current
        one: the chosen optimizer's settings under ``optimizer`` (the others', unused, dropped)."""
        doc = dict(doc)
        # takeover_depth (m below the nominal top) went with takeover at contact (cutlab.rig.startup);
        # a document that records it reads without it.
        doc.pop("takeover_depth", None)
        legacy = {k: doc.pop(k) for k in list(doc) if k in _LEGACY_OPTIMIZER_KEYS}
        if not legacy:
            return doc
        name = doc.pop("optimizer", "shooting")
        if not isinstance(name, str):
            raise ConfigError("mpc.optimizer", f" = {name!r}: beside flat optimizer keys, a name")
        settings = {new: legacy[old] for old, (kind, new) in _LEGACY_OPTIMIZER_KEYS.items()
                    if kind == name and old in legacy}
        return {**doc, "optimizer": {"name": name, **settings}}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], where: str = "mpc") -> MpcConfig:
        """From a flat, dotted or nested table (cost weights as keys of their own or a ``weights``
        sub-table; ``optimizer`` a name or a table of its settings, ``optimizer.iterations = 6``);
        an unknown key or a wrong kind is a :class:`cutlab.config.ConfigError` naming ``where.key``."""
        doc = dict(doc)
        if "takeover_depth" in doc:
            raise ConfigError(f"{where}.takeover_depth", ": gone: the MPC takes over at contact, detected "
                              "from the measured force (touch_force, contact_force)")
        if isinstance(doc.get("optimizer"), str) and any(k.startswith("optimizer.") for k in doc):
            doc["optimizer.name"] = doc.pop("optimizer")  # optimizer=cem optimizer.iterations=6
        doc = cls.upgrade_table(nest(doc))
        w = doc.pop("weights", None) or {}
        if not isinstance(w, Mapping):
            raise ConfigError(f"{where}.weights", ": expected a table")
        wnames = {f.name for f in dataclasses.fields(CostWeights)}
        w = {**w, **{k: doc.pop(k) for k in list(doc) if k in wnames}}
        weights = from_table(CostWeights, w, where)
        return from_table(cls, {**doc, "weights": weights}, where).validate()


@dataclass
class MpcStep:
    """What one MPC step did (kept for the trial's log and the recording)."""

    t: float  # s, trial time of the plan
    reference: np.ndarray  # (3,) N, the chosen F_r (X is 0)
    cost: float
    latency_s: float
    fallback: bool
    stall: bool
    predicted: np.ndarray  # (H_b * M, 3) m, the chosen candidate's predicted positions
    escape: bool = False  # the plan was overridden by the stall escape


class MpcController:
    """Learned-dynamics MPC (the ``Controller`` protocol of :mod:`cutlab.rig.controllers`).

    Args:
        net, package: the network and its package (:func:`cutlab.model.package.load_model`).
        config: the MPC's configuration.
        startup: the data-collection controller used until contact (defaults as in collection).
    """

    def __init__(self, net: DynamicsNet, package: ModelPackage, config: MpcConfig | None = None,
                 startup: FixedTrajectoryConfig | None = None, name: str | None = None,
                 arx: LinearArx | None = None,
                 ensemble: list[tuple[DynamicsNet, ModelPackage]] | None = None):
        self.config = c = (config or MpcConfig()).validate()
        self.name = name or controller_name(c.optimizer.name)
        if c.predictor == "model":
            self.predictor: Any = BlockPredictor(net, package)
        elif c.predictor == "ensemble":  # this model and the others' (replicas)
            self.predictor = EnsemblePredictor([BlockPredictor(n, p) for n, p in [(net, package),
                                                                                  *(ensemble or [])]])
        elif c.predictor == "arx":
            if arx is None:
                raise InputError("mpc.predictor = 'arx': the controller needs the fitted ARX (arx=)")
            self.predictor = ArxPredictor(package, arx)
        else:
            self.predictor = ModelFreePredictor(c.predictor, package)
        self.m = self.predictor.m
        self.horizon = c.horizon_blocks or package.horizon
        self.startup = Startup(self.m, c.contact_force, c.touch_force, startup)
        self.package = package
        self.steps: list[MpcStep] = []

    # -- Controller protocol ---------------------------------------------------------------------
    def start_offset(self) -> np.ndarray:
        return self.startup.start_offset()

    def params(self) -> dict[str, Any]:
        return {**self.config.to_dict(), "horizon_blocks": self.horizon,
                "model": {k: getattr(self.package, k) for k in ("run_id", "stage", "block_size", "rate_hz",
                                                                 "input")},
                "startup": dataclasses.asdict(self.startup.controller.config)}

    def reset(self, obs: Observation, context: TaskContext) -> None:
        c = self.config
        if abs(1.0 / context.control_dt - self.predictor.rate_hz) > 1e-6 * self.predictor.rate_hz:
            raise InputError(f"the model runs at {self.predictor.rate_hz:g} Hz but the rig controls at "
                             f"{1.0 / context.control_dt:g} Hz")
        self.context = context
        self.startup.reset(obs, context)
        self.predictor.reset()
        gen = torch.Generator().manual_seed(c.seed)
        self.optimizer = c.optimizer.build(c.samples, self.horizon, c.force_bound, gen)
        self.x0 = obs.position[0]
        self.pos: list[np.ndarray] = []
        self.force: list[np.ndarray] = []
        self.takeover_index: int | None = None
        self.control_index: int | None = None  # the step the MPC took over at (None: never)
        self.f_r = np.zeros(3)  # the applied reference force
        self.pending: tuple[float, np.ndarray] | None = None  # (effective time, F_r) under latency
        self.steps = []
        self._stall_from: tuple[float, float] | None = None
        self.escape_until = -math.inf  # s: sawing out of a stall until then
        self.escape_start = -math.inf  # s: when the current escape began

    def warm_up(self, context: TaskContext, plans: int = 2) -> list[float]:
        """Run ``plans`` throwaway plans on a still, unloaded knife (zeros), so that the first real
        plan does not pay for torch's first-call allocations and kernel choices; returns their
        latencies (s). Nothing of it stays: the predictor is reset, and :meth:`reset` builds the
        optimizer afresh (its generator from the seed), so the plans that follow are the same
        with or without it."""
        c = self.config
        zeros = np.zeros((self.m, 3))
        out = []
        with torch.inference_mode():
            optimizer = c.optimizer.build(c.samples, self.horizon, c.force_bound,
                                          torch.Generator().manual_seed(c.seed))
            for _ in range(plans):
                t0 = time.perf_counter()
                self.predictor.reset()
                self.predictor.start(self.predictor.measured_block(zeros, zeros), np.zeros(3), np.zeros(3))

                def cost(pos: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
                    return trajectory_cost(pos, u, context.table_height, context.saw_centre_y, c.weights)

                optimizer.solve(lambda u: self.predictor.evaluate(u, self.horizon, cost))
                out.append(time.perf_counter() - t0)
            self.predictor.reset()
        return out

    def act(self, obs: Observation) -> Action:
        c = self.config
        k = len(self.pos)
        self.pos.append(np.asarray(obs.position, dtype=float))
        self.force.append(np.asarray(obs.force, dtype=float))
        if self.takeover_index is None:
            if not self.startup.step(k, obs):
                return self.startup.act(obs)
            self.takeover_index, self.control_index = self.startup.takeover_index, k
            # Until the first plan takes effect (at once, or after its latency): hold still.
            self.f_r = np.zeros(3)
            self.f_r[1:] = np.clip(obs.force[1:], -c.force_bound, c.force_bound)
            self._warm_up()
        if (k + 1 - self.takeover_index) % self.m == 0:
            self._plan(obs)
        if self.pending is not None and obs.t + 1e-12 >= self.pending[0]:
            self.f_r = self.pending[1]
            self.pending = None
        return admittance.reference_action(obs, self.f_r, self.x0, c.k_a, c.kp_x)

    # -- planning --------------------------------------------------------------------------------
    def _block(self, end: int) -> tuple[torch.Tensor, np.ndarray]:
        """The measured block ending at sample ``end`` (inclusive), normalised (M, 6), and its anchor
        (the sample before it, m)."""
        start = end + 1 - self.m
        p = np.asarray(self.pos[start:end + 1])
        anchor = self.pos[start - 1] if start > 0 else self.pos[0]
        f = np.asarray(self.force[start:end + 1])
        return self.predictor.measured_block(p - anchor, f), anchor

    def _warm_up(self) -> None:
        """Feed the RNN the whole blocks measured before the takeover block (aligned with it)."""
        if not self.config.carry_hidden:
            return
        end = self.takeover_index - 1
        ends = list(range(end, self.m - 2, -self.m))[::-1]
        with torch.inference_mode():
            for e in ends:
                self.predictor.advance(self._block(e)[0])

    def _plan(self, obs: Observation) -> None:
        c = self.config
        t0 = time.perf_counter()
        with torch.inference_mode():
            x0, _ = self._block(len(self.pos) - 1)
            if not c.carry_hidden:
                self.predictor.reset()
            self.predictor.start(x0, obs.force, obs.position)
            ctx = self.context

            def cost(pos: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
                return trajectory_cost(pos, u, ctx.table_height, ctx.saw_centre_y, c.weights)

            def evaluate(u: torch.Tensor) -> torch.Tensor:
                return self.predictor.evaluate(u, self.horizon, cost)

            sol: Solution = self.optimizer.solve(evaluate)
            if sol.index is None and sol.finite:
                sol.cost = float(evaluate(sol.u.unsqueeze(0))[0])
                sol.index = 0
            last = self.predictor.last_positions
            predicted = last[sol.index] if sol.index is not None and last is not None else None
            if c.carry_hidden:
                self.predictor.advance()
        u = sol.u.numpy().astype(float)
        fallback = not (sol.finite and math.isfinite(sol.cost) and np.all(np.isfinite(u))
                        and predicted is not None and bool(torch.isfinite(predicted).all()))
        f_r = np.zeros(3)
        if fallback:
            # Hold still on Y and Z: with F_r = F_s the admittance law commands no motion.
            f_r[1:] = obs.force[1:]
            self.optimizer.reset()
        else:
            f_r[1:] = u[0]
        stalled = self._stalled(obs)
        if c.stall_escape and not fallback:
            if stalled and obs.t >= self.escape_until:
                self.escape_until = obs.t + c.escape_duration
                self.escape_start = obs.t
            if obs.t < self.escape_until:
                phase = int((obs.t - self.escape_start) / (0.5 * c.escape_period) + 1e-9)
                f_r[1] = c.force_bound if phase % 2 == 0 else -c.force_bound
        f_r[1:] = np.clip(np.nan_to_num(f_r[1:]), -c.force_bound, c.force_bound)
        latency = time.perf_counter() - t0
        if c.apply_latency:
            self.pending = (obs.t + latency, f_r)
        else:
            self.f_r = f_r
        pred = (predicted.reshape(-1, 3).numpy().astype(float) if predicted is not None
                else np.full((self.horizon * self.m, 3), np.nan))
        self.steps.append(MpcStep(t=obs.t, reference=f_r, cost=float(sol.cost) if not fallback else math.nan,
                                  latency_s=latency, fallback=fallback, stall=stalled,
                                  predicted=pred, escape=obs.t < self.escape_until))

    def _stalled(self, obs: Observation) -> bool:
        """True when Z advanced less than ``stall_distance`` over the last ``stall_window`` (s)."""
        c = self.config
        n = round(c.stall_window / self.context.control_dt)
        if len(self.pos) <= n:
            return False
        return bool(self.pos[-1 - n][2] - self.pos[-1][2] < c.stall_distance)

    # -- diagnostics -----------------------------------------------------------------------------
    def aux_series(self) -> dict[str, Series]:
        """Per-MPC-step diagnostics for the trial log (``/cutlab/aux/mpc_*``, one sample per step)."""
        if not self.steps:
            return {}
        t = np.round(np.array([s.t for s in self.steps]) * 1e9).astype(np.int64)

        def col(values: list[float]) -> Series:
            return Series(t, np.asarray(values, dtype=float).reshape(-1, 1))

        return {"mpc_latency_s": col([s.latency_s for s in self.steps]),
                "mpc_cost": col([s.cost for s in self.steps]),
                "mpc_fallback": col([float(s.fallback) for s in self.steps]),
                "mpc_stall": col([float(s.stall) for s in self.steps]),
                "mpc_escape": col([float(s.escape) for s in self.steps])}

    def plans(self) -> Plans | None:
        """The chosen plans for the trial log's ``/cutlab/plan`` (None before the first plan)."""
        if not self.steps:
            return None
        t = np.round(np.array([s.t for s in self.steps]) * 1e9).astype(np.int64)
        positions = np.array([s.predicted for s in self.steps]).reshape(len(self.steps), -1, 3)
        return Plans(t, positions, round(1e9 / self.predictor.rate_hz))

    def sidecar(self) -> dict[str, np.ndarray]:
        """Arrays of the ``.mpc.npz`` sidecar (see the evaluation contract): per MPC step."""
        s = self.steps
        return {"t_ns": np.round(np.array([x.t for x in s]) * 1e9).astype(np.int64),
                "predicted": np.array([x.predicted for x in s]).reshape(len(s), self.horizon * self.m, 3),
                "reference": np.array([x.reference for x in s]).reshape(len(s), 3),
                "cost": np.array([x.cost for x in s], dtype=float),
                "latency_s": np.array([x.latency_s for x in s], dtype=float),
                "fallback": np.array([float(x.fallback) for x in s]),
                "stall": np.array([float(x.stall) for x in s])}


def load_mpc(model_dir: Path | str, config: MpcConfig | None = None,
             startup: FixedTrajectoryConfig | None = None) -> MpcController:
    """The documented way to deploy a trained MPC: a controller on a run's model package folder
    (``runs/<id>/model``), ready for ``reset(obs, context)`` and then one ``act(obs)`` per control step.

    Example (``model_dir`` a run's ``runs/<id>/model``)::

        >>> import numpy as np
        >>> from cutlab.rig.interface import Observation, TaskContext
        >>> mpc = load_mpc(model_dir, MpcConfig(samples=64))
        >>> obs = Observation(t=0.0, position=np.array([0.0, 0.0, 0.03]), force=np.zeros(3),
        ...                   torque=np.zeros(3))
        >>> mpc.reset(obs, TaskContext(table_height=0.0, saw_centre_y=0.0, object_top=0.03, control_dt=0.01))
        >>> action = mpc.act(obs)  # before contact: the start-up controller's command
        >>> mpc.name, action.cmd_vel.shape, action.reference_force.shape
        ('mpc', (3,), (3,))
    """
    from cutlab.model.package import load_model

    net, package = load_model(model_dir)
    return MpcController(net, package, config, startup)
