"""Driving an agent through the contract with checks, so a broken agent gets a clear error."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from pisac_bench.agents.context import RunContext
from pisac_bench.agents.contract import Agent
from pisac_bench.errors import AgentError
from pisac_bench.replay import Batch

__all__ = [
    "AgentError",
    "checked_act",
    "checked_bind",
    "checked_metrics",
    "checked_state_dict",
    "checked_update",
    "class_path",
    "metrics_to_floats",
    "validate_agent_class",
]


def class_path(agent: Any) -> str:
    """``module:QualifiedName`` of an agent class, or of an agent's class."""
    cls = agent if isinstance(agent, type) else type(agent)
    return f"{cls.__module__}:{cls.__qualname__}"


def validate_agent_class(cls: Any) -> type[Agent]:
    """Check that ``cls`` looks like an agent class; ``TypeError`` saying what is missing."""
    if not isinstance(cls, type):
        raise TypeError(f"{cls!r} is not a class; an agent is a class implementing the Agent contract")
    missing = [
        m
        for m in ("act", "update", "state_dict", "load_state_dict")
        if not callable(getattr(cls, m, None))
    ]
    if missing:
        raise TypeError(
            f"agent class {class_path(cls)} lacks {', '.join(missing)} (see pisac_bench.agents.Agent)"
        )
    abstract = sorted(getattr(cls, "__abstractmethods__", ()))
    if abstract:
        raise TypeError(f"agent class {class_path(cls)} leaves abstract methods {abstract}")
    obs_kind = getattr(cls, "obs_kind", "pixels")
    if obs_kind not in ("pixels", "states"):
        raise TypeError(f"{class_path(cls)}.obs_kind must be 'pixels' or 'states', got {obs_kind!r}")
    window = getattr(cls, "window_agent_steps", 2)
    if not isinstance(window, int) or window < 2:
        raise TypeError(f"{class_path(cls)}.window_agent_steps must be an int >= 2, got {window!r}")
    return cls


def checked_act(agent: Agent, obs: np.ndarray, *, explore: bool, action_space: spaces.Box) -> np.ndarray:
    """``agent.act`` with its action checked: float32 array of the space's shape, finite, in bounds."""
    try:
        action = agent.act(obs, explore=explore)
    except Exception as error:
        raise AgentError(f"{class_path(agent)}.act raised {type(error).__name__}: {error}") from error
    if isinstance(action, torch.Tensor):
        action = action.detach().cpu().numpy()
    try:
        array = np.asarray(action, dtype=np.float32)
    except (TypeError, ValueError) as error:
        raise AgentError(
            f"{class_path(agent)}.act returned {action!r}, not an array of numbers"
        ) from error
    if array.shape != action_space.shape:
        raise AgentError(
            f"{class_path(agent)}.act returned an action of shape {array.shape}; the task's actions are "
            f"{action_space.shape} (act takes one observation and returns one action)"
        )
    if not np.isfinite(array).all():
        raise AgentError(f"{class_path(agent)}.act returned a non-finite action {array}")
    if (array < action_space.low).any() or (array > action_space.high).any():
        raise AgentError(
            f"{class_path(agent)}.act returned {array}, outside "
            f"[{action_space.low.min()}, {action_space.high.max()}]"
        )
    return array


def checked_bind(agent: Any, context: RunContext) -> bool:
    """Hand ``context`` to ``agent.bind_run_context``, if the agent has one; whether it had.

    Raises:
        AgentError: ``bind_run_context`` raised, or is not callable.
    """
    bind = getattr(agent, "bind_run_context", None)
    if bind is None:
        return False
    if not callable(bind):
        raise AgentError(f"{class_path(agent)}.bind_run_context is {bind!r}, not a method")
    try:
        bind(context)
    except Exception as error:
        raise AgentError(
            f"{class_path(agent)}.bind_run_context raised {type(error).__name__}: {error}"
        ) from error
    return True


def checked_state_dict(agent: Any) -> dict[str, Any]:
    """``agent.state_dict()``, checked to be a dict.

    Raises:
        AgentError: ``state_dict`` raised or returned something else than a dict.
    """
    try:
        state = agent.state_dict()
    except Exception as error:
        raise AgentError(
            f"{class_path(agent)}.state_dict raised {type(error).__name__}: {error}"
        ) from error
    if not isinstance(state, dict):
        raise AgentError(f"{class_path(agent)}.state_dict returned {type(state).__name__}, not a dict")
    return state


def metrics_to_floats(metrics: Mapping[str, Any]) -> dict[str, float]:
    """Read metrics (floats or 0-dim tensors) as floats; one host synchronisation for all tensors."""
    tensors = {k: v for k, v in metrics.items() if isinstance(v, torch.Tensor)}
    out = {k: float(v) for k, v in metrics.items() if k not in tensors}
    if tensors:
        values = torch.stack([t.detach().float().reshape(()) for t in tensors.values()]).cpu().tolist()
        out |= dict(zip(tensors, values, strict=True))
    return out


def checked_update(
    agent: Agent, batch: Batch, *, pretrain: bool = False, read: bool = True
) -> Mapping[str, Any]:
    """``agent.update`` (or ``pretrain_update``).

    With ``read``, the metrics are returned as floats and any non-finite one is an AgentError;
    without, they are returned as the agent gave them (read them later with :func:`checked_metrics`).
    """
    method = getattr(agent, "pretrain_update" if pretrain else "update", None)
    if not callable(method):
        raise AgentError(
            f"{class_path(agent)} has no pretrain_update, but the run asks for pre-training steps "
            "(--pretrain-updates): subclass pisac_bench.agents.Agent or implement it"
        )
    try:
        metrics = method(batch)
    except Exception as error:
        raise AgentError(
            f"{class_path(agent)}.{method.__name__} raised {type(error).__name__}: {error}"
        ) from error
    if not isinstance(metrics, Mapping):
        raise AgentError(
            f"{class_path(agent)}.{method.__name__} returned {type(metrics).__name__}, not a dict of metrics"
        )
    if not read:
        return metrics
    return checked_metrics(agent, metrics, method.__name__)


def checked_metrics(
    agent: Agent, metrics: Mapping[str, Any], method: str = "update"
) -> dict[str, float]:
    """The metrics that ``agent.<method>`` returned, as floats (one host read for all tensors).

    Raises:
        AgentError: a metric is not a number, or not finite.
    """
    try:
        values = metrics_to_floats(metrics)
    except (TypeError, ValueError, RuntimeError) as error:
        raise AgentError(
            f"{class_path(agent)}.{method} returned metrics that are not numbers: {error}"
        ) from error
    bad = {k: v for k, v in values.items() if not math.isfinite(v)}
    if bad:
        raise AgentError(f"{class_path(agent)}.{method} gave non-finite metrics {bad}")
    return values
