"""Where the harness builds an agent and reads what the contract says of it.

``train`` and ``check-agent`` both build agents here, so an agent that passes ``check-agent`` is
called exactly as a run calls it: ``AgentClass(observation_space, action_space, *, seed=...,
device=..., **agent_config)`` with ``device`` a device name torch accepts (``"cpu"``, ``"cuda"``,
``"cuda:1"``), never None. The contract's class attributes are read once, with the contract's
own defaults (:class:`~pisac_bench.agents.contract.Agent`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pisac_bench.agents.checks import class_path, validate_agent_class
from pisac_bench.agents.contract import Agent
from pisac_bench.agents.device import resolve_device
from pisac_bench.agents.registry import resolve_agent_class
from pisac_bench.errors import AgentError
from pisac_bench.validation import positive_int

__all__ = ["BuiltAgent", "agent_obs_kind", "agent_pretrain_updates", "build_agent"]


def agent_obs_kind(agent_class: type) -> str:
    """The observations an agent class takes: ``"pixels"`` or ``"states"`` (contract default)."""
    return str(getattr(agent_class, "obs_kind", Agent.obs_kind))


def _positive_int_attribute(agent: Any, name: str, default: int, minimum: int) -> int:
    """The agent's ``name`` (the contract's ``default`` if it has none), checked by positive_int."""
    where = f"{class_path(agent)}.{name}"
    try:
        return positive_int(getattr(agent, name, default), where, minimum=minimum)
    except ValueError as error:  # the agent broke the contract, not the user's input
        raise AgentError(f"{error} (see docs/agents.md)") from None


def agent_pretrain_updates(agent: Any, task: Any) -> int:
    """The pre-training steps ``agent`` asks for ``task``.

    From its optional ``pretrain_updates``; none without it, as the contract says.

    Raises:
        AgentError: ``pretrain_updates`` raised, or gave no int >= 0.
    """
    method = getattr(agent, "pretrain_updates", None)
    if method is None:
        return 0
    where = f"{class_path(agent)}.pretrain_updates"
    try:
        asked = method(task)
    except Exception as error:
        raise AgentError(f"{where} raised {type(error).__name__}: {error}") from error
    try:
        return positive_int(asked, where, minimum=0)
    except ValueError as error:
        raise AgentError(f"{error} (see docs/agents.md)") from None


@dataclass(frozen=True)
class BuiltAgent:
    """An agent and what the harness reads from it, once."""

    agent: Agent
    agent_class: str
    """``module:QualifiedName`` of its class."""
    device: str
    """The device it was built for, as passed to its constructor."""
    obs_kind: str
    window_agent_steps: int
    batch_size: int


def build_agent(
    agent: str | type,
    observation_space: Any,
    action_space: Any,
    *,
    seed: int,
    device: str | None,
    agent_config: dict[str, Any],
    name: str | None = None,
) -> BuiltAgent:
    """Build ``agent`` (its class, or a registered name or ``module:Class``) for an env's spaces.

    ``device`` None or ``"auto"`` is CUDA when present, else the CPU. ``name`` is how the user named
    the agent (for messages; default ``agent`` as given).

    Raises:
        ValueError: an unknown agent, an unusable device, or options its constructor refuses
            (its ``TypeError`` or ``ValueError``).
        TypeError: the class is not an agent.
        AgentError: the constructor raised anything else, or the built agent's ``batch_size`` or
            ``window_agent_steps`` is not a usable int.
    """
    cls = resolve_agent_class(agent) if isinstance(agent, str) else validate_agent_class(agent)
    name = name or (agent if isinstance(agent, str) else class_path(cls))
    resolved = str(resolve_device(device))
    try:
        built = cls(observation_space, action_space, seed=seed, device=resolved, **agent_config)  # type: ignore[call-arg]
    except (TypeError, ValueError) as error:
        raise ValueError(f"agent {name!r} refused its options {agent_config}: {error}") from error
    except Exception as error:
        raise AgentError(
            f"constructing agent {name!r} raised {type(error).__name__}: {error}"
        ) from error
    return BuiltAgent(
        agent=built,
        agent_class=class_path(cls),
        device=resolved,
        obs_kind=agent_obs_kind(cls),
        window_agent_steps=_positive_int_attribute(
            built, "window_agent_steps", Agent.window_agent_steps, 2
        ),
        batch_size=_positive_int_attribute(built, "batch_size", Agent.batch_size, 1),
    )
