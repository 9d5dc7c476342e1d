"""Seeding: same seed, same episode; different seeds, different starts; the seed streams."""

import numpy as np
import pytest

from pisac_bench.seeding import agent_seed, eval_episode_seed, train_env_seed
from pisac_bench.wrappers import make_env
from tests.oracle import flatten_in_suite_order, load_raw


def _episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    for action in actions:
        obs, reward, *_ = env.step(action)
        observations.append(obs)
        rewards.append(reward)
    return np.stack(observations), np.array(rewards)


@pytest.mark.parametrize("obs_kind", ["states", "pixels"])
def test_same_seed_same_episode(obs_kind):
    steps = 200 if obs_kind == "states" else 6
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 1)).astype(np.float32)
    a = _episode(make_env("cartpole-swingup", obs=obs_kind), 11, actions)
    b = _episode(make_env("cartpole-swingup", obs=obs_kind), 11, actions)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_reseeding_the_same_env_repeats_the_episode():
    env = make_env("walker-walk", obs="states")
    actions = np.random.default_rng(0).uniform(-1, 1, size=(50, 6)).astype(np.float32)
    a = _episode(env, 5, actions)
    b = _episode(env, 5, actions)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_different_seeds_different_initial_states():
    env = make_env("reacher-easy", obs="states")
    starts = {env.reset(seed=s)[0].tobytes() for s in range(5)}
    assert len(starts) == 5


@pytest.mark.parametrize("seed", [0, 123, 2**32 - 1])
def test_reset_seed_equals_raw_suite_seed(seed):
    env = make_env("finger-spin", obs="states", seed=999)
    obs, _ = env.reset(seed=seed)
    raw_obs = load_raw("finger-spin", seed).reset().observation
    np.testing.assert_array_equal(obs, flatten_in_suite_order(raw_obs))


def test_constructor_seed_seeds_the_first_unseeded_reset():
    obs, _ = make_env("finger-spin", obs="states", seed=4).reset()
    raw_obs = load_raw("finger-spin", 4).reset().observation
    np.testing.assert_array_equal(obs, flatten_in_suite_order(raw_obs))


def test_invalid_seed_is_a_clear_error():
    env = make_env("finger-spin", obs="states")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed=1.5)


def test_seed_streams_are_deterministic_and_distinct():
    for run_seed in range(4):
        train = train_env_seed(run_seed)
        assert train == train_env_seed(run_seed)
        evals = {eval_episode_seed(run_seed, i, k) for i in range(5) for k in range(10)}
        assert len(evals) == 50, "every evaluation episode has its own seed"
        assert train not in evals
        assert agent_seed(run_seed) not in evals | {train}
        assert all(0 <= s < 2**32 for s in evals | {train})
    assert len({train_env_seed(s) for s in range(100)}) == 100
    assert eval_episode_seed(0, 1, 2) != eval_episode_seed(0, 2, 1)


def test_eval_seeds_give_distinct_initial_states():
    env = make_env("cartpole-swingup", obs="states")
    starts = {env.reset(seed=eval_episode_seed(0, 0, k))[0].tobytes() for k in range(10)}
    assert len(starts) == 10
    with pytest.raises(ValueError):
        eval_episode_seed(-1, 0, 0)
