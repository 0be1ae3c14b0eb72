"""The Gymnasium view of the tip-tracking task: Gymnasium's env checker, seeding, truncation."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from srm.learn import env as learn_env
from srm.learn.gym_env import ENV_ID, TipTrackingEnv

TIME_LIMIT = 0.4  # s: 10 control steps at 25 Hz


def _rollout(env: gymnasium.Env, seed: int, n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    observations, rewards = [obs], []
    for _ in range(n):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 1))
        assert not terminated and not truncated
        observations.append(obs)
        rewards.append(reward)
    return np.asarray(observations), np.asarray(rewards)


@pytest.mark.filterwarnings("ignore::UserWarning")  # the checker's advice on Box bounds
def test_gymnasium_env_passes_the_env_checker():
    check_env(TipTrackingEnv(time_limit=TIME_LIMIT))
    check_env(gymnasium.make(ENV_ID, time_limit=TIME_LIMIT).unwrapped)


def test_gymnasium_env_same_seed_same_trajectory_as_the_dm_control_one():
    a = _rollout(TipTrackingEnv(time_limit=TIME_LIMIT), seed=3)
    b = _rollout(TipTrackingEnv(time_limit=TIME_LIMIT), seed=3)
    c = _rollout(TipTrackingEnv(time_limit=TIME_LIMIT), seed=4)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)  # bit for bit
    assert not np.array_equal(a[0], c[0])
    # reset(seed=s) is load(seed=s)'s first episode, observation = [x1, x2, r1, r2].
    dm = learn_env.load(3, time_limit=TIME_LIMIT)
    ts = dm.reset()
    rng = np.random.default_rng(0)
    obs = [np.r_[ts.observation["measurement"], ts.observation["reference"]]]
    for _ in range(8):
        ts = dm.step(rng.uniform(-1, 1, 1))
        obs.append(np.r_[ts.observation["measurement"], ts.observation["reference"]])
    np.testing.assert_array_equal(a[0], np.asarray(obs))


def test_gymnasium_env_truncates_at_the_time_limit_and_never_terminates():
    env = TipTrackingEnv(time_limit=TIME_LIMIT)
    lim = env.dm_env.task.command_limit
    assert env.action_space.low.tolist() == [-lim] and env.action_space.high.tolist() == [lim]
    env.reset(seed=0)
    flags = [env.step(np.array([0.5]))[2:4] for _ in range(10)]
    assert flags == [(False, False)] * 9 + [(False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([0.5]))
    obs, _ = env.reset()  # the next episode of the same stream
    assert obs in env.observation_space
