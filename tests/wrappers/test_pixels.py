"""Pixel envs against raw dm_control's physics.render."""

import numpy as np
import pytest

from pisac_bench.wrappers import make_env
from tests.oracle import load_raw, random_actions

# (task, overrides, agent steps): different action repeats (8, 4, 2, 1) and quadruped's camera 2.
CASES = [
    # one full episode (1000 physics steps: 125 agent steps at action repeat 8) and into the next
    ("cartpole-swingup", {"action_repeat": 8}, 130),
    ("reacher-easy", {}, 12),
    ("walker-walk", {}, 12),
    ("finger-spin", {}, 12),
    ("quadruped-walk", {"action_repeat": 2}, 8),
]


def _count_renders(env):
    physics = env.unwrapped.physics
    calls = {"n": 0}
    original = physics.render

    def counting(*args, **kwargs):
        calls["n"] += 1
        return original(*args, **kwargs)

    physics.render = counting
    return calls


@pytest.mark.parametrize(("task", "overrides", "agent_steps"), CASES)
def test_frames_are_raw_renders(task, overrides, agent_steps):
    seed = 3
    env = make_env(task, obs="pixels", seed=seed, **overrides)
    settings = env.unwrapped.settings
    ar, camera = settings.action_repeat, settings.camera_id
    assert camera == (2 if task.startswith("quadruped") else 0)
    calls = _count_renders(env)
    raw = load_raw(task, seed)
    actions = random_actions(raw, agent_steps, seed=2)

    def raw_frame():
        return raw.physics.render(84, 84, camera_id=camera).transpose(2, 0, 1)

    raw.reset()
    obs, _ = env.reset()
    resets = 1
    first = raw_frame()
    assert obs.shape == (9, 84, 84) and obs.dtype == np.uint8
    for k in range(3):
        np.testing.assert_array_equal(obs[3 * k : 3 * k + 3], first)
    history = [first, first, first]
    for action in actions:
        for _ in range(ar):
            raw_ts = raw.step(action)
        obs, _, terminated, truncated, info = env.step(action)
        history.append(raw_frame())
        expected = np.concatenate(history[-3:], axis=0)  # oldest first
        np.testing.assert_array_equal(obs, expected)
        if terminated or truncated:
            assert raw_ts.last()
            raw.reset()
            obs, _ = env.reset()
            resets += 1
            first = raw_frame()
            history = [first, first, first]
            np.testing.assert_array_equal(obs, np.concatenate(history, axis=0))
    assert calls["n"] == agent_steps + resets
    if task == "cartpole-swingup":
        assert resets == 2, "the case should cross an episode boundary"


def test_reset_mid_episode_does_not_mix_episodes():
    env = make_env("cartpole-swingup", seed=0)
    env.reset()
    for _ in range(5):
        obs, *_ = env.step(np.ones(1, dtype=np.float32))
    assert not np.array_equal(obs[0:3], obs[6:9])
    obs, _ = env.reset()
    assert np.array_equal(obs[0:3], obs[3:6]) and np.array_equal(obs[3:6], obs[6:9])
