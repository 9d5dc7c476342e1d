"""The protocol table: the 9 benchmark tasks of PI-SAC and the settings every wrapper uses.

This module is data. The settings are those of the PI-SAC paper (Lee et al., NeurIPS 2020, section 4.1
and appendix A) and its released code; the README states the protocol.

Units: ``*_agent_steps`` count actions chosen by the agent, ``*_env_steps`` count dm_control control
steps (env steps = agent steps x action repeat), ``*_updates`` count gradient steps.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

from pisac_bench.validation import did_you_mean

__all__ = [
    "DEFAULT_PROTOCOL",
    "PROTOCOLS",
    "PROTOCOL_VERSION",
    "TASKS",
    "WRAPPER_SETTINGS",
    "MILESTONES_ENV_STEPS",
    "TaskSpec",
    "default_camera_id",
    "format_task_table",
    "get_task",
    "max_episode_return",
    "protocol_hash",
    "protocol_record",
    "task_table",
]

#: Bump when anything that changes scores changes (the table, the wrapper settings, evaluation).
PROTOCOL_VERSION = "1.0"

#: Settings shared by every task (the README's protocol).
WRAPPER_SETTINGS: dict[str, int | str | bool] = {
    "image_height": 84,
    "image_width": 84,
    "frame_stack": 3,
    "frame_stack_axis": "channel",
    "pixel_dtype": "uint8",
    "state_dtype": "float32",
    "state_key_order": "suite",
    "episode_env_steps": 1000,
    "time_limit_is_truncation": True,
    "eval_episodes": 10,
    "eval_policy": "deterministic",
}

#: The env steps at which scores are reported.
MILESTONES_ENV_STEPS: tuple[int, ...] = (100_000, 500_000)

#: dm_control suite rewards lie in [0, 1] per control step (``dm_control.utils.rewards.tolerance``).
MAX_REWARD_PER_ENV_STEP = 1.0


def max_episode_return(task: str) -> float:
    """The largest return an episode of a suite task can have: its env steps x the largest reward.

    Every score of a leaderboard lies in ``[0, max_episode_return(task)]``.

    Example:
        >>> max_episode_return("cheetah-run")
        1000.0
    """
    return float(WRAPPER_SETTINGS["episode_env_steps"]) * MAX_REWARD_PER_ENV_STEP


# Camera of the DrQ/CURL/PI-SAC protocol: 0 everywhere, 2 for quadruped (its camera 0 is far away).
_CAMERA_BY_DOMAIN = {"quadruped": 2}


def default_camera_id(domain: str) -> int:
    """Camera id the protocol renders from for a dm_control domain (0, quadruped 2)."""
    return _CAMERA_BY_DOMAIN.get(domain, 0)


@dataclass(frozen=True)
class TaskSpec:
    """One row of the protocol table.

    Attributes:
        name: ``domain-task``, e.g. ``"cheetah-run"``.
        action_repeat: env steps per agent step.
        initial_collect_agent_steps: random-policy agent steps before training starts.
        ceb_pretrain_updates: CEB-only gradient steps after the initial collection (PI-SAC only).
        updates_per_agent_step: gradient steps per agent step ("gs" in the paper).
        eval_every_env_steps: evaluation interval.
        camera_id: the camera pixels are rendered from.
        paper_pisac_100k: the paper's PI-SAC (mean, std) at 100k env steps, Table 1.
        paper_pisac_500k: the paper's PI-SAC (mean, std) at 500k env steps, or None if not reported.
    """

    name: str
    action_repeat: int
    initial_collect_agent_steps: int
    ceb_pretrain_updates: int
    updates_per_agent_step: int
    eval_every_env_steps: int
    camera_id: int
    paper_pisac_100k: tuple[float, float] | None
    paper_pisac_500k: tuple[float, float] | None

    @property
    def domain(self) -> str:
        """The dm_control domain name (``ball_in_cup``)."""
        return self.name.split("-", 1)[0]

    @property
    def task(self) -> str:
        """The dm_control task name (``catch``)."""
        return self.name.split("-", 1)[1]


def _row(name, ar, collect, pretrain, gs, every, p100, p500=None) -> TaskSpec:
    return TaskSpec(
        name=name,
        action_repeat=ar,
        initial_collect_agent_steps=collect,
        ceb_pretrain_updates=pretrain,
        updates_per_agent_step=gs,
        eval_every_env_steps=every,
        camera_id=default_camera_id(name.split("-", 1)[0]),
        paper_pisac_100k=p100,
        paper_pisac_500k=p500,
    )


#: The 9 benchmark tasks (scores from PI-SAC Table 1).
TASKS: dict[str, TaskSpec] = {
    spec.name: spec
    for spec in (
        # PlaNet benchmark (first six).
        _row("cartpole-swingup", 4, 1000, 5000, 2, 1000, (816, 72)),
        _row("cartpole-balance_sparse", 2, 1000, 5000, 2, 1000, (1000, 0)),
        _row("reacher-easy", 4, 1000, 5000, 1, 1000, (758, 167), (950, 45)),
        _row("ball_in_cup-catch", 4, 1000, 5000, 2, 1000, (933, 16)),
        _row("finger-spin", 1, 10000, 0, 2, 1000, (957, 45)),
        _row("cheetah-run", 4, 10000, 10000, 4, 2500, (460, 93), (801, 23)),
        # Dreamer benchmark.
        _row("walker-walk", 2, 10000, 10000, 2, 2500, (514, 89), (946, 18)),
        _row("walker-stand", 2, 10000, 10000, 2, 2500, (942, 21)),
        _row("hopper-stand", 2, 10000, 10000, 2, 2500, (97, 147), (821, 166)),
    )
}


def get_task(name: str) -> TaskSpec:
    """The protocol row of a benchmark task.

    Raises:
        ValueError: the name is not one of the 9 tasks; the message names the closest ones.

    Example:
        >>> get_task("cheetah-run").action_repeat
        4
        >>> get_task("cheetah_run")
        Traceback (most recent call last):
        ...
        ValueError: unknown task 'cheetah_run' (did you mean 'cheetah-run'?). ...
    """
    if not isinstance(name, str):
        raise TypeError(f"task name must be a str like 'cheetah-run', got {type(name).__name__}")
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(
            f"unknown task {name!r}{did_you_mean(name, TASKS)}. "
            f"The benchmark tasks are: {', '.join(TASKS)}. "
            "Names are 'domain-task'. Other dm_control suite tasks can be run off-protocol "
            "by giving their settings explicitly (e.g. make_env('quadruped-walk', action_repeat=2))."
        ) from None


#: The protocol of the paper's main results (Table 1), which every leaderboard follows by default.
DEFAULT_PROTOCOL = "pisac"

#: Protocol variants: the table settings each one replaces on every task. ``representation`` is the
#: setting of the paper's Representation PI-SAC runs (its appendix), chosen there to be comparable
#: with Dreamer: action repeat 2, 1000 initial collection agent steps and no CEB pre-training on
#: every task, with no per-task changes. A variant has no published PI-SAC scores of Table 1.
PROTOCOLS: dict[str, dict[str, int]] = {
    DEFAULT_PROTOCOL: {},
    "representation": {
        "action_repeat": 2,
        "initial_collect_agent_steps": 1000,
        "ceb_pretrain_updates": 0,
    },
}


def task_table(protocol: str = DEFAULT_PROTOCOL) -> dict[str, TaskSpec]:
    """The task table of a protocol: :data:`TASKS` with the variant's settings.

    Raises:
        ValueError: an unknown protocol; the message names the known ones.

    Example:
        >>> task_table("representation")["cheetah-run"].action_repeat
        2
        >>> task_table()["cheetah-run"].action_repeat
        4
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; the protocols are: {', '.join(PROTOCOLS)}")
    changes = PROTOCOLS[protocol]
    if not changes:
        return TASKS
    return {
        name: dataclasses.replace(spec, **changes, paper_pisac_100k=None, paper_pisac_500k=None)  # type: ignore[arg-type]
        for name, spec in TASKS.items()
    }


