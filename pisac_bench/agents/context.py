"""What the harness tells an agent about its run: the task's protocol values, the phase, the counters.

The harness makes one :class:`RunContext` per run and hands it to the agent once, before the first
``act`` or ``update`` (and again after a resume), by calling ``agent.bind_run_context(context)``
when the agent has that method; :class:`~pisac_bench.agents.Agent` has it and keeps the context as
``self.run_context``. An agent that defines neither never sees it (the contract stays as it was).

The context is live: the harness keeps ``phase`` and the counters current, so an agent reads them
when it needs them (an exploration schedule over training agent steps, say) and never counts its
own calls. The counters are those before the current call: during an ``act`` of training,
``agent_steps`` agent steps have been taken before the one being chosen; during an ``update``, the
agent step that led to it is counted and ``updates`` gradient steps came before it.

Units as everywhere: ``env_steps`` count dm_control control steps, ``agent_steps`` the agent's
actions (env steps / action repeat), ``updates`` gradient steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

__all__ = ["PHASES", "RunContext", "RunCounters", "RunProtocol", "training_agent_steps"]

#: The phases of a run, in the order they first occur. ``collection``: the initial uniform random
#: agent steps (the agent is not asked to act); ``pretraining``: its pre-training steps
#: (``pretrain_update``); ``training``: its ``act(explore=True)`` and ``update`` calls;
#: ``evaluation``: its ``act(explore=False)`` calls of an evaluation.
PHASES = ("collection", "pretraining", "training", "evaluation")


@dataclass(frozen=True)
class RunProtocol:
    """The run's resolved settings: the task table's values with the run's overrides applied.

    Attributes:
        task: ``domain-task``, e.g. ``"cheetah-run"``.
        protocol: the protocol's name (``"pisac"``, ``"representation"``).
        seed: the run seed.
        budget_env_steps: env steps the run trains for (initial collection included).
        obs_kind: ``"pixels"`` or ``"states"``.
        action_repeat: env steps per agent step.
        initial_collect_agent_steps: random-policy agent steps before training.
        pretrain_updates: pre-training gradient steps after the collection.
        updates_per_agent_step: gradient steps at each update point.
        updates_every_agent_steps: update points every this many training agent steps (1: after
            every agent step; 2: after every second one, as DrQ-v2 trains).
        eval_every_env_steps: the evaluation interval.
        eval_episodes: episodes per evaluation.
        off_protocol_reasons: why the run is off-protocol (empty when it is on-protocol).
    """

    task: str
    protocol: str
    seed: int
    budget_env_steps: int
    obs_kind: str
    action_repeat: int
    initial_collect_agent_steps: int
    pretrain_updates: int
    updates_per_agent_step: int
    updates_every_agent_steps: int
    eval_every_env_steps: int
    eval_episodes: int
    off_protocol_reasons: tuple[str, ...] = ()

    @property
    def budget_agent_steps(self) -> int:
        """Agent steps of the budget (the last one may overrun it by less than an action repeat)."""
        return -(-self.budget_env_steps // self.action_repeat)


class RunCounters(Protocol):
    """The counters the harness keeps (its train loop's state)."""

    env_steps: int
    agent_steps: int
    updates: int
    pretrain_updates: int
    episodes: int


def training_agent_steps(agent_steps: int, initial_collect_agent_steps: int) -> int:
    """Agent steps taken after the initial random collection (0 during it).

    >>> training_agent_steps(1003, 1000), training_agent_steps(400, 1000)
    (3, 0)
    """
    return max(0, agent_steps - initial_collect_agent_steps)


class RunContext:
    """The live view of one run an agent may read (see the module docstring).

    Example:
        >>> from types import SimpleNamespace
        >>> protocol = RunProtocol("cartpole-swingup", "pisac", 0, 100_000, "pixels", 4, 1000,
        ...                        5000, 2, 1, 1000, 10)
        >>> counters = SimpleNamespace(env_steps=4012, agent_steps=1003, updates=6,
        ...                            pretrain_updates=5000, episodes=4)
        >>> context = RunContext(protocol, counters, phase="training")
        >>> context.phase, context.agent_steps, context.training_agent_steps, context.updates
        ('training', 1003, 3, 6)
    """

    __slots__ = ("_counters", "_phase", "protocol")

    def __init__(self, protocol: RunProtocol, counters: RunCounters, phase: str = "collection") -> None:
        self.protocol = protocol
        self._counters = counters
        self._phase = _checked_phase(phase)

    @property
    def phase(self) -> str:
        """One of :data:`PHASES`."""
        return self._phase

    def set_phase(self, phase: str) -> None:
        """The harness's: enter ``phase``."""
        self._phase = _checked_phase(phase)

    def follow(self, counters: RunCounters) -> None:
        """The harness's: read the counters from ``counters`` from now on (after a resume)."""
        self._counters = counters

    @property
    def env_steps(self) -> int:
        """Env steps of training so far (initial collection included; evaluations not)."""
        return int(self._counters.env_steps)

    @property
    def agent_steps(self) -> int:
        """Agent steps of training so far (initial collection included)."""
        return int(self._counters.agent_steps)

    @property
    def training_agent_steps(self) -> int:
        """Agent steps after the initial collection: DrQ-v2-style schedules count these."""
        return training_agent_steps(self.agent_steps, self.protocol.initial_collect_agent_steps)

    @property
    def updates(self) -> int:
        """Gradient steps of training so far (pre-training not included)."""
        return int(self._counters.updates)

    @property
    def pretrain_updates(self) -> int:
        """Pre-training gradient steps so far."""
        return int(self._counters.pretrain_updates)

    @property
    def episodes(self) -> int:
        """Training episodes finished so far."""
        return int(self._counters.episodes)

    def __repr__(self) -> str:
        return (
            f"RunContext({self.protocol.task!r}, phase={self.phase!r}, env_steps={self.env_steps}, "
            f"agent_steps={self.agent_steps}, updates={self.updates}, "
            f"pretrain_updates={self.pretrain_updates})"
        )


def _checked_phase(phase: str) -> str:
    if phase not in PHASES:
        raise ValueError(f"unknown run phase {phase!r}; the phases are {', '.join(PHASES)}")
    return phase
