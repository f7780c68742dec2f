"""The admittance law, in one place: ``u = K_a (F_s − F_r)`` (the paper's Eq. 1-2).

The velocity-controlled arm moves the knife at ``u`` (m/s); the law makes it comply with the measured
force ``F_s`` (N, tared, world) around a reference force ``F_r`` (N). Every controller of the rig
goes through the functions below: the fixed-trajectory controller and the real runs' replay in the
tracking form, the MPC, the exploration policy, the model-free controls and the gym env in the
reference form, and the rig's compiled trial loop (:mod:`cutlab.rig.stepping`) inlines the same
compiled code. The Python form of each is its ``py_func`` (numba keeps the source function), and a
test checks both give the same bits.

* **Reference form** (:func:`reference_command`), ``F_r`` given: on Y and Z ``u = K_a (F_s − F_r)``;
  X has zero compliance and holds the blade's plane, ``u_x = −K_p,x (x − x_0)``.
* **Tracking form** (:func:`tracking_command`), around a desired trajectory ``(p_d, ṗ_d)``:
  ``F_r = F_d − K_a⁻¹ (ṗ_d − K_p e_p)``, i.e. ``u = K_a (F_s − F_d) + ṗ_d − K_p e_p`` on Y and Z
  (written this way so that no ``K_a⁻¹`` enters ``u``), ``u_x = ṗ_d,x − K_p,x e_x``; with a force
  bound ``b > 0`` and ``|F_r|`` above it on Y or Z, ``F_r`` is clipped to ``[−b, b]`` and the law
  falls back to the reference form on Y and Z.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cutlab.rig.interface import Action, Observation

#: m/(s N): the default compliance on Y and Z of every controller (the MPC's ``K_a``; data collection
#: draws its own per trial, docs/mpc.md).
K_A = 0.005
#: 1/s: the default set-point stiffness on X (zero compliance: the blade's plane is held).
KP_X = 2.0

#: Slots of the tracking form's gain vector (``FixedTrajectoryConfig.gains``): K_p (3, 1/s),
#: F_d (3, N), K_a (m/(s N)), the force bound (N; 0: none).
GA_KP, GA_FD, GA_KA, GA_BOUND = 0, 3, 6, 7
GAINS = 8

# _nrt=False: these allocate nothing, so they skip numba's reference counting of their array
# arguments (see cutlab.rig.cutting.cutting_step).


@njit(cache=True, _nrt=False)
def reference_command(position: np.ndarray, force: np.ndarray, f_r: np.ndarray, x0: float, k_a: float,
                      kp_x: float, u: np.ndarray) -> None:
    """The reference form: ``u`` (m/s, 3) written in place from the edge ``position`` (m, 3), ``F_s``
    (N, 3), ``F_r`` (N, 3; X unused), the X set point ``x0`` (m), ``K_a`` and ``K_p,x``."""
    u[0] = -kp_x * (position[0] - x0)
    u[1] = k_a * (force[1] - f_r[1])
    u[2] = k_a * (force[2] - f_r[2])


@njit(cache=True, _nrt=False)
def tracking_command(position: np.ndarray, force: np.ndarray, pd: np.ndarray, vd: np.ndarray,
                     gains: np.ndarray, u: np.ndarray, f_r: np.ndarray) -> None:
    """The tracking form around ``(pd, vd)`` (m, m/s; 3 each): ``u`` (m/s) and ``F_r`` (N) written
    in place, 3 each; ``gains`` holds the ``GA_*`` slots.

    ``track = ṗ_d − K_p e_p``; X (zero compliance): ``u = track``, ``F_r = F_d``; Y and Z:
    ``u = track + K_a (F_s − F_d)``, ``F_r = F_d − track / K_a``; with a force bound ``b > 0`` and
    ``|F_r|`` above it on Y or Z, ``F_r`` is clipped to ``[−b, b]`` and ``u = K_a (F_s − F_r)``.
    """
    k_a, b = gains[GA_KA], gains[GA_BOUND]
    for i in range(3):
        track = vd[i] - gains[GA_KP + i] * (position[i] - pd[i])
        fd = gains[GA_FD + i]
        if i == 0:
            u[i], f_r[i] = track, fd
        else:
            u[i] = track + k_a * (force[i] - fd)
            f_r[i] = fd - track / k_a
    if b > 0.0 and (abs(f_r[1]) > b or abs(f_r[2]) > b):
        for i in range(1, 3):
            f_r[i] = min(max(f_r[i], -b), b)
            u[i] = k_a * (force[i] - f_r[i])


def tracking_gains(k_a: float, kp: tuple[float, float, float],
                   fd: tuple[float, float, float] = (0.0, 0.0, 0.0), force_bound: float = 0.0) -> np.ndarray:
    """The tracking form's gain vector (``GA_*`` slots) from ``K_a``, ``K_p`` (X, Y, Z; 1/s), ``F_d``
    (X, Y, Z; N) and the force bound (N)."""
    g = np.zeros(GAINS)
    g[GA_KP:GA_KP + 3] = kp
    g[GA_FD:GA_FD + 3] = fd
    g[GA_KA], g[GA_BOUND] = k_a, force_bound
    return g


def reference_action(obs: Observation, f_r: np.ndarray, x0: float, k_a: float, kp_x: float) -> Action:
    """The reference form as a controller's action: ``u`` from ``obs`` and ``F_r`` (N, 3), which the
    action carries (a copy)."""
    u = np.empty(3)
    reference_command(np.asarray(obs.position, dtype=float), np.asarray(obs.force, dtype=float), f_r, x0,
                      k_a, kp_x, u)
    return Action(cmd_vel=u, reference_force=f_r.copy())
