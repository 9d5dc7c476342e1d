"""Bad input raises ValueError naming the problem, and steps nothing."""

import numpy as np
import pytest

from pisac_bench.wrappers import make_env


@pytest.fixture(scope="module")
def env():
    return make_env("cheetah-run", obs="pixels", seed=0)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(5, dtype=np.float32), r"shape \(5,\), expected \(6,\)"),
        (np.zeros((1, 6), dtype=np.float32), r"shape \(1, 6\)"),
        (np.array([0, 0, 0, 0, 0, np.nan], dtype=np.float32), "non-finite"),
        (np.array([0, 0, np.inf, 0, 0, 0]), "non-finite"),
        (np.array([0, 0, 0, 0, 0, 1.5]), "outside the action bounds"),
        (np.array([-1.01, 0, 0, 0, 0, 0]), "outside the action bounds"),
        (np.array(["a"] * 6), "real numbers"),
    ],
)
def test_bad_action_raises_and_steps_nothing(env, action, message):
    env.reset(seed=0)
    physics = env.unwrapped.physics
    time_before, renders_before = physics.time(), env.unwrapped.render_calls
    with pytest.raises(ValueError, match=message):
        env.step(action)
    assert physics.time() == time_before
    assert env.unwrapped.render_calls == renders_before


def test_bounds_are_inclusive(env):
    env.reset(seed=0)
    env.step(np.ones(6, dtype=np.float32))
    env.step(-np.ones(6, dtype=np.float32))


@pytest.mark.parametrize(
    ("task", "kwargs", "message"),
    [
        ("cheetah_run", {}, "did you mean 'cheetah-run'"),
        ("cheetah-sprint", {}, "unknown task"),
        ("quadruped-walk", {}, "pass action_repeat"),
        ("cheetah-run", {"obs": "rgb"}, "obs must be"),
        ("cheetah-run", {"action_repeat": 0}, "action_repeat must be an int >= 1, got 0"),
        ("cheetah-run", {"action_repeat": 2.0}, "action_repeat must be an int >= 1, got 2.0"),
        ("cheetah-run", {"frame_stack": -3}, "frame_stack must be an int >= 1, got -3"),
        ("cheetah-run", {"image_size": (84,)}, "image_size must be"),
        ("cheetah-run", {"image_size": 0}, "image_size must be an int >= 1, got 0"),
        ("cheetah-run", {"camera_id": -2}, "camera_id must be"),
        ("cheetah-run", {"camera_id": 9}, "camera_id 9 does not exist"),
        ("cheetah-run", {"obs": "states", "frame_stack": 3}, "pixel observations only"),
    ],
)
def test_bad_make_env_arguments(task, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_env(task, **kwargs)


def test_overrides_mark_the_env_off_protocol():
    assert not make_env("cheetah-run").unwrapped.settings.off_protocol
    env = make_env("cheetah-run", frame_stack=4, image_size=64, camera_id=1)
    settings = env.unwrapped.settings
    assert settings.off_protocol and len(settings.off_protocol_reasons) == 3
    assert env.observation_space.shape == (12, 64, 64)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12, 64, 64)
    off = make_env("quadruped-walk", action_repeat=2, obs="states").unwrapped.settings
    assert off.off_protocol and "not a benchmark task" in off.off_protocol_reasons[0]
