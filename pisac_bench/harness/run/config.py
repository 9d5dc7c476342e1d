"""The run config: what to train, on which task, for how long, and how to evaluate it.

Everything not given comes from the protocol table (:mod:`pisac_bench.tasks`). A setting that
differs from the protocol marks the run off-protocol, with the reasons in its record; such runs are
never mixed with protocol runs in a leaderboard.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from pisac_bench.tasks import DEFAULT_PROTOCOL, PROTOCOLS, WRAPPER_SETTINGS, TaskSpec, task_table
from pisac_bench.validation import positive_int

__all__ = [
    "ResolvedRun",
    "RunConfig",
    "check_budget_trains",
    "check_counts",
    "parse_env_steps",
    "resolve_run",
]

#: Replay capacity of the protocol, in slots (about agent steps).
REPLAY_CAPACITY = 100_000


def parse_env_steps(text: str | int) -> int:
    """``"100k"`` -> 100000, ``"1.5m"`` -> 1500000, ``"2500"`` -> 2500.

    Example:
        >>> parse_env_steps("500k")
        500000
    """
    if isinstance(text, int):
        return text
    value = str(text).strip().lower().replace("_", "")
    scale = {"k": 1_000, "m": 1_000_000}.get(value[-1:], 1)
    number = value[:-1] if scale > 1 else value
    try:
        steps = float(number) * scale
    except ValueError:
        raise ValueError(f"cannot read {text!r} as env steps; write e.g. 100k, 500k or 2500") from None
    if steps != int(steps) or steps < 1:
        raise ValueError(f"env steps must be a positive whole number, got {text!r}")
    return int(steps)


#: RunConfig fields that do not change a run's results (the budget may also grow on resume).
NOT_IDENTITY = (
    "budget_env_steps",
    "device",
    "eval_workers",
    "tensorboard",
    "video_env_steps",
    "checkpoint_every_env_steps",
    "metrics_every_updates",
    "torch_threads",
    "max_wall_s",
)
#: Identity fields added after the first records: left out of the identity at these defaults, so
#: the records made before them keep theirs.
IDENTITY_DEFAULTS: dict[str, Any] = {
    "protocol": DEFAULT_PROTOCOL,
    "init_representation": None,
    "numerics": "fast",
    "updates_every_agent_steps": None,
}

#: The protocol's update interval: update points after every training agent step (the task table
#: has no other; PI-SAC, SAC, CURL and DrQ all train after every agent step).
PROTOCOL_UPDATES_EVERY_AGENT_STEPS = 1


@dataclass
class RunConfig:
    """One training run. Fields left ``None`` take the protocol's value for the task."""

    agent: str
    """A registered agent name (pisac, sac, state-sac) or package.module:Class."""
    task: str
    """A benchmark task (cheetah-run) or another dm_control suite task (off-protocol)."""
    seed: int = 0
    """The run seed; the train/eval/agent seed streams derive from it (pisac_bench.seeding)."""
    budget_env_steps: int = 100_000
    """Env steps to train for (initial collection included)."""
    device: str | None = None
    """cpu, cuda or cuda:N; not given (None): CUDA when present, else the CPU."""
    agent_config: dict[str, Any] = field(default_factory=dict)
    """Options of the agent's constructor, e.g. bf16=true batch_size=128 (JSON values)."""
    env_overrides: dict[str, Any] = field(default_factory=dict)
    """make_env overrides, e.g. action_repeat=2 (also frame_stack, image_size, camera_id): off-protocol."""
    protocol: str = DEFAULT_PROTOCOL
    """The protocol: pisac (the paper's main results) or representation (its Representation PI-SAC
    runs: action repeat 2, 1000 initial collection agent steps and no CEB pre-training on every
    task). Runs of different protocols never share a leaderboard."""
    init_representation: str | None = None
    """Task transfer: a run directory of a Representation PI-SAC agent whose conv encoder and z_e^det
    heads this run loads and keeps frozen (the agent must be a pisac-rep-* one)."""
    initial_collect_agent_steps: int | None = None
    """Random-policy agent steps before training (protocol: the task's)."""
    updates_per_agent_step: int | None = None
    """Gradient steps per agent step after the collection (protocol: the task's); with
    updates_every_agent_steps K, gradient steps at every K-th agent step."""
    updates_every_agent_steps: int | None = None
    """A fractional update rate: update only after every K-th training agent step (DrQ-v2 trains
    after every second: 2, with updates_per_agent_step 1); protocol: 1, off-protocol otherwise."""
    eval_every_env_steps: int | None = None
    """Evaluation interval (protocol: the task's)."""
    pretrain_updates: int | None = None
    """Pre-training gradient steps after the collection (protocol: what the agent asks for the task)."""
    eval_episodes: int = 10
    """Episodes per evaluation (protocol: 10)."""
    eval_workers: int | None = None
    """Evaluation worker processes; not given: one per core (up to the episodes) for pixels, 0 for states."""
    checkpoint_every_env_steps: int = 10_000
    """A checkpoint at the first episode end after every this many env steps, and at the end."""
    metrics_every_updates: int = 100
    """Training metrics are averaged and written (and checked for NaN) every this many updates."""
    replay_capacity: int = REPLAY_CAPACITY
    """Replay buffer slots (protocol: 100k)."""
    torch_threads: int | None = None
    """torch intra-op threads; not given: torch's default (one per core). Give each of several
    concurrent runs on one machine its share (cores / runs): oversubscribed threads spin and slow
    every run down. It holds while :func:`train` runs; the caller's count is back afterwards."""
    tensorboard: bool = False
    """Also log metrics and evaluations to run_dir/tensorboard (needs the tensorboard package)."""
    max_wall_s: float | None = None
    """Stop within this many seconds of this session, checkpointed, at the last episode end
    before the limit (the next episode's length estimated from the last two; at least one episode
    runs), or inside the pre-training at the last chunk of 100 steps before it; the run stays
    ``running`` and the same command continues it (for time-limited jobs)."""
    video_env_steps: tuple[int, ...] = ()
    """Evaluation points (env steps) at which to record one episode as MP4 (needs opencv)."""
    numerics: str = "fast"
    """fast (each library's fastest kernels for this CPU: repeats bit for bit on this kind of CPU)
    or portable (kernels pinned so the run repeats bit for bit on any x86-64 CPU with AVX2, Intel
    or AMD; fp32, CPU only, slower: pisac_bench.numerics). Part of the run's identity."""

    def identity(self) -> dict[str, Any]:
        """What must match for a run directory to be this run's (the budget may grow)."""
        data = dataclasses.asdict(self)
        for key in NOT_IDENTITY:
            data.pop(key)
        for key, default in IDENTITY_DEFAULTS.items():
            if data[key] == default:
                data.pop(key)
        return data


