"""The wrist force/torque sensor as a controller sees it: tared, noisy, slowly drifting."""

from __future__ import annotations

import numpy as np
from numba import njit

from cutlab.rig.config import SensorConfig

#: Slots of the sensor's level vector: drift per sample (N), force noise (N), torque noise (N m).
SE_DRIFT, SE_FORCE_NOISE, SE_TORQUE_NOISE = range(3)
#: Normal draws per sample (drift, force noise, torque noise; 3 each) and per block of the stream.
NOISE_WIDTH, NOISE_BLOCK = 9, 1024


# _nrt=False: allocates nothing (see cutlab.rig.cutting.cutting_step).
@njit(cache=True, _nrt=False)
def sensor_sample(raw_force: np.ndarray, raw_torque: np.ndarray, offset_force: np.ndarray,
                  offset_torque: np.ndarray, bias: np.ndarray, z: np.ndarray, levels: np.ndarray,
                  force: np.ndarray, torque: np.ndarray) -> None:
    """One sample from the raw wrench (3 + 3): the bias walks by ``z[:3]`` (in place), and
    ``F_s = raw - offset + bias + noise z[3:6]``, ``torque = raw - offset + noise z[6:]`` are
    written into ``force`` and ``torque``. Compiled: the rig's compiled trial loop calls it too."""
    drift, f_noise, t_noise = levels[SE_DRIFT], levels[SE_FORCE_NOISE], levels[SE_TORQUE_NOISE]
    for i in range(3):
        bias[i] += drift * z[i]
        force[i] = raw_force[i] - offset_force[i] + bias[i] + f_noise * z[3 + i]
        torque[i] = raw_torque[i] - offset_torque[i] + t_noise * z[6 + i]


class ForceTorqueSensor:
    """Tare, white noise and a random-walk bias on the physics' raw wrench, at the control rate.

    Args:
        config: noise and drift levels.
        rng: the sensor's own random stream (seeded by the trial).
        dt: sample period (s).
    """

    def __init__(self, config: SensorConfig, rng: np.random.Generator, dt: float):
        self.config = config
        self.rng = rng
        self.dt = dt
        self.offset_force = np.zeros(3)
        self.offset_torque = np.zeros(3)
        self.bias = np.zeros(3)
        self._noise = np.zeros((0, NOISE_WIDTH))
        self._row = 0
        self.levels = np.array([config.force_drift * np.sqrt(dt), config.force_noise, config.torque_noise])

    def tare(self, forces: np.ndarray, torques: np.ndarray) -> None:
        """Zero the sensor on raw samples taken in free air (``S x 3`` each); removes the knife's
        weight. The noisy mean is what a real tare would store."""
        c = self.config
        n = forces.shape[0]
        self.offset_force = forces.mean(axis=0) + c.force_noise / np.sqrt(n) * self.rng.standard_normal(3)
        self.offset_torque = torques.mean(axis=0) + c.torque_noise / np.sqrt(n) * self.rng.standard_normal(3)
        self.bias = np.zeros(3)

    def read(self, force: np.ndarray, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sample: ``F_s`` (N) and torque (N m), world frame, from the raw wrench."""
        if self._row == self._noise.shape[0]:
            # Draw noise in blocks (the stream is the same as drawing 9 numbers per sample).
            self._noise = self.rng.standard_normal((NOISE_BLOCK, NOISE_WIDTH))
            self._row = 0
        z = self._noise[self._row]  # drift, force noise, torque noise
        self._row += 1
        f, t = np.empty(3), np.empty(3)
        sensor_sample(force, torque, self.offset_force, self.offset_torque, self.bias, z, self.levels, f, t)
        return f, t

    def noise_ahead(self, samples: int) -> np.ndarray:
        """The noise rows of the next ``samples`` reads (``samples x 9``), for a loop that samples
        without :meth:`read`; it then reports how many it used with :meth:`used`. The stream is
        the one :meth:`read` draws (whole blocks, in order)."""
        rows = [self._noise[self._row:]]
        have = rows[0].shape[0]
        while have < samples:
            rows.append(self.rng.standard_normal((NOISE_BLOCK, NOISE_WIDTH)))
            have += NOISE_BLOCK
        self._noise, self._row = np.concatenate(rows), 0
        return self._noise

    def used(self, samples: int) -> None:
        """``samples`` rows of :meth:`noise_ahead` were read (and the bias walked in place)."""
        self._row += samples
