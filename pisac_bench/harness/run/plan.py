"""Resolve first, build second: everything a run is, decided from its config alone.

:func:`plan_run` is pure: it resolves the agent class (once, for the whole run), the env settings
(task, overrides, protocol variant), the counts, the protocol values with every off-protocol reason,
the evaluation schedule, the video points, the transfer target and (for an agent that declares its
options' dataclass) the agent's options, and it builds and writes nothing. So a bad input is
refused before a MuJoCo env, a renderer or a run directory exists.
:func:`pisac_bench.harness.run.setup.build_run` then builds the run's objects from the plan.

One value needs the built agent: the pre-training steps it asks for its task (its
``pretrain_updates(task)``), which :meth:`RunPlan.resolved_for` fills in.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from pisac_bench import seeding
from pisac_bench.harness.evaluation.run_evals import check_video_points
from pisac_bench.harness.run.config import (
    ResolvedRun,
    RunConfig,
    check_budget_trains,
    check_counts,
    resolve_run,
)
from pisac_bench.harness.run.schedule import EvalSchedule
from pisac_bench.harness.run.transfer import check_target, frozen_agent_config
from pisac_bench.tasks import DEFAULT_PROTOCOL
from pisac_bench.wrappers.settings import EnvSettings

__all__ = ["RunPlan", "env_kwargs", "plan_run"]


@dataclass(frozen=True)
class RunPlan:
    """A run resolved from its config, before anything is built (:func:`plan_run`)."""

    config: RunConfig
    agent_class: type
    """The agent's class, resolved once from ``config.agent``."""
    agent_class_name: str
    """``module:QualifiedName`` of :attr:`agent_class`."""
    obs_kind: str
    """``"pixels"`` or ``"states"``: the agent's observations."""
    env_settings: EnvSettings
    """The training and evaluation envs' settings (action repeat, frame stack, image size)."""
    env_kwargs: Mapping[str, Any]
    """The env factory's keyword arguments (:func:`env_kwargs`)."""
    agent_config: Mapping[str, Any]
    """The options the agent's constructor gets (a transfer run's ``frozen_representation``)."""
    resolved: ResolvedRun
    """The protocol values and off-protocol reasons; its ``pretrain_updates`` is the config's
    override (0 without one) until :meth:`resolved_for` has the agent's own."""
    schedule: EvalSchedule
    video_env_steps: frozenset[int]
    """The evaluation points that also film an episode."""
    train_env_seed: int
    """The training env's seed (:func:`pisac_bench.seeding.train_env_seed`)."""
    agent_seed: int
    """The agent's seed (:func:`pisac_bench.seeding.agent_seed`); its replay buffer's is + 1."""

    def resolved_for(self, agent_pretrain_updates: int) -> ResolvedRun:
        """:attr:`resolved` with the pre-training steps the built agent asks for its task.

        A ``pretrain_updates`` override that differs from them is off-protocol.
        """
        settings = self.env_settings
        return resolve_run(
            self.config,
            self.obs_kind,
            settings.off_protocol_reasons,
            settings.action_repeat,
            agent_pretrain_updates,
        )


def env_kwargs(config: RunConfig) -> dict[str, Any]:
    """The env factory's keyword arguments of a run: its overrides, and a protocol variant.

    The default protocol is not passed, so factories that predate variants keep working.

    >>> env_kwargs(RunConfig("sac", "cartpole-swingup", env_overrides={"image_size": 64}))
    {'image_size': 64}
    >>> env_kwargs(RunConfig("pisac-rep-both", "cartpole-swingup", protocol="representation"))
    {'protocol': 'representation'}
    """
    variant = {} if config.protocol == DEFAULT_PROTOCOL else {"protocol": config.protocol}
    return {**config.env_overrides, **variant}


def plan_run(config: RunConfig, *, collection_only: bool = False) -> RunPlan:
    """Resolve ``config`` into a :class:`RunPlan`; builds and writes nothing.

    ``collection_only`` allows a budget that ends inside the initial random collection (a
    verification of a record's first evaluations); otherwise
    :func:`~pisac_bench.harness.run.config.check_budget_trains` refuses it.

    Raises:
        ValueError: an unknown agent or task, a bad count, env override, video point, transfer
            target or (for an agent with a ``config_class``) option, or a budget that trains nothing.
        TypeError: the named class is not an agent.
    """
    from pisac_bench.agents.checks import class_path
    from pisac_bench.agents.options import config_from_options
    from pisac_bench.agents.registry import resolve_agent_class
    from pisac_bench.harness.run.agent_setup import agent_obs_kind
    from pisac_bench.wrappers import resolve_env_settings

    agent_class = resolve_agent_class(config.agent)
    obs_kind = agent_obs_kind(agent_class)
    check_counts(config)
    kwargs = env_kwargs(config)
    settings = resolve_env_settings(config.task, obs=obs_kind, **kwargs)  # type: ignore[arg-type]
    pretrain_override = config.pretrain_updates if config.pretrain_updates is not None else 0
    resolved = resolve_run(
        config, obs_kind, settings.off_protocol_reasons, settings.action_repeat, pretrain_override
    )
    if not collection_only:
        check_budget_trains(resolved)
    schedule = EvalSchedule(
        resolved.eval_every_env_steps, config.budget_env_steps, settings.action_repeat
    )
    video_env_steps = check_video_points(config.video_env_steps, schedule)
    check_target(config, agent_class)
    agent_config = frozen_agent_config(config)
    options_class = getattr(agent_class, "config_class", None)
    if dataclasses.is_dataclass(options_class) and isinstance(options_class, type):
        try:
            config_from_options(options_class, agent_config)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"agent {config.agent!r} refused its options {config.agent_config}: {error}"
            ) from error
    return RunPlan(
        config=config,
        agent_class=agent_class,
        agent_class_name=class_path(agent_class),
        obs_kind=obs_kind,
        env_settings=settings,
        env_kwargs=MappingProxyType(kwargs),
        agent_config=MappingProxyType(dict(agent_config)),
        resolved=resolved,
        schedule=schedule,
        video_env_steps=video_env_steps,
        train_env_seed=seeding.train_env_seed(config.seed),
        agent_seed=seeding.agent_seed(config.seed),
    )