@dataclass(frozen=True)
class ResolvedRun:
    """A config with every protocol value filled in."""

    config: RunConfig
    spec: TaskSpec | None
    obs_kind: str
    action_repeat: int
    initial_collect_agent_steps: int
    updates_per_agent_step: int
    updates_every_agent_steps: int
    eval_every_env_steps: int
    eval_workers: int
    pretrain_updates: int
    off_protocol_reasons: tuple[str, ...]

    def updates_after_agent_step(self, agent_steps: int) -> int:
        """Gradient steps after the agent step that brought the run to ``agent_steps`` agent steps.

        None during the collection (its last step is followed by the pre-training instead);
        after it, ``updates_per_agent_step`` after every ``updates_every_agent_steps``-th one.

        Example:
            >>> run = resolve_run(RunConfig("sac", "cartpole-swingup", updates_every_agent_steps=2,
            ...                             updates_per_agent_step=1), "pixels", (), 8)
            >>> [run.updates_after_agent_step(n) for n in (1000, 1001, 1002, 1003, 1004)]
            [0, 0, 1, 0, 1]
        """
        training = agent_steps - self.initial_collect_agent_steps
        if training <= 0 or training % self.updates_every_agent_steps:
            return 0
        return self.updates_per_agent_step


def check_counts(config: RunConfig) -> None:
    """The counts and limits of ``config`` that have no protocol value."""
    for name in ("budget_env_steps", "eval_episodes", "checkpoint_every_env_steps"):
        positive_int(getattr(config, name), name)
    positive_int(config.metrics_every_updates, "metrics_every_updates")
    positive_int(config.replay_capacity, "replay_capacity")
    if config.max_wall_s is not None and not config.max_wall_s > 0:
        raise ValueError(f"max_wall_s must be > 0 seconds, got {config.max_wall_s!r}")


def _pick(config: RunConfig, spec: TaskSpec | None, name: str, minimum: int, reasons: list[str]) -> int:
    """The config's ``name``, else the task's protocol value; a differing value is a reason.

    A protocol variant's setting holds for tasks outside the table too.
    """
    value = getattr(config, name)
    protocol = getattr(spec, name) if spec else PROTOCOLS[config.protocol].get(name)
    if value is None:
        if protocol is None:
            raise ValueError(f"{config.task} is not a benchmark task: give {name} explicitly")
        return int(protocol)
    positive_int(value, name, minimum=minimum)
    if protocol is not None and value != protocol:
        reasons.append(f"{name} {value} != protocol {protocol}")
    return int(value)


