"""The uniform random policy's return on a task: the floor that a learning curve should rise above.

It is measured, not assumed: episode ``k`` starts from ``reset(seed=eval_episode_seed(seed, 0, k))``
(the seeds of a run's first evaluation) and draws its actions uniformly from the action space with
``numpy.random.default_rng`` of that seed, one action per agent step, repeated for the task's action
repeat like any agent's. States are observed (the policy ignores them, and a state episode costs
milliseconds where a pixel one costs seconds of rendering); the returns are those of the protocol's
environment either way.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from gymnasium import spaces

from pisac_bench.harness.evaluation.episodes import run_episode
from pisac_bench.seeding import eval_episode_seed
from pisac_bench.tasks import DEFAULT_PROTOCOL
from pisac_bench.wrappers import make_env

__all__ = ["random_policy_returns", "zero_action_returns"]

#: Builds episode ``k``'s policy from its seed and the action space's bounds ``(low, high)``.
PolicyForEpisode = Callable[[int, np.ndarray, np.ndarray], Callable[[np.ndarray], np.ndarray]]


def _baseline_returns(
    task: str, episodes: int, seed: int, protocol: str, policy_for: PolicyForEpisode
) -> list[float]:
    """Returns ``(episodes,)``: episode ``k`` from a run's first-evaluation seed ``k``."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    env = make_env(task, obs="states", protocol=protocol)
    space = env.action_space
    assert isinstance(space, spaces.Box), space  # every benchmark task has Box actions
    returns = []
    try:
        for k in range(episodes):
            episode_seed = eval_episode_seed(seed, 0, k)
            returns.append(
                run_episode(env, policy_for(episode_seed, space.low, space.high), episode_seed)
            )
    finally:
        env.close()
    return returns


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

    def uniform(
        episode_seed: int, low: np.ndarray, high: np.ndarray
    ) -> Callable[[np.ndarray], np.ndarray]:
        rng = np.random.default_rng(episode_seed)
        return lambda _obs: rng.uniform(low, high).astype(np.float32)

    return _baseline_returns(task, episodes, seed, protocol, uniform)


def zero_action_returns(
    task: str, episodes: int = 10, seed: int = 0, protocol: str = DEFAULT_PROTOCOL
) -> list[float]:
    """Returns ``(episodes,)`` of a policy whose every action is 0, from the same seeds.

    What an untrained or high-temperature actor scores: its deterministic action is near 0.
    """

    def still(_seed: int, low: np.ndarray, _high: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        zeros = np.zeros(low.shape, dtype=np.float32)
        return lambda _obs: zeros

    return _baseline_returns(task, episodes, seed, protocol, still)
