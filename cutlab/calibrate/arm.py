"""Identify the real arm's velocity response from its logs (docs/arm.md).

A velocity-controlled arm does not realise its command exactly: the real YuMi moved a median 0.75
of what its admittance loop commanded, about 0.1 s late (:mod:`cutlab.gains`). This module fits, per
axis (Y: sawing, Z: descent), a first-order-plus-dead-time response from the command

    u(t) = K_a (F_s(t) - F_r(t))        (the admittance law's output: logged F_s and F_r, the run's
                                        identified K_a)

to the realised velocity ``v = dp/dt`` (the logged positions):

    tau v'(t) + v(t) = G u(t - dead).

The fit is output-error least squares on a 5 ms grid, pooled over the fit runs: for every (tau,
dead) on a grid the gain has a closed form (the simulated response is linear in ``G``); the best
cell is refined by a Nelder-Mead search in (tau, dead). Velocities are
compared over a centred window (:data:`WINDOW`): a difference of positions, the same window
average of the simulated velocity, so that differentiation noise is treated alike on both sides
without a phase shift.
Nothing here looks at the calibration's four figures: the arm is identified from command and motion
alone. Validation is on held-out runs: R^2 of the windowed velocity and of the displacement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.signal import lfilter

from cutlab.documents import Document
from cutlab.errors import InputError
from cutlab.gains import identify, r_squared
from cutlab.trial import TrialLog

#: s, the common clock of the identification (the real logs run at 200-340 Hz).
GRID_DT = 0.005
#: s, the centred window over which velocities are compared (5 samples either side).
WINDOW = 0.05
#: s, left out of the scores at a run's start: the response starts from rest, the arm may not.
WARMUP = 0.5
#: The dead times (s) and time constants (s) the coarse search tries (then refined between them).
DEADS = np.arange(0.0, 0.2 + 1e-9, 2 * GRID_DT)
TAUS = np.geomspace(0.01, 1.0, 24)
AXES = {"y": 1, "z": 2}


@dataclass(frozen=True)
class ArmRun:
    """One real run on the identification's grid.

    Attributes:
        run, object: the run's name and class.
        u: (N, 2) commanded velocity on Y, Z (m/s): ``K_a (F_s - F_r)``.
        p: (N, 2) logged position on Y, Z (m).
        force: (N, 2) measured force on Y, Z (N).
        k_a: the run's identified admittance gain (m/(s N)).
        loop_hz: the run's median pose rate (Hz), a proxy of its control loop's.
    """

    run: str
    object: str
    u: np.ndarray
    p: np.ndarray
    force: np.ndarray
    k_a: float
    loop_hz: float


def arm_run(log: TrialLog, run_id: str, object_name: str) -> ArmRun:
    """The run's command and motion on :data:`GRID_DT` (needs pose, wrench and reference force)."""
    fref = log.series.get("reference_force")
    if fref is None:
        raise InputError(f"run {run_id}: no logged reference force, so no command to compare with")
    params = log.info.controller_params
    ctrl = identify(log, params.get("k_a"), params.get("z_decrement"), params.get("stroke_duration"),
                    check_velocity=False)
    pose, wrench = log.require_pose(f"run {run_id}", "the arm's identification"), log.series["wrench"]
    t0 = max(int(pose.t_ns[0]), int(wrench.t_ns[0]), int(fref.t_ns[0]))
    t1 = min(int(pose.t_ns[-1]), int(wrench.t_ns[-1]), int(fref.t_ns[-1]))
    grid = np.arange(0.0, (t1 - t0) * 1e-9, GRID_DT)
    if len(grid) < round(4 * WARMUP / GRID_DT):
        raise InputError(f"run {run_id}: {len(grid) * GRID_DT:.1f} s of overlapping logs, too short")

    def on_grid(series, axis):
        return np.interp(grid, (series.t_ns - t0) * 1e-9, series.values[:, axis])

    force = np.column_stack([on_grid(wrench, a) for a in AXES.values()])
    ref = np.column_stack([on_grid(fref, a) for a in AXES.values()])
    p = np.column_stack([on_grid(pose, a) for a in AXES.values()])
    loop_hz = 1e9 / float(np.median(np.diff(pose.t_ns)))
    return ArmRun(run_id, object_name, ctrl.k_a * (force - ref), p, force, float(ctrl.k_a), loop_hz)


