"""The wiring of one run: its env, agent, replay buffer and evaluator, and its record dicts.

:func:`build_run` builds a run from its plan (:func:`~pisac_bench.harness.run.plan.plan_run`,
which resolved and checked everything a config says before this builds anything) and writes
nothing, so an agent that fails in its constructor leaves no run directory behind.
"""

from __future__ import annotations

import dataclasses
import platform
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np

from pisac_bench.agents.context import RunContext, RunProtocol
from pisac_bench.agents.device import torch_threads
from pisac_bench.doctor import compute_info, gl_info, package_versions
from pisac_bench.harness.evaluation.run_evals import RunEvaluator
from pisac_bench.harness.records.types import ConfigRecord, EvalEntry, RunSummary
from pisac_bench.harness.run.agent_setup import (
    BuiltAgent,
    agent_pretrain_updates,
    build_agent,
)
from pisac_bench.harness.run.checkpoint import LoopState
from pisac_bench.harness.run.config import ResolvedRun, RunConfig
from pisac_bench.harness.run.plan import RunPlan
from pisac_bench.harness.run.prefetch import BatchPrefetcher
from pisac_bench.harness.run.schedule import EvalSchedule
from pisac_bench.numerics import numerics_record
from pisac_bench.replay import ReplayBuffer, replay_for_spaces
from pisac_bench.tasks import protocol_record, task_table
from pisac_bench.wrappers.settings import EnvSettings

__all__ = [
    "EnvFactory",
    "HarnessEnv",
    "Run",
    "RunState",
    "build_run",
    "config_record",
    "default_env_factory",
    "run_protocol",
    "run_summary",
    "summary_record",
]


class HarnessEnv(Protocol):
    """What the harness uses of a training env (:class:`~pisac_bench.wrappers.ProtocolEnv`).

    ``reset(seed=None)`` and ``step(action)`` as Gymnasium's, with ``info["env_steps"]`` the env
    steps a step took.
    """

    @property
    def observation_space(self) -> Any:
        """The observation space."""

    @property
    def action_space(self) -> Any:
        """The action space."""

    @property
    def settings(self) -> EnvSettings:
        """The resolved settings."""

    def reset(self, *args: Any, **kwargs: Any) -> Any:
        """Start an episode: ``(obs, info)``."""

    def step(self, *args: Any, **kwargs: Any) -> Any:
        """One agent step: ``(obs, reward, terminated, truncated, info)``."""

    def task_random_state(self) -> list[Any]:
        """The task's random state as plain values (for checkpoints)."""

    def set_task_random_state(self, state: list[Any]) -> None:
        """Restore :meth:`task_random_state`."""

    def close(self) -> None:
        """Release the env."""


#: Builds an env as :func:`pisac_bench.wrappers.make_env` does: ``(task, *, obs, seed, **overrides)``.
EnvFactory = Callable[..., HarnessEnv]


@dataclass
class RunState:
    """What changes as a run goes: its counters, evaluations, context and transfer source."""

    loop: LoopState
    context: RunContext
    """What the agent is told of the run (its ``bind_run_context``); follows ``loop``."""
    evals: list[EvalEntry] = field(default_factory=list)
    transfer: dict[str, Any] | None = None
    """The source of a frozen representation (``--init-representation``), once loaded."""


