"""Errors of pisac-bench that are not plain argument errors (importing this module is cheap)."""

from __future__ import annotations

__all__ = ["AgentError"]


class AgentError(RuntimeError):
    """An agent broke the contract: it raised, returned a bad action, or a non-finite metric."""
