"""Agent names: the reference agents, entry points, and any ``package.module:Class``.

A third-party package can register agents under the entry-point group ``pisac_bench.agents``
(``name = "package.module:Class"``); any importable class can be named directly as ``module:Class``.
"""

from __future__ import annotations

import importlib
import traceback
from importlib import metadata
from typing import Any

from pisac_bench.agents.checks import validate_agent_class
from pisac_bench.agents.contract import Agent
from pisac_bench.agents.device import resolve_device
from pisac_bench.errors import AgentError
from pisac_bench.validation import did_you_mean

__all__ = ["REFERENCE_AGENTS", "agent_names", "make_agent", "resolve_agent_class"]

REFERENCE_AGENTS = {
    "pisac": "pisac_bench.agents.pisac:PISAC",
    "pisac-rep-actor": "pisac_bench.agents.representation:ActorRepresentationPISAC",
    "pisac-rep-critic": "pisac_bench.agents.representation:CriticRepresentationPISAC",
    "pisac-rep-both": "pisac_bench.agents.representation:RepresentationPISAC",
    "pisac-rep-critic-grads": "pisac_bench.agents.representation:CriticGradsRepresentationPISAC",
    "sac": "pisac_bench.agents.sac:PixelSAC",
    "state-sac": "pisac_bench.agents.sac:StateSAC",
}
ENTRY_POINT_GROUP = "pisac_bench.agents"


def _entry_points() -> dict[str, str]:
    return {ep.name: ep.value for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def agent_names() -> list[str]:
    """Registered names: the reference agents and entry points."""
    return sorted({**_entry_points(), **REFERENCE_AGENTS})


def _import_class(target: str) -> Any:
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ValueError(f"agent {target!r} must be 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(
            f"cannot import module {module_name!r} for agent {target!r}: {error}"
        ) from error
    except Exception as error:  # the module's own code failed: the agent is broken, not its name
        frame = traceback.extract_tb(error.__traceback__)[-1]
        raise AgentError(
            f"importing module {module_name!r} for agent {target!r} raised "
            f"{type(error).__name__}: {error} (at {frame.filename}:{frame.lineno}); fix the module, "
            "then run the same command again"
        ) from error
    obj: Any = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(
                f"module {module_name!r} has no attribute {attr!r} (agent {target!r})"
            ) from None
    return obj


def resolve_agent_class(name: str) -> type[Agent]:
    """The agent class for a registered name or ``module:Class``.

    Raises:
        ValueError: unknown name, module not importable, attribute missing.
        TypeError: the object is not an agent class.
        AgentError: importing the agent's module raised (its own code failed).
    """
    registered = {**_entry_points(), **REFERENCE_AGENTS}
    if name in registered:
        return validate_agent_class(_import_class(registered[name]))
    if ":" in name:
        return validate_agent_class(_import_class(name))
    raise ValueError(
        f"unknown agent {name!r}{did_you_mean(name, registered)}. "
        f"The registered agents are: {', '.join(sorted(registered))}; "
        "or name your own class as 'package.module:Class'"
    )


def make_agent(
    name: str,
    observation_space: Any,
    action_space: Any,
    *,
    seed: int = 0,
    device: Any = None,
    **config: Any,
) -> Agent:
    """Build an agent by name (see :func:`resolve_agent_class`) for an env's spaces.

    The constructor is called as the harness calls it: ``cls(observation_space, action_space, *,
    seed=seed, device=NAME, **config)``, with ``NAME`` the resolved device (``"cpu"``, ``"cuda"``,
    ``"cuda:1"``; ``device`` None picks CUDA when present), never None.
    """
    cls = resolve_agent_class(name)
    resolved = str(resolve_device(device))
    return cls(observation_space, action_space, seed=seed, device=resolved, **config)  # type: ignore[call-arg]
