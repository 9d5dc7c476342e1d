"""The random-policy baseline against raw dm_control with the same seeds and actions."""

import numpy as np
import pytest

from pisac_bench.harness.evaluation.baselines import random_policy_returns
from pisac_bench.seeding import eval_episode_seed
from pisac_bench.tasks import TASKS
from tests.oracle import load_raw


def _raw_random_return(task: str, episode_seed: int) -> float:
    """One episode of raw dm_control: the task seeded with ``episode_seed``, uniform actions from
    ``default_rng(episode_seed)`` (one per agent step), each repeated for the action repeat."""
    raw = load_raw(task, episode_seed)
    spec = raw.action_spec()
    repeat = TASKS[task].action_repeat
    rng = np.random.default_rng(episode_seed)
    actions = rng.uniform(spec.minimum, spec.maximum, size=(1000 // repeat, *spec.shape))
    raw.reset()
    total = 0.0
    for action in actions.astype(np.float32):
        for _ in range(repeat):
            total += raw.step(action).reward
    return total


@pytest.mark.parametrize("task", ["cartpole-swingup", "walker-walk"])
def test_random_policy_returns_equal_raw_dm_control(task):
    got = random_policy_returns(task, episodes=2, seed=3)
    expected = [_raw_random_return(task, eval_episode_seed(3, 0, k)) for k in range(2)]
    assert got == pytest.approx(expected, abs=1e-9)
    assert got[0] != got[1]  # different episodes


def test_random_policy_returns_are_reproducible_and_checked():
    assert random_policy_returns("reacher-easy", 3) == random_policy_returns("reacher-easy", 3)
    with pytest.raises(ValueError, match="at least 1"):
        random_policy_returns("reacher-easy", 0)
