"""Gymnasium ids for the benchmark tasks.

``import pisac_bench`` registers, for each of the 9 tasks, ``pisac_bench/<task>-pixels-v0`` and
``pisac_bench/<task>-states-v0``; ``gymnasium.make(id, seed=...)`` builds the same env as
``make_env(task, obs=..., seed=...)``, inside Gymnasium's usual checker wrappers. Registration
imports neither dm_control nor MuJoCo.
"""

from __future__ import annotations

import gymnasium as gym

from pisac_bench.tasks import TASKS

__all__ = ["env_id", "register_envs"]

_ENTRY_POINT = "pisac_bench.wrappers.factory:make_env"


def env_id(task: str, obs: str = "pixels") -> str:
    """The Gymnasium id of a benchmark task.

    Example:
        >>> env_id("cheetah-run", "states")
        'pisac_bench/cheetah-run-states-v0'
    """
    return f"pisac_bench/{task}-{obs}-v0"


def register_envs() -> None:
    """Register every benchmark task (idempotent)."""
    for task in TASKS:
        for obs in ("pixels", "states"):
            name = env_id(task, obs)
            if name not in gym.registry:
                gym.register(name, entry_point=_ENTRY_POINT, kwargs={"task": task, "obs": obs})
