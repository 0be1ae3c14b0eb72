"""A Gymnasium view of the tip-tracking task: ``TipTrackingEnv`` wraps ``srm.learn.env.load``.

The dm_control environment (``TipTracking`` on the twin's ``Physics``) does the work; this class
only changes the interface to Gymnasium's:

- observation: ``Box`` of the flat ``[x1 (rad), x2 (rad/s), r1 (rad), r2 (rad/s)]`` (float64):
  the EM sensor's measurement (noise included), then the reference;
- action: ``Box([-limit], [limit])`` of the signed pressure command A (bar), held for one sensor
  period (1/25 s);
- reward: the task's (``rewards.tolerance`` of the true x1 - r1, in [0, 1]);
- ``terminated`` is always False (the task has no terminal state); ``truncated`` is True at the
  time limit (dm_control's last step).

Seeding: ``reset(seed=s)`` draws the episode as ``load(seed=s)``'s first episode (the task's
random state is reseeded), so the same seed and actions give the same trajectory bit for bit;
``reset()`` without a seed goes on to the next episode of the same stream, as dm_control does.

    import gymnasium
    import srm.learn.gym_env  # registers srm/TipTracking-v0
    env = gymnasium.make("srm/TipTracking-v0", time_limit=10.0)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step([0.5])
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces
from srm.learn.env import DEFAULT_TIME_LIMIT, TrackingConfig, load
from srm.twin.params import SRMParams

ENV_ID = "srm/TipTracking-v0"
OBSERVATION_NAMES = ("x1", "x2", "r1", "r2")  # rad, rad/s, rad, rad/s


class TipTrackingEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """Tip-angle tracking on the twin (paper section IV) with Gymnasium's reset/step."""

    # not a ClassVar: gymnasium.Env declares metadata an instance variable
    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        *,
        params: SRMParams | None = None,
        time_limit: float = DEFAULT_TIME_LIMIT,
        config: TrackingConfig | None = None,
    ) -> None:
        self._env = load(0, params=params, time_limit=time_limit, config=config)
        self._seeded = False  # the task's stream has been seeded by a reset (seed or np_random)
        self._needs_reset = True
        lim = float(self._env.task.command_limit)
        self.action_space = spaces.Box(-lim, lim, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)

    @property
    def dm_env(self) -> Any:
        """The wrapped ``dm_control.rl.control.Environment`` (its ``physics``, ``task``)."""
        return self._env

    @staticmethod
    def _flat(observation: Any) -> np.ndarray:
        return np.concatenate([observation["measurement"], observation["reference"]]).astype(
            np.float64
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            task_seed = int(seed) % 2**32  # load(seed)'s RandomState
        elif not self._seeded:
            task_seed = int(self.np_random.integers(2**32))
        else:
            task_seed = None  # the next episode of the same stream
        if task_seed is not None:
            self._env.task._random = np.random.RandomState(task_seed)
            self._seeded = True
        ts = self._env.reset()
        self._needs_reset = False
        return self._flat(ts.observation), {"time": float(self._env.physics.time())}

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode is truncated)")
        ts = self._env.step(np.asarray(action, dtype=np.float64).reshape(1))
        truncated = bool(ts.last())
        self._needs_reset = truncated
        info = {"time": float(self._env.physics.time())}
        return self._flat(ts.observation), float(ts.reward), False, truncated, info


if ENV_ID not in gymnasium.registry:
    # EnvCreator's protocol is __call__(**kwargs); a keyword-only constructor is one in practice
    gymnasium.register(id=ENV_ID, entry_point=TipTrackingEnv)  # type: ignore[arg-type]
