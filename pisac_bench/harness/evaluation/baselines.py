"""The uniform random policy's return on a task: the floor that a learning curve should rise above.

It is measured, not assumed: episode ``k`` starts from ``reset(seed=eval_episode_seed(seed, 0, k))``
(the seeds of a run's first evaluation) and draws its actions uniformly from the action space with
``numpy.random.default_rng`` of that seed, one action per agent step, repeated for the task's action
repeat like any agent's. States are observed (the policy ignores them, and a state episode costs
milliseconds where a pixel one costs seconds of rendering); the returns are those of the protocol's
environment either way.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from pisac_bench.harness.evaluation.episodes import run_episode
from pisac_bench.seeding import eval_episode_seed
from pisac_bench.tasks import DEFAULT_PROTOCOL
from pisac_bench.wrappers import make_env

__all__ = ["random_policy_returns"]


def random_policy_returns(
    task: str, episodes: int = 10, seed: int = 0, protocol: str = DEFAULT_PROTOCOL
) -> list[float]:
    """Returns ``(episodes,)`` of the uniform random policy on ``task`` (see the module docstring).

    The env is the one of ``protocol`` (its action repeat).

    Example:
        >>> returns = random_policy_returns("cartpole-swingup", episodes=2)
        >>> len(returns), all(0 <= r <= 1000 for r in returns)
        (2, True)
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    env = make_env(task, obs="states", protocol=protocol)
    space = env.action_space
    assert isinstance(space, spaces.Box), space  # every benchmark task has Box actions
    low, high = space.low, space.high
    returns = []
    try:
        for k in range(episodes):
            episode_seed = eval_episode_seed(seed, 0, k)
            rng = np.random.default_rng(episode_seed)

            def policy(_obs: np.ndarray, rng: np.random.Generator = rng) -> np.ndarray:
                return rng.uniform(low, high).astype(np.float32)

            returns.append(run_episode(env, policy, episode_seed))
    finally:
        env.close()
    return returns
