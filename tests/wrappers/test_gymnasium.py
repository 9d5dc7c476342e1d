"""Gymnasium conventions: env_checker, registration, the wrappers on a fake env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import pisac_bench  # noqa: F401  (registers the ids)
from pisac_bench.tasks import TASKS
from pisac_bench.wrappers import ActionRepeat, FrameStack, env_id, make_env


@pytest.mark.parametrize("obs_kind", ["pixels", "states"])
def test_check_env_passes(obs_kind):
    env = make_env("cartpole-swingup", obs=obs_kind, seed=0)
    check_env(env, skip_render_check=True)


@pytest.mark.filterwarnings("ignore:.*Box observation space m")  # states: dm_control's own bounds
def test_check_env_renders_through_gymnasium_make():
    """Gymnasium's render check remakes the env from its spec with each render mode it declares."""
    env = gym.make(env_id("cartpole-swingup", "states"), render_mode="rgb_array")
    check_env(env.unwrapped)  # skip_render_check=False: spec.make(render_mode="rgb_array")
    env.close()


def test_rendering_follows_gymnasium_render_modes():
    """``render()`` is the frame a raw dm_control physics renders from the protocol camera."""
    from dm_control import suite

    env = gym.make(env_id("reacher-easy", "pixels"), render_mode="rgb_array")
    obs, _ = env.reset(seed=3)
    assert env.render_mode == "rgb_array"
    frame = env.render()
    raw = suite.load("reacher", "easy", task_kwargs={"random": 3})
    raw.reset()
    np.testing.assert_array_equal(frame, raw.physics.render(84, 84, camera_id=0))
    np.testing.assert_array_equal(frame, obs[-3:].transpose(1, 2, 0))  # the newest stacked frame
    # One frame per agent step: a video of them plays in real time at this rate.
    assert env.metadata["render_fps"] == 1 / (raw.control_timestep() * 4)  # action repeat 4
    env.close()
    collected = gym.make(env_id("cartpole-swingup", "states"), render_mode="rgb_array_list")
    collected.reset(seed=0)
    collected.step(collected.action_space.sample())
    frames = collected.render()  # gymnasium's RenderCollection: one frame per reset and step
    assert len(frames) == 2 and frames[0].shape == (84, 84, 3) and frames[0].dtype == np.uint8
    collected.close()
    with pytest.raises(
        ValueError, match="render_mode must be one of \\(None, 'rgb_array'\\), got 'ansi'"
    ):
        make_env("cartpole-swingup", render_mode="ansi")


def test_every_task_is_registered():
    for task in TASKS:
        for obs_kind in ("pixels", "states"):
            assert env_id(task, obs_kind) in gym.registry


@pytest.mark.parametrize("obs_kind", ["pixels", "states"])
def test_gymnasium_make_gives_the_same_env(obs_kind):
    ours = make_env("walker-walk", obs=obs_kind, seed=5)
    made = gym.make(env_id("walker-walk", obs_kind), seed=5)
    assert made.observation_space == ours.observation_space
    assert made.action_space == ours.action_space
    actions = np.random.default_rng(0).uniform(-1, 1, size=(5, 6)).astype(np.float32)
    a, _ = ours.reset()
    b, _ = made.reset()
    np.testing.assert_array_equal(a, b)
    for action in actions:
        a, ra, *_ = ours.step(action)
        b, rb, *_, info = made.step(action)
        np.testing.assert_array_equal(a, b)
        assert ra == rb and info["env_steps"] == 2


class CountingEnv(gym.Env):
    """Reward 1 per inner step; the episode ends after ``length`` steps; obs is the step count."""

    def __init__(self, length: int = 10):
        self.length = length
        self.observation_space = spaces.Box(0, 1000, shape=(1, 2, 2), dtype=np.float32)
        self.action_space = spaces.Box(-1, 1, shape=(1,), dtype=np.float32)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.full((1, 2, 2), self.t, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.full((1, 2, 2), self.t, dtype=np.float32)
        return obs, 1.0, False, self.t >= self.length, {}


def test_action_repeat_sums_rewards_and_stops_at_episode_end():
    env = ActionRepeat(CountingEnv(length=10), 4)
    env.reset()
    rewards, env_steps = [], []
    truncated = False
    while not truncated:
        _, reward, _, truncated, info = env.step(np.zeros(1))
        rewards.append(reward)
        env_steps.append(info["env_steps"])
    assert rewards == [4.0, 4.0, 2.0]
    assert env_steps == [4, 4, 2]


def test_frame_stack_on_channel_axis_oldest_first():
    env = FrameStack(CountingEnv(), 3)
    assert env.observation_space.shape == (3, 2, 2)
    obs, _ = env.reset()
    assert obs[:, 0, 0].tolist() == [0, 0, 0]
    for expected in ([0, 0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 4]):
        obs, *_ = env.step(np.zeros(1))
        assert obs[:, 0, 0].tolist() == expected
    obs, _ = env.reset()
    assert obs[:, 0, 0].tolist() == [0, 0, 0]


def test_wrapper_argument_errors():
    with pytest.raises(ValueError, match="action_repeat must be an int >= 1, got 0"):
        ActionRepeat(CountingEnv(), 0)
    with pytest.raises(ValueError, match="action_repeat must be an int >= 1, got 2.5"):
        ActionRepeat(CountingEnv(), 2.5)
    with pytest.raises(ValueError, match="num_frames must be an int >= 1, got 0"):
        FrameStack(CountingEnv(), 0)
