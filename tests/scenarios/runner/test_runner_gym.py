"""The twin as a Gymnasium environment: the contract, determinism, and the same episode as run_episode."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from scenarios.runner.gym_env import ENV_ID, UltrasoundScanEnv
from twin import spec
from twin.tasks import TASKS


@pytest.fixture(scope="module")
def env():
    e = UltrasoundScanEnv(task=1, subject=0, max_duration_s=2.0)
    yield e
    e.close()


def test_check_env_passes(env):
    check_env(env, skip_render_check=True)


def test_registered_and_makeable():
    e = gym.make(ENV_ID, task=2, subject=1, max_duration_s=1.0)
    obs, info = e.reset(seed=0)
    assert set(obs) == set(spec.OBS_KEYS)
    assert obs[spec.PROMPT] == TASKS[2].instruction
    e.close()


def _rollout(env, seed, n=12):
    obs, _ = env.reset(seed=seed, options={"start_direction": 3})
    out = [obs[spec.STATE].copy()]
    rewards = []
    for k in range(n):
        obs, r, term, trunc, info = env.step(np.array([0, 0, 0.004, 0, 0, 0], np.float32))
        out.append(np.concatenate([obs[spec.STATE], obs[spec.FORCE], [r]]))
        rewards.append(r)
        if term or trunc:
            break
    return out, rewards


def test_same_seed_same_rollout(env):
    a, _ = _rollout(env, 5)
    b, _ = _rollout(env, 5)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def test_pushing_along_the_probe_axis_moves_it_down(env):
    obs, _ = env.reset(seed=1)
    z0 = obs[spec.STATE][8]
    for _ in range(8):
        obs, *_ = env.step(np.array([0, 0, 0.004, 0, 0, 0], np.float32))
    assert obs[spec.STATE][8] < z0 - 0.005  # the probe points down: its +z increments lower it in base_link


def test_step_before_reset_and_bad_option_raise():
    e = UltrasoundScanEnv(max_duration_s=1.0)
    with pytest.raises(gym.error.ResetNeeded):
        e.step(e.action_space.sample())
    with pytest.raises(ValueError, match="valid"):
        e.reset(seed=0, options={"pose": 1})
    e.close()


def test_time_limit_truncates():
    e = UltrasoundScanEnv(task=1, subject=0, max_duration_s=0.4)
    e.reset(seed=0)
    done = False
    for _ in range(20):
        *_, term, trunc, info = e.step(np.zeros(6, np.float32))
        if term or trunc:
            done = True
            break
    assert done and trunc and not term and "episode" in info
    e.close()
