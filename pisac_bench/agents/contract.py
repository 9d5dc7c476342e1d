"""The agent contract: what the harness calls, and nothing else.

An agent never steps environments, logs or writes files. The harness builds it as
``AgentClass(observation_space, action_space, *, seed=..., device=..., **config)`` and then calls:

- ``act(obs, explore=True|False) -> action``: one action ``(A,)`` in [-1, 1] for one observation
  (a ``(9, 84, 84)`` uint8 stack, or a ``(D,)`` float32 state). ``explore=False`` is the
  deterministic evaluation action.
- ``update(batch) -> metrics``: one gradient step on a :class:`~pisac_bench.replay.Batch` of
  ``batch_size`` windows of ``window_agent_steps`` consecutive agent steps. Metrics are a dict of
  names (namespaced: ``loss/``, ``train/``, ``ceb/``) to floats or 0-dim tensors; the harness reads
  tensors lazily, so an update needs no host synchronisation.
- ``pretrain_updates(task)`` and ``pretrain_update(batch)``: optional gradient steps after the initial
  collection (PI-SAC's CEB pre-training); the default is none.
- ``state_dict()`` / ``load_state_dict(state)``: everything needed to resume (weights, optimizers,
  random generators), as tensors and plain Python values (loadable with ``weights_only=True``).

- ``bind_run_context(context)``: optional; called once before the first ``act``/``update`` (and
  again after a resume) with the run's live :class:`~pisac_bench.agents.context.RunContext`: the
  task's protocol values, the phase and the counters. The base class keeps it as ``run_context``.

Attributes tell the harness what the agent needs, read once from the built agent (the instance, so
an option may change them; the class's value, or the contract's default, otherwise): ``obs_kind``
(``"pixels"`` or ``"states"``; read from the class, before the agent is built, to choose the env),
``window_agent_steps`` (2 for one transition; PI-SAC 5) and ``batch_size``.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import torch

from pisac_bench.agents.context import RunContext
from pisac_bench.replay import Batch
from pisac_bench.tasks import TaskSpec

__all__ = ["Agent", "Metrics"]

Metrics = Mapping[str, float | torch.Tensor]


class Agent(abc.ABC):
    """Base class of agents the harness can drive (see the module docstring)."""

    #: The observations the agent takes: ``"pixels"`` (frame stacks) or ``"states"``. Read from
    #: the class, before the agent is built (it chooses the env whose spaces the agent gets).
    obs_kind: ClassVar[str] = "pixels"
    #: Consecutive agent steps per sampled window: 2 is one transition ``(s, a, r, s')``. Read from
    #: the built agent, so an option may set it per instance (an n-step return's window, say).
    window_agent_steps: int = 2
    #: Windows per update batch (read from the built agent, like ``window_agent_steps``).
    batch_size: int = 256
    #: The run's live context, once the harness has bound it (None before, and outside a run).
    run_context: RunContext | None = None

    @abc.abstractmethod
    def act(self, obs: np.ndarray, *, explore: bool) -> np.ndarray:
        """One action ``(A,)`` for one observation; ``explore=False`` is deterministic."""

    @abc.abstractmethod
    def update(self, batch: Batch) -> Metrics:
        """One gradient step; returns metrics."""

    def pretrain_updates(self, task: TaskSpec | None) -> int:
        """Gradient steps of pre-training after the initial collection (default none)."""
        return 0

    def pretrain_update(self, batch: Batch) -> Metrics:
        """One pre-training gradient step (called ``pretrain_updates(task)`` times)."""
        return {}

    def bind_run_context(self, context: RunContext) -> None:
        """Keep the run's live context (called by the harness before the first act or update)."""
        self.run_context = context

    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: weights, optimizer states, random generators."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""