@dataclass(frozen=True)
class Response:
    """``tau v' + v = G u(t - dead)``: gain ``G``, time constant ``tau`` (s), dead time ``dead`` (s)."""

    gain: float
    tau: float
    dead: float

    def simulate(self, u: np.ndarray, dt: float = GRID_DT) -> np.ndarray:
        """The realised velocity (m/s, N) of a command ``u`` (m/s, N) sampled every ``dt`` s, from rest."""
        return self.gain * _unit_response(u, self.tau, self.dead, dt)


def _unit_response(u: np.ndarray, tau: float, dead: float, dt: float) -> np.ndarray:
    """The unit-gain response: ``u`` delayed by ``dead`` (read between samples), then a first-order
    lag of ``tau`` held over each sample (exact for a command held constant per sample)."""
    d = dead / dt
    n = math.floor(d)
    f = d - n
    delayed = np.zeros_like(u)
    if n < len(u):
        delayed[n:] = (1.0 - f) * u[:len(u) - n]
    if f > 0 and n + 1 < len(u):
        delayed[n + 1:] += f * u[:len(u) - n - 1]
    a = math.exp(-dt / tau) if tau > 0 else 0.0
    return lfilter([1.0 - a], [1.0, -a], delayed)


def _half() -> int:
    return round(WINDOW / (2 * GRID_DT))


def windowed(v: np.ndarray) -> np.ndarray:
    """Mean of ``v`` (N) over the centred :data:`WINDOW` (samples ``k - h .. k + h - 1``), for k in
    ``h .. N - h - 1`` (N - 2h values); what :func:`measured_velocity` is of the positions."""
    h = _half()
    c = np.concatenate([[0.0], np.cumsum(v)])
    return (c[2 * h:-1] - c[:-2 * h - 1]) / (2 * h)


def measured_velocity(p: np.ndarray) -> np.ndarray:
    """The realised velocity over the window (m/s), from positions (m) on the grid."""
    h = _half()
    return (p[2 * h:] - p[:-2 * h]) / (2 * h * GRID_DT)


def _scored(n: int) -> slice:
    """The samples of a windowed series of a run of ``n`` samples that count (after the warm-up)."""
    return slice(round(WARMUP / GRID_DT), n - 2 * _half())


def _measured(runs: list[ArmRun], axis: int) -> np.ndarray:
    """The scored windowed realised velocities of every run, concatenated."""
    return np.concatenate([measured_velocity(r.p[:, axis])[_scored(len(r.u))] for r in runs])


def _simulated(runs: list[ArmRun], axis: int, tau: float, dead: float) -> np.ndarray:
    """The scored windowed unit-gain responses of every run, concatenated (aligned with
    :func:`_measured`)."""
    return np.concatenate([windowed(_unit_response(r.u[:, axis], tau, dead, GRID_DT))[_scored(len(r.u))]
                           for r in runs])


def _gain_and_sse(s: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    g = float(s @ v) / max(float(s @ s), 1e-30)
    r = v - g * s
    return g, float(r @ r)


def fit_axis(runs: list[ArmRun], axis: int) -> Response:
    """The pooled least-squares response of one axis (0: Y, 1: Z) over ``runs``."""
    if not runs:
        raise InputError("no runs to identify the arm from")
    v = _measured(runs, axis)

    def sse(tau: float, dead: float) -> float:
        return _gain_and_sse(_simulated(runs, axis, tau, dead), v)[1]

    _, tau, dead = min((sse(t, d), t, d) for d in DEADS for t in TAUS)
    # Refine jointly (tau and the dead time trade off along a valley: tau + dead is what a step's
    # rise fixes first), by Nelder-Mead from the best cell, the dead time read between samples.
    res = minimize(lambda x: sse(max(x[0], 1e-3), min(max(x[1], 0.0), DEADS[-1])), [tau, dead],
                   method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-12, "maxiter": 200,
                                                  "initial_simplex": [[tau, dead], [tau * 1.2, dead],
                                                                      [tau, dead + DEADS[1]]]})
    tau, dead = max(float(res.x[0]), 1e-3), min(max(float(res.x[1]), 0.0), float(DEADS[-1]))
    g, _ = _gain_and_sse(_simulated(runs, axis, tau, dead), v)
    return Response(g, float(tau), float(dead))


