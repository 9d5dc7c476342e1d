"""``check-agent``: a short drive of any agent through the contract, before a long run.

It builds the env the agent asks for (``obs_kind``) and the agent through the same seam as ``train``
(:func:`~pisac_bench.harness.run.agent_setup.build_agent`: the same constructor arguments, the agent's
own ``batch_size`` and ``window_agent_steps``), collects random steps into a replay buffer, then
alternates ``act`` and ``update`` for a few agent steps with every action and metric checked,
takes one deterministic action, and round-trips ``state_dict``. An agent with
``bind_run_context`` gets the context a run of the task would give it, kept current through the
check's phases (collection, training, evaluation). The updates run under a
:class:`~pisac_bench.agents.device_audit.DeviceAudit`, so the report also lists the calls in the
agent's ``update`` that would wait for a GPU or make tensors on the default device, even when the
check runs on a CPU.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from pisac_bench.agents.checks import (
    AgentError,
    checked_act,
    checked_bind,
    checked_metrics,
    checked_state_dict,
    checked_update,
)
from pisac_bench.agents.context import RunContext
from pisac_bench.agents.device_audit import DeviceAudit, DeviceFinding
from pisac_bench.agents.registry import resolve_agent_class
from pisac_bench.harness.run.agent_setup import (
    BuiltAgent,
    agent_obs_kind,
    agent_pretrain_updates,
    build_agent,
)
from pisac_bench.harness.run.checkpoint import LoopState, check_state_loads
from pisac_bench.harness.run.config import RunConfig, resolve_run
from pisac_bench.harness.run.setup import EnvFactory, default_env_factory, run_protocol
from pisac_bench.replay import replay_for_spaces
from pisac_bench.tasks import TASKS

__all__ = ["CheckReport", "check_agent"]


@dataclass
class CheckReport:
    """What a check did."""

    agent: str
    task: str
    device: str
    agent_steps: int
    updates: int
    last_metrics: dict[str, float]
    #: Calls in ``update`` that a GPU run would pay for (host reads, data-dependent shapes,
    #: tensors made on the default device); empty for a device-clean update.
    device_findings: list[DeviceFinding] = field(default_factory=list)
    #: Whether the agent took the run context (has ``bind_run_context``).
    binds_run_context: bool = False


def check_agent(
    name: str,
    task: str = "cartpole-swingup",
    *,
    random_agent_steps: int = 20,
    agent_steps: int = 5,
    seed: int = 0,
    device: str | None = None,
    agent_config: dict[str, Any] | None = None,
    env_factory: EnvFactory | None = None,
) -> CheckReport:
    """Drive agent ``name`` for a few agent steps on ``task``.

    ``agent_config`` holds the agent's options, as ``train --agent-config`` passes them.

    Raises:
        AgentError: the agent broke the contract (what it did is in the message).
        ValueError: an unknown agent or task, options the agent refuses, an unusable device.
    """
    env_factory = env_factory or default_env_factory()
    agent_class = resolve_agent_class(name)
    env = env_factory(task, obs=agent_obs_kind(agent_class), seed=seed)
    try:
        built = build_agent(
            agent_class,
            env.observation_space,
            env.action_space,
            seed=seed,
            device=device,
            agent_config=dict(agent_config or {}),
            name=name,
        )
        audit = DeviceAudit()
        context = _check_context(name, task, seed, built, env, random_agent_steps)
        binds = checked_bind(built.agent, context)
        updates, metrics = _drive(built, env, random_agent_steps, agent_steps, context, audit)
    finally:
        env.close()
    return CheckReport(
        name,
        task,
        built.device,
        random_agent_steps + agent_steps,
        updates,
        metrics,
        audit.findings,
        binds,
    )


#: The settings a check of a task outside the protocol table assumes.
_OFF_TABLE_SETTINGS: dict[str, Any] = {
    "initial_collect_agent_steps": 0,
    "updates_per_agent_step": 1,
    "eval_every_env_steps": 1000,
}


def _check_context(
    name: str, task: str, seed: int, built: BuiltAgent, env: Any, random_agent_steps: int
) -> RunContext:
    """The context of the check's own short run, at zero counters.

    The protocol values of a run of ``task`` (a task outside the table: one update per agent step,
    evaluations every 1000 env steps), but the check's collection (``random_agent_steps``) and no
    pre-training, so that the phase and ``training_agent_steps`` agree with what the check does.
    """
    config = RunConfig(name, task, seed=seed)
    if task not in TASKS:
        config = dataclasses.replace(config, **_OFF_TABLE_SETTINGS)
    settings = env.settings
    resolved = resolve_run(
        config,
        built.obs_kind,
        settings.off_protocol_reasons,
        settings.action_repeat,
        agent_pretrain_updates(built.agent, TASKS.get(task)),
    )
    protocol = dataclasses.replace(
        run_protocol(resolved), initial_collect_agent_steps=random_agent_steps, pretrain_updates=0
    )
    return RunContext(protocol, LoopState())


def _drive(
    built: BuiltAgent,
    env: Any,
    random_agent_steps: int,
    agent_steps: int,
    context: RunContext,
    audit: DeviceAudit,
) -> tuple[int, dict[str, float]]:
    """Random steps into a buffer, then act + update; one deterministic act; a state round trip.

    The updates run under ``audit``; ``context``'s phase and counters follow the drive.
    """
    seed = context.protocol.seed
    counters = LoopState()
    context.follow(counters)
    agent, action_space = built.agent, env.action_space
    stack = env.settings.frame_stack if built.obs_kind == "pixels" else None
    capacity = random_agent_steps + agent_steps + 10
    buffer = replay_for_spaces(
        env.observation_space, action_space, capacity, frame_stack=stack, seed=seed
    )
    obs, _ = env.reset()
    buffer.add_reset(obs)
    action_space.seed(seed)
    metrics: dict[str, float] = {}
    updates = 0
    for step in range(random_agent_steps + agent_steps):
        if step < random_agent_steps:
            context.set_phase("collection")
            action = action_space.sample()
        else:
            context.set_phase("training")
            action = checked_act(agent, obs, explore=True, action_space=action_space)
        obs, reward, terminated, truncated, info = env.step(action)
        counters.agent_steps += 1
        counters.env_steps += int(info.get("env_steps", 1))
        buffer.add_step(action, float(reward), terminated, obs)
        if step >= random_agent_steps:  # as in a run: act, step, store, then update
            batch = buffer.sample(built.batch_size, built.window_agent_steps, device=built.device)
            with audit:
                raw = checked_update(agent, batch, read=False)
            metrics = checked_metrics(agent, raw)
            updates += 1
            counters.updates = updates
        if terminated or truncated:
            counters.episodes += 1
            obs, _ = env.reset()
            buffer.add_reset(obs)
    context.set_phase("evaluation")
    checked_act(agent, obs, explore=False, action_space=action_space)
    state = checked_state_dict(agent)
    check_state_loads(agent, state)  # what a checkpoint writes and reads
    try:
        agent.load_state_dict(state)
    except Exception as error:
        raise AgentError(
            f"state_dict round trip of {type(agent).__name__} failed: {type(error).__name__}: {error}"
        ) from error
    return updates, metrics