@dataclass(frozen=True)
class Run:
    """One run's objects, built once from its plan by :func:`build_run`, and its :class:`RunState`.

    The train loop drives the objects and changes only ``state`` (a resume replaces its counters
    and evaluations with the checkpoint's).
    """

    plan: RunPlan
    resolved: ResolvedRun
    """The plan's protocol values with the built agent's pre-training steps."""
    env: HarnessEnv
    built: BuiltAgent
    buffer: ReplayBuffer
    evaluator: RunEvaluator
    action_rng: np.random.Generator
    prefetcher: BatchPrefetcher
    state: RunState

    @property
    def config(self) -> RunConfig:
        """The run's config (the plan's)."""
        return self.plan.config

    @property
    def schedule(self) -> EvalSchedule:
        """The evaluation schedule (the plan's)."""
        return self.plan.schedule

    @property
    def name(self) -> str:
        """``agent task seed N``, for progress output."""
        return f"{self.config.agent} {self.config.task} seed {self.config.seed}"

    def random_action(self) -> np.ndarray:
        """A uniform random action of the collection (from the run's own stream)."""
        space = self.env.action_space
        return np.asarray(self.action_rng.uniform(space.low, space.high), dtype=np.float32)

    def close(self) -> None:
        """Close the evaluator, the sampler thread and the env."""
        self.evaluator.close()
        self.prefetcher.close()
        self.env.close()


def build_run(plan: RunPlan, run_dir: Path, env_factory: EnvFactory | None = None) -> Run:
    """Build a planned run's objects (:func:`~pisac_bench.harness.run.plan.plan_run`); writes no file.

    The training env, the agent (of the plan's class), the replay buffer, the evaluator and the
    batch prefetcher. ``env_factory`` builds the training and evaluation envs (default
    ``make_env``; tests pass fakes).

    Raises:
        ValueError: options the agent's constructor refuses, an unusable device.
        AgentError: the agent's constructor failed, or broke the contract.
    """
    env_factory = env_factory or default_env_factory()
    env = env_factory(plan.config.task, obs=plan.obs_kind, seed=plan.train_env_seed, **plan.env_kwargs)
    try:
        return _assemble(plan, Path(run_dir), env, env_factory)
    except BaseException:
        env.close()
        raise


def default_env_factory() -> EnvFactory:
    """:func:`pisac_bench.wrappers.make_env`, the protocol's env factory."""
    from pisac_bench.wrappers import make_env

    return cast(EnvFactory, make_env)


def _assemble(plan: RunPlan, run_dir: Path, env: HarnessEnv, env_factory: EnvFactory) -> Run:
    config = plan.config
    built = build_agent(
        plan.agent_class,
        env.observation_space,
        env.action_space,
        seed=plan.agent_seed,
        device=config.device,
        agent_config=dict(plan.agent_config),
        name=config.agent,
    )
    asked = agent_pretrain_updates(built.agent, task_table(config.protocol).get(config.task))
    resolved = plan.resolved_for(asked)
    evaluator = RunEvaluator(
        (config.task, plan.obs_kind, dict(plan.env_kwargs)),
        env_factory,
        workers=resolved.eval_workers,
        episodes=config.eval_episodes,
        run_seed=config.seed,
        schedule=plan.schedule,
        video_env_steps=plan.video_env_steps,
        run_dir=run_dir,
    )
    frame_stack = env.settings.frame_stack if plan.obs_kind == "pixels" else None
    buffer = replay_for_spaces(
        env.observation_space,
        env.action_space,
        config.replay_capacity,
        frame_stack=frame_stack,
        seed=plan.agent_seed + 1,
    )
    loop = LoopState(next_checkpoint_env_steps=config.checkpoint_every_env_steps)
    return Run(
        plan=plan,
        resolved=resolved,
        env=env,
        built=built,
        buffer=buffer,
        evaluator=evaluator,
        action_rng=np.random.default_rng(plan.train_env_seed + 1),
        prefetcher=BatchPrefetcher(buffer, built.batch_size, built.window_agent_steps, built.device),
        state=RunState(loop=loop, context=RunContext(run_protocol(resolved), loop)),
    )