def fit_gain(runs: list[ArmRun], axis: int, tau: float) -> Response:
    """The best gain alone, with the ideal arm's lag ``tau`` and no dead time."""
    g, _ = _gain_and_sse(_simulated(runs, axis, tau, 0.0), _measured(runs, axis))
    return Response(g, tau, 0.0)


@dataclass(frozen=True)
class Scores:
    """How well a response explains runs: R^2 of the windowed velocity and of the displacement from
    the end of the warm-up (both pooled over the runs)."""

    velocity_r2: float
    position_r2: float


def scores(runs: list[ArmRun], axis: int, response: Response) -> Scores:
    v_sim, v_meas, p_sim, p_meas = [], [], [], []
    for r in runs:
        s = _scored(len(r.u))
        vel = response.simulate(r.u[:, axis])
        v_sim.append(windowed(vel)[s])
        v_meas.append(measured_velocity(r.p[:, axis])[s])
        w = round(WARMUP / GRID_DT)
        p_sim.append(np.cumsum(vel[w:]) * GRID_DT)
        p_meas.append(r.p[w + 1:, axis] - r.p[w, axis])
        p_sim[-1] = p_sim[-1][:len(p_meas[-1])]
    vs, vm = np.concatenate(v_sim), np.concatenate(v_meas)
    ps, pm = np.concatenate(p_sim), np.concatenate(p_meas)
    return Scores(r_squared(vm - vs, vm), r_squared(pm - ps, pm))


def held_out_split(runs: list[ArmRun], every: int = 3) -> tuple[list[ArmRun], list[ArmRun]]:
    """Every ``every``-th run of each class (by name) held out, the rest to fit on: both splits see
    both classes and both days."""
    fit, held = [], []
    for name in sorted({r.object for r in runs}):
        of_class = sorted((r for r in runs if r.object == name), key=lambda r: r.run)
        for i, r in enumerate(of_class):
            (held if i % every == every - 1 else fit).append(r)
    return fit, held


@dataclass(frozen=True)
class ModelScores:
    """One candidate response of an axis with its scores on the fit and the held-out runs."""

    name: str
    gain: float
    tau: float
    dead: float
    fit_velocity_r2: float
    fit_position_r2: float
    held_velocity_r2: float
    held_position_r2: float


@dataclass(frozen=True)
class RunFit:
    """The response fitted to one run alone (both axes), beside its loop rate."""

    run: str
    object: str
    loop_hz: float
    gain_y: float
    tau_y: float
    dead_y: float
    gain_z: float
    tau_z: float
    dead_z: float


@dataclass(frozen=True)
class ArmIdentification(Document):
    """``arm.json``: the identified arm (docs/arm.md).

    Attributes:
        dataset: the version the runs came from.
        fit_runs, held_runs: the runs fitted on and held out.
        servo_lag: s, the rig's servo's own lag (``servo_kv / servo_kp``): the ideal arm's tau.
        y, z: per axis, the candidates (``ideal``: the rig's servo alone; ``gain``: the best gain
            with it; ``fopdt``: gain, lag and dead time) and their scores.
        per_run: the response fitted to each run alone.
        max_speed: m/s, the highest windowed realised speed in any run (far below the arm's limit,
            ``robot.max_speed``, no rate limit is identifiable).
        force_slowdown: per axis, the held-out velocity R^2 of ``fopdt`` with a gain that varies
            linearly with ``|F|`` over that of ``fopdt``'s (a force-dependent slowdown is adopted
            only where it helps on held-out runs).
        loop_rate_correlation: per axis, the correlation over runs of the per-run gain with the
            run's loop rate.
    """

    FILE = "arm.json"
    FORMAT = 1

    dataset: str
    fit_runs: tuple[str, ...]
    held_runs: tuple[str, ...]
    servo_lag: float
    y: tuple[ModelScores, ...]
    z: tuple[ModelScores, ...]
    per_run: tuple[RunFit, ...]
    max_speed: float
    force_slowdown: dict[str, float]
    loop_rate_correlation: dict[str, float]
    skipped: tuple[str, ...] = ()
    format: int = 1

    def adopted(self, axis: str) -> ModelScores:
        return next(m for m in getattr(self, axis) if m.name == "fopdt")


