"""A short drive of any agent through the contract, to catch a broken agent before a long run.

``pisac-bench check-agent NAME --task TASK`` runs it: build the env the agent asks for
(``obs_kind``), collect random steps into the replay buffer, then alternate ``act`` and ``update``
for a few agent steps, check every action and metric, and round-trip ``state_dict``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pisac_bench.agents.checks import AgentError, checked_act, checked_update
from pisac_bench.agents.registry import make_agent
from pisac_bench.replay import ReplayBuffer

__all__ = ["SmokeReport", "make_replay_for", "smoke_test_agent"]


@dataclass
class SmokeReport:
    """What a smoke run did."""

    agent: str
    task: str
    agent_steps: int
    updates: int
    last_metrics: dict[str, float]


def make_replay_for(env: Any, capacity: int, seed: int | None = None) -> ReplayBuffer:
    """A replay buffer for an env built by ``make_env`` (pixels or states)."""
    settings = env.unwrapped.settings
    action_dim = int(env.action_space.shape[0])
    if settings.obs == "pixels":
        frame_shape = (3, settings.image_height, settings.image_width)
        return ReplayBuffer(
            frame_shape, np.uint8, action_dim, capacity, frame_stack=settings.frame_stack, seed=seed
        )
    return ReplayBuffer(env.observation_space.shape, np.float32, action_dim, capacity, seed=seed)


def smoke_test_agent(
    name: str,
    task: str = "cartpole-swingup",
    *,
    random_agent_steps: int = 20,
    agent_steps: int = 5,
    seed: int = 0,
    device: str | None = None,
    **config: Any,
) -> SmokeReport:
    """Drive agent ``name`` for a few agent steps on ``task``; raises AgentError if it is broken."""
    from pisac_bench.agents.registry import resolve_agent_class
    from pisac_bench.wrappers import make_env

    cls = resolve_agent_class(name)
    env = make_env(task, obs=getattr(cls, "obs_kind", "pixels"), seed=seed)
    try:
        agent = make_agent(
            name, env.observation_space, env.action_space, seed=seed, device=device, **config
        )
    except (TypeError, ValueError):
        raise
    except Exception as error:
        raise AgentError(
            f"constructing agent {name!r} raised {type(error).__name__}: {error}"
        ) from error
    action_space: Any = env.action_space
    window = int(getattr(agent, "window_agent_steps", 2))
    batch_size = int(getattr(agent, "batch_size", 256))
    buffer = make_replay_for(env, capacity=random_agent_steps + agent_steps + 10, seed=seed)
    obs, _ = env.reset()
    buffer.add_reset(obs)
    env.action_space.seed(seed)
    metrics: dict[str, float] = {}
    updates = 0
    for step in range(random_agent_steps + agent_steps):
        if step < random_agent_steps:
            action = env.action_space.sample()
        else:
            action = checked_act(agent, obs, explore=True, action_space=action_space)
            batch = buffer.sample(batch_size, window, device=getattr(agent, "device", "cpu"))
            metrics = dict(checked_update(agent, batch))
            updates += 1
        obs, reward, terminated, truncated, _ = env.step(action)
        buffer.add_step(action, float(reward), terminated, obs)
        if terminated or truncated:
            obs, _ = env.reset()
            buffer.add_reset(obs)
    checked_act(agent, obs, explore=False, action_space=action_space)
    try:
        agent.load_state_dict(agent.state_dict())
    except Exception as error:
        raise AgentError(
            f"state_dict round trip of {name!r} failed: {type(error).__name__}: {error}"
        ) from error
    env.close()
    return SmokeReport(name, task, random_agent_steps + agent_steps, updates, metrics)
