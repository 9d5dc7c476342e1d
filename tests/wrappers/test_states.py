"""State envs against raw dm_control, for all 9 benchmark tasks."""

import numpy as np
import pytest

from pisac_bench.tasks import TASKS
from pisac_bench.wrappers import make_env
from tests.oracle import flatten_in_suite_order, load_raw, random_actions


@pytest.mark.parametrize("task", list(TASKS))
def test_state_episode_matches_raw_suite(task):
    seed = 7
    spec = TASKS[task]
    ar = spec.action_repeat
    raw = load_raw(task, seed)
    env = make_env(task, obs="states", seed=seed)
    agent_steps = 1000 // ar
    actions = random_actions(raw, agent_steps, seed=1)

    raw_ts = raw.reset()
    obs, info = env.reset()
    assert info["env_steps"] == 0
    np.testing.assert_array_equal(obs, flatten_in_suite_order(raw_ts.observation))
    assert obs.dtype == np.float32

    total_env_steps = 0
    for t, action in enumerate(actions):
        raw_reward = 0.0
        for _ in range(ar):
            raw_ts = raw.step(action)
            raw_reward += raw_ts.reward
        obs, reward, terminated, truncated, info = env.step(action)
        total_env_steps += info["env_steps"]
        assert info["env_steps"] == ar
        assert reward == pytest.approx(raw_reward, abs=1e-12)
        np.testing.assert_array_equal(obs, flatten_in_suite_order(raw_ts.observation))
        assert not terminated
        last = t == agent_steps - 1
        assert truncated == last, f"truncated={truncated} at agent step {t + 1}"
        assert raw_ts.last() == last
    assert total_env_steps == 1000
    with pytest.raises(RuntimeError, match="reset"):
        env.step(actions[0])


def test_suite_key_order_is_not_sorted_order():
    """Walker's keys are not in sorted order, so the test above distinguishes the two orders."""
    raw = load_raw("walker-walk", 0)
    observation = raw.reset().observation
    assert list(observation) != sorted(observation)
    env = make_env("walker-walk", obs="states", seed=0)
    obs, _ = env.reset()
    sorted_flat = np.concatenate([np.ravel(observation[k]) for k in sorted(observation)])
    assert not np.array_equal(obs, sorted_flat.astype(np.float32))