def _force_slowdown(fit: list[ArmRun], held: list[ArmRun], axis: int, r: Response) -> float:
    """Held-out velocity R^2 with ``G = g0 + g1 |F|`` (fitted on ``fit``) minus that with ``G``."""
    def design(runs):
        cols, meas = [], []
        for run in runs:
            s = _scored(len(run.u))
            unit = _unit_response(run.u[:, axis], r.tau, r.dead, GRID_DT)
            mag = np.abs(run.force[:, axis])
            cols.append(np.column_stack([windowed(unit)[s], windowed(unit * mag)[s]]))
            meas.append(measured_velocity(run.p[:, axis])[s])
        return np.concatenate(cols), np.concatenate(meas)

    a, v = design(fit)
    coef, *_ = np.linalg.lstsq(a, v, rcond=None)
    ah, vh = design(held)
    base = scores(held, axis, r).velocity_r2
    return r_squared(vh - ah @ coef, vh) - base


def identify_arm(runs: list[ArmRun], dataset: str, servo_lag: float,
                 skipped: list[str] | None = None) -> ArmIdentification:
    """Fit and score the candidates of both axes (see the module docstring)."""
    fit, held = held_out_split(runs)
    if not fit or not held:
        raise InputError(f"{dataset}: {len(runs)} usable runs, too few to fit and hold some out")
    per_axis: dict[str, list[ModelScores]] = {}
    slowdown: dict[str, float] = {}
    for name, axis in (("y", 0), ("z", 1)):
        candidates = {"ideal": Response(1.0, servo_lag, 0.0), "gain": fit_gain(fit, axis, servo_lag),
                      "fopdt": fit_axis(fit, axis)}
        rows = []
        for label, r in candidates.items():
            f, h = scores(fit, axis, r), scores(held, axis, r)
            rows.append(ModelScores(label, r.gain, r.tau, r.dead, f.velocity_r2, f.position_r2,
                                    h.velocity_r2, h.position_r2))
        per_axis[name] = rows
        slowdown[name] = _force_slowdown(fit, held, axis, candidates["fopdt"])
    per_run = []
    for r in runs:
        y, z = fit_axis([r], 0), fit_axis([r], 1)
        per_run.append(RunFit(r.run, r.object, r.loop_hz, y.gain, y.tau, y.dead, z.gain, z.tau, z.dead))
    rates = np.array([p.loop_hz for p in per_run])
    corr = {ax: float(np.corrcoef(rates, [getattr(p, f"gain_{ax}") for p in per_run])[0, 1])
            if len(per_run) > 2 and np.ptp(rates) > 0 else float("nan") for ax in ("y", "z")}
    speed = max(float(np.abs(measured_velocity(r.p[:, a])).max()) for r in runs for a in (0, 1))
    return ArmIdentification(dataset, tuple(r.run for r in fit), tuple(r.run for r in held), servo_lag,
                             tuple(per_axis["y"]), tuple(per_axis["z"]), tuple(per_run), speed, slowdown,
                             corr, tuple(skipped or ()))


__all__ = ["ArmIdentification", "ArmRun", "Response", "Scores", "arm_run", "fit_axis", "held_out_split",
           "identify_arm", "scores"]