def protocol_hash(protocol: str = DEFAULT_PROTOCOL) -> str:
    """A stable hash (sha256 hex, 16 chars) of a protocol's task table, wrapper settings and milestones.

    It depends only on the values above, never on dict order or Python version; a variant's hash
    also covers its name.
    """
    payload: dict[str, object] = {
        "version": PROTOCOL_VERSION,
        "tasks": {name: dataclasses.asdict(spec) for name, spec in sorted(task_table(protocol).items())},
        "wrapper": dict(sorted(WRAPPER_SETTINGS.items())),
        "milestones_env_steps": list(MILESTONES_ENV_STEPS),
    }
    if protocol != DEFAULT_PROTOCOL:
        payload["variant"] = protocol
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def protocol_record(protocol: str) -> dict[str, str]:
    """A record's ``protocol``: version and hash, and the variant's name unless it is the default.

    Example:
        >>> protocol_record("pisac")
        {'version': '1.0', 'hash': 'ede7c2a2d8c6c668'}
    """
    record = {"version": PROTOCOL_VERSION, "hash": protocol_hash(protocol)}
    return record if protocol == DEFAULT_PROTOCOL else {**record, "name": protocol}


def _fmt_score(score: tuple[float, float] | None) -> str:
    from pisac_bench.stats import format_mean_std

    return "-" if score is None else format_mean_std(*score)


def format_task_table() -> str:
    """The protocol table as Markdown."""
    header = (
        "| task | action repeat | collect (agent steps) | CEB pre-train (updates) | "
        "updates / agent step | eval every (env steps) | camera | PI-SAC 100k | PI-SAC 500k |"
    )
    lines = [header, "|" + " --- |" * 9]
    for spec in TASKS.values():
        lines.append(
            f"| {spec.name} | {spec.action_repeat} | {spec.initial_collect_agent_steps} | "
            f"{spec.ceb_pretrain_updates} | {spec.updates_per_agent_step} | "
            f"{spec.eval_every_env_steps} | {spec.camera_id} | "
            f"{_fmt_score(spec.paper_pisac_100k)} | {_fmt_score(spec.paper_pisac_500k)} |"
        )
    lines.append("")
    lines.append(f"protocol {PROTOCOL_VERSION}, hash {protocol_hash()}; episodes are 1000 env steps")
    return "\n".join(lines)