def run_protocol(resolved: ResolvedRun) -> RunProtocol:
    """The resolved settings an agent is told of (:class:`~pisac_bench.agents.context.RunProtocol`)."""
    config = resolved.config
    return RunProtocol(
        task=config.task,
        protocol=config.protocol,
        seed=config.seed,
        budget_env_steps=config.budget_env_steps,
        obs_kind=resolved.obs_kind,
        action_repeat=resolved.action_repeat,
        initial_collect_agent_steps=resolved.initial_collect_agent_steps,
        pretrain_updates=resolved.pretrain_updates,
        updates_per_agent_step=resolved.updates_per_agent_step,
        updates_every_agent_steps=resolved.updates_every_agent_steps,
        eval_every_env_steps=resolved.eval_every_env_steps,
        eval_episodes=config.eval_episodes,
        off_protocol_reasons=resolved.off_protocol_reasons,
    )


def config_record(run: Run) -> ConfigRecord:
    """``config.json`` of a run: identity, config, resolved protocol values, versions, device."""
    resolved, config, built = run.resolved, run.config, run.built
    record: ConfigRecord = {
        "identity": config.identity(),
        "config": dataclasses.asdict(config),
        "resolved": {
            "obs_kind": resolved.obs_kind,
            "action_repeat": resolved.action_repeat,
            "initial_collect_agent_steps": resolved.initial_collect_agent_steps,
            "updates_per_agent_step": resolved.updates_per_agent_step,
            "updates_every_agent_steps": resolved.updates_every_agent_steps,
            "eval_every_env_steps": resolved.eval_every_env_steps,
            "eval_episodes": config.eval_episodes,
            "eval_workers": resolved.eval_workers,
            "pretrain_updates": resolved.pretrain_updates,
            "batch_size": built.batch_size,
            "window_agent_steps": built.window_agent_steps,
            "milestones_env_steps": list(run.schedule.milestones_env_steps()),
        },
        "agent_class": built.agent_class,
        "protocol": protocol_record(config.protocol),
        "off_protocol_reasons": list(resolved.off_protocol_reasons),
        "versions": package_versions(),
        "device": built.device,
        "compute": compute_info(built.device),
        "render": gl_info(run.env) if resolved.obs_kind == "pixels" else {"mujoco_gl": None},
        "dtype": "bf16" if config.agent_config.get("bf16") else "fp32",
        "torch_threads": torch_threads(),
        "numerics": numerics_record(config.numerics),
        "machine": {"platform": platform.platform(), "processor": platform.processor()},
    }
    if run.state.transfer is not None:
        record["init_representation"] = run.state.transfer
    return record


def run_summary(run: Run, status: str, timing: dict[str, Any], reason: str | None = None) -> RunSummary:
    """``summary.json`` of a run now; ``timing`` is :meth:`RunClock.summary_fields`."""
    off_protocol = bool(run.resolved.off_protocol_reasons)
    return summary_record(
        run.config, run.state.loop, run.state.evals, off_protocol, timing, status, reason
    )


def summary_record(
    config: RunConfig,
    counters: LoopState,
    evals: list[EvalEntry],
    off_protocol: bool,
    timing: dict[str, Any],
    status: str,
    reason: str | None = None,
) -> RunSummary:
    """``summary.json`` of a run of ``config`` at ``counters`` with ``evals``.

    Both ``train``'s and an own loop's (:mod:`pisac_bench.own_loop`); ``timing`` gives the
    ``*_this_session`` fields.
    """
    return {
        "status": status,
        "reason": reason,
        "agent": config.agent,
        "task": config.task,
        "seed": config.seed,
        "budget_env_steps": config.budget_env_steps,
        "env_steps": counters.env_steps,
        "agent_steps": counters.agent_steps,
        "updates": counters.updates,
        "evals": len(evals),
        "last_eval_mean_return": evals[-1]["mean_return"] if evals else None,
        "milestones": {str(e["env_steps"]): e["mean_return"] for e in evals if e["milestone"]},
        "off_protocol": off_protocol,
        "wall_s_this_session": timing["wall_s_this_session"],
        "train_agent_steps_per_s_this_session": timing["train_agent_steps_per_s_this_session"],
        "eval_wall_s_this_session": timing["eval_wall_s_this_session"],
    }
