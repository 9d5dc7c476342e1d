"""Agents: the contract, the registry, and the reference agents (PI-SAC, SAC from pixels and states)."""

from pisac_bench.agents.checks import AgentError, checked_act, checked_update, metrics_to_floats
from pisac_bench.agents.context import PHASES, RunContext, RunProtocol
from pisac_bench.agents.contract import Agent, Metrics
from pisac_bench.agents.device import resolve_device
from pisac_bench.agents.pisac import PISAC, PISACConfig
from pisac_bench.agents.registry import agent_names, make_agent, resolve_agent_class
from pisac_bench.agents.representation import RepresentationPISAC, RepresentationPISACConfig
from pisac_bench.agents.sac import PixelSAC, SACConfig, StateSAC

__all__ = [
    "PHASES",
    "PISAC",
    "Agent",
    "AgentError",
    "Metrics",
    "PISACConfig",
    "PixelSAC",
    "RepresentationPISAC",
    "RepresentationPISACConfig",
    "RunContext",
    "RunProtocol",
    "SACConfig",
    "StateSAC",
    "agent_names",
    "checked_act",
    "checked_update",
    "make_agent",
    "metrics_to_floats",
    "resolve_agent_class",
    "resolve_device",
]