def resolve_run(
    config: RunConfig,
    obs_kind: str,
    env_off_protocol: tuple[str, ...],
    action_repeat: int,
    agent_pretrain_updates: int = 0,
) -> ResolvedRun:
    """Fill the protocol's values into ``config`` and collect every off-protocol reason of the run.

    ``obs_kind`` is the agent's, ``env_off_protocol`` and ``action_repeat`` those of the env
    ``make_env`` built for it, ``agent_pretrain_updates`` the pre-training steps the agent asks for
    the task (a ``pretrain_updates`` override that differs is off-protocol).

    Example:
        >>> run = resolve_run(RunConfig("pisac", "cartpole-swingup", pretrain_updates=3), "pixels", (), 8, 5000)
        >>> run.pretrain_updates, run.off_protocol_reasons
        (3, ("pretrain_updates 3 != agent's 5000",))
    """
    spec = task_table(config.protocol).get(config.task)
    reasons = list(env_off_protocol)
    check_counts(config)
    pretrain = agent_pretrain_updates
    if config.pretrain_updates is not None:
        pretrain = positive_int(config.pretrain_updates, "pretrain_updates", minimum=0)
        if pretrain != agent_pretrain_updates:
            reasons.append(f"pretrain_updates {pretrain} != agent's {agent_pretrain_updates}")
    picked = {
        name: _pick(config, spec, name, minimum, reasons)
        for name, minimum in (
            ("initial_collect_agent_steps", 0),
            ("updates_per_agent_step", 0),
            ("eval_every_env_steps", 1),
        )
    }
    every = PROTOCOL_UPDATES_EVERY_AGENT_STEPS
    if config.updates_every_agent_steps is not None:
        every = positive_int(config.updates_every_agent_steps, "updates_every_agent_steps")
    for name, value, protocol in (
        ("updates_every_agent_steps", every, PROTOCOL_UPDATES_EVERY_AGENT_STEPS),
        ("eval_episodes", config.eval_episodes, WRAPPER_SETTINGS["eval_episodes"]),
        ("replay_capacity", config.replay_capacity, REPLAY_CAPACITY),
    ):
        if value != protocol:
            reasons.append(f"{name} {value} != protocol {protocol}")
    if config.eval_workers is None:
        cores = os.cpu_count() or 1
        workers = min(cores, config.eval_episodes) if obs_kind == "pixels" and cores > 1 else 0
    else:
        workers = positive_int(config.eval_workers, "eval_workers", minimum=0)
    return ResolvedRun(
        config=config,
        spec=spec,
        obs_kind=obs_kind,
        action_repeat=action_repeat,
        **picked,
        updates_every_agent_steps=every,
        eval_workers=workers,
        pretrain_updates=pretrain,
        off_protocol_reasons=tuple(reasons),
    )


def check_budget_trains(run: ResolvedRun) -> None:
    """Refuse a budget that ends inside the initial random collection.

    Such a run takes no gradient step (and none of the agent's pre-training steps), so it would
    "finish" untrained.

    Raises:
        ValueError: naming the budget, the collection in agent and env steps, and what to give.

    Example:
        >>> run = resolve_run(RunConfig("state-sac", "cartpole-swingup", budget_env_steps=4000), "states", (), 8)
        >>> check_budget_trains(run)
        Traceback (most recent call last):
        ...
        ValueError: the budget of 4,000 env steps ends inside the initial random collection (1,000 agent steps x action repeat 8 = 8,000 env steps): the run would take no gradient step. Give --env-steps above 8,000 (the protocol's milestones are 100k and 500k), or fewer --initial-collect-agent-steps
    """
    budget = run.config.budget_env_steps
    collect_env_steps = run.initial_collect_agent_steps * run.action_repeat
    every = run.updates_every_agent_steps
    first_update_env_steps = collect_env_steps + every * run.action_repeat
    if budget > collect_env_steps and (every == 1 or budget >= first_update_env_steps):
        return
    if budget > collect_env_steps:
        raise ValueError(
            f"the budget of {budget:,} env steps ends before the first update point: the initial "
            f"collection takes {collect_env_steps:,} env steps and updates_every_agent_steps "
            f"{every} puts the first gradient step {every} agent steps (x action repeat "
            f"{run.action_repeat}) after it, at {first_update_env_steps:,} env steps. Give "
            f"--env-steps of at least {first_update_env_steps:,}"
        )
    pretrain = (
        f" and none of its {run.pretrain_updates:,} pre-training steps" if run.pretrain_updates else ""
    )
    raise ValueError(
        f"the budget of {budget:,} env steps ends inside the initial random collection "
        f"({run.initial_collect_agent_steps:,} agent steps x action repeat {run.action_repeat} = "
        f"{collect_env_steps:,} env steps): the run would take no gradient step{pretrain}. Give "
        f"--env-steps above {collect_env_steps:,} (the protocol's milestones are 100k and 500k), "
        "or fewer --initial-collect-agent-steps"
    )
