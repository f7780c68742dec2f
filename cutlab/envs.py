"""The calibrated cutting rig as a gymnasium environment: ``gymnasium.make("cutlab/Cutting-v0")``.

One episode is one rig trial (:class:`cutlab.rig.runner.TrialSession`): the object instance and the
sensor noise are drawn from the ``reset`` seed, the knife is tared in free air, and every ``step``
is one control period (10 ms at the default 100 Hz).

Action (``action="reference_force"``, the default, the MPC's action space): ``F_r`` on Y and Z (N),
within ``±force_bound``, applied through the admittance law ``u = K_a (F_s − F_r)`` on Y and Z with
``u_x = −K_p,x (x − x_0)`` holding the blade's plane, as the MPC applies its plans. With
``action="velocity"`` the action is the velocity command ``u`` (m/s, 3) itself, within
``±max_velocity``: the rig's controllers (the fixed trajectory of data collection) act in this space.

Observation: ``[position (m, 3), F_s (N, 3)]`` of the knife edge, float64, at this step.

Reward: the descent of the cut this step in mm (the crack depth grows), minus ``force_penalty`` per N
of ``|F_s|`` above the rig's critical force, plus ``cut_bonus`` on cutting through. Termination: the
cut is through, or the protective stop tripped; truncation: the time limit. ``info`` holds ``t`` (s),
``cut_depth_m`` and, at the end of an episode, ``outcome``: the rig's own trial outcome (the
metrics ``cutlab rig run`` prints), and ``log`` the canonical trial log's path when
``log_dir`` is set.

Requires the ``gym`` extra (``pip install cutlab[gym]``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cutlab.rig import admittance
from cutlab.rig.config import RigConfig
from cutlab.rig.controllers import FixedTrajectoryController
from cutlab.rig.interface import Action
from cutlab.rig.objects import get_object
from cutlab.rig.runner import TrialSession

ENV_ID = "cutlab/Cutting-v0"
ACTIONS = ("reference_force", "velocity")


class CuttingEnv(gym.Env):
    """See the module docstring.

    Args:
        object_name: the object class of every episode (``reset(options={"object": ...})`` changes it).
        rig: the rig's configuration (time limit, rates, calibrated classes...).
        action: ``reference_force`` or ``velocity``.
        k_a, kp_x, force_bound: the admittance law and the ``F_r`` bound (the MPC's defaults).
        max_velocity: bound of a velocity action (m/s).
        force_penalty, cut_bonus: reward terms (per N above the critical force; on cutting through).
        log_dir: if given, each finished episode is written there as a canonical trial log.
        objects_files: extra object classes (TOML files).

    Example::

        >>> import gymnasium as gym
        >>> import numpy as np
        >>> env = gym.make("cutlab/Cutting-v0", object_name="cake")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.action_space.shape  # [position (m), F_s (N)]; F_r on Y and Z (N)
        ((6,), (2,))
        >>> obs, reward, terminated, truncated, info = env.step(np.array([0.0, 4.0]))
        >>> info["t"], terminated
        (0.0, False)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, object_name: str = "cucumber", rig: RigConfig | None = None,
                 action: str = "reference_force", k_a: float = admittance.K_A,
                 kp_x: float = admittance.KP_X,
                 force_bound: float = 8.0, max_velocity: float = 0.05, force_penalty: float = 0.1,
                 cut_bonus: float = 10.0, log_dir: str | Path | None = None,
                 objects_files: tuple[str, ...] = ()):
        if action not in ACTIONS:
            raise ValueError(f"action {action!r}: one of {', '.join(ACTIONS)}")
        self.object_name, self.rig, self.action_kind = object_name, rig or RigConfig(), action
        self.k_a, self.kp_x, self.force_bound, self.max_velocity = k_a, kp_x, force_bound, max_velocity
        self.force_penalty, self.cut_bonus = force_penalty, cut_bonus
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.objects_files = tuple(objects_files)
        if action == "reference_force":
            self.action_space = spaces.Box(-force_bound, force_bound, shape=(2,), dtype=np.float64)
        else:
            self.action_space = spaces.Box(-max_velocity, max_velocity, shape=(3,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64)
        self.session: TrialSession | None = None
        self._episode_seed = 0

    def _obs(self) -> np.ndarray:
        o = self.session.observe()
        return np.concatenate([o.position, o.force]).astype(np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a trial: ``seed`` draws the instance and the noise (as ``cutlab rig run --seed``);
        ``options``: ``object`` (a class name), ``start_offset`` (m, 3; default the fixed
        trajectory's)."""
        super().reset(seed=seed)
        options = options or {}
        self.object_name = options.get("object", self.object_name)
        # Without a seed, the next trial's seed from the env's own generator (reproducible).
        self._episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31))
        offset = np.asarray(options.get("start_offset", FixedTrajectoryController().start_offset()), float)
        self.session = TrialSession(get_object(self.object_name, self.objects_files), self._episode_seed,
                                    self.rig, offset)
        self.x0 = self.session.observe().position[0]
        self._depth = 0.0
        return self._obs(), {"t": 0.0, "cut_depth_m": 0.0, "context": self.session.context}

    def _action(self, action: np.ndarray) -> Action:
        a = np.asarray(action, dtype=float)
        if self.action_kind == "velocity":
            u = np.clip(a.reshape(3), -self.max_velocity, self.max_velocity)
            return Action(cmd_vel=u, reference_force=np.zeros(3))
        obs = self.session.observe()
        f_r = np.zeros(3)
        f_r[1:] = np.clip(a.reshape(2), -self.force_bound, self.force_bound)
        return admittance.reference_action(obs, f_r, self.x0, self.k_a, self.kp_x)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.session is None:
            raise RuntimeError("call reset() before step()")
        session = self.session
        force = float(np.linalg.norm(session.observe().force))
        over = max(0.0, force - self.rig.critical_force)
        ended = session.apply(self._action(action))
        depth = float(session.cut_depth[session.steps - 1])
        reward = 1e3 * (depth - self._depth) - self.force_penalty * over
        self._depth = depth
        info: dict[str, Any] = {"t": (session.steps - 1) * session.dt, "cut_depth_m": depth}
        if not ended:
            return self._obs(), reward, False, False, info
        log = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = self.log_dir / f"{self.object_name}-gym-s{self._episode_seed}.mcap"
        result = session.finish("gym", {"action": self.action_kind, "k_a": self.k_a, "kp_x": self.kp_x,
                                        "force_bound": self.force_bound}, None, log)
        outcome = result.outcome
        through = outcome.completed
        reward += self.cut_bonus if through else 0.0
        terminated = through or outcome.outcome == "protective_stop"
        info.update(outcome=outcome.to_dict(), result=result, log=str(log) if log is not None else None)
        # The last observation: the step's own (the physics does not move after the end).
        self.session = None
        return np.concatenate([result.record.position[-1], result.record.force[-1]]), reward, terminated, \
            not terminated, info


def register() -> None:
    """Register ``cutlab/Cutting-v0`` with gymnasium (done on import of :mod:`cutlab.envs`)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="cutlab.envs:CuttingEnv")


register()
