"""The seed streams of a run.

A run has one integer seed. From it:

- the **training** environment is reset with ``train_env_seed(seed)`` on its first reset, and without
  a seed afterwards, so later training episodes continue the task's random stream;
- **evaluation** episode ``k`` of the evaluation at index ``i`` (0 for the one at env step 0) is reset
  with ``eval_episode_seed(seed, i, k)``. Every evaluation episode has its own seed, so evaluation
  episodes can run in any process and order and give the same returns, and no evaluation episode
  starts from a training episode's initial state;
- the agent's torch and numpy generators are seeded with ``agent_seed(seed)``.

The streams are derived with :class:`numpy.random.SeedSequence` from ``(seed, stream id, ...)``,
so they are independent for every run seed. (The released PI-SAC code seeds nothing.)
"""

from __future__ import annotations

import numpy as np

__all__ = ["agent_seed", "eval_episode_seed", "train_env_seed"]

_TRAIN_ENV, _EVAL_ENV, _AGENT = 0, 1, 2


def _derive(*entropy: int) -> int:
    for value in entropy:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"seeds must be non-negative ints, got {value!r}")
    return int(np.random.SeedSequence([int(v) for v in entropy]).generate_state(1)[0])


def train_env_seed(seed: int, env_index: int = 0) -> int:
    """Seed of the first reset of training environment ``env_index``.

    0 is the harness's one env; 1, 2, ... the further envs of a vectorised own loop
    (:mod:`pisac_bench.own_loop`).

    Example:
        >>> train_env_seed(0) == train_env_seed(0) != train_env_seed(1)
        True
        >>> len({train_env_seed(0, k) for k in range(4)})
        4
    """
    if env_index == 0:
        return _derive(seed, _TRAIN_ENV)
    return _derive(seed, _TRAIN_ENV, env_index)


def eval_episode_seed(seed: int, eval_index: int, episode: int) -> int:
    """Seed of evaluation episode ``episode`` of the ``eval_index``-th evaluation of a run.

    Example:
        >>> len({eval_episode_seed(0, 0, k) for k in range(10)})
        10
    """
    return _derive(seed, _EVAL_ENV, eval_index, episode)


def agent_seed(seed: int) -> int:
    """Seed of the agent's random generators."""
    return _derive(seed, _AGENT)
