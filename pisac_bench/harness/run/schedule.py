"""Step units and the evaluation schedule.

This is the one place where env steps and agent steps are converted (env steps = agent steps x
action repeat), and where the env steps of the evaluations are decided: at env step 0, then every
``eval_every_env_steps``, up to the budget. Every multiple of the interval is an evaluation point, so
the milestones (100k and 500k env steps) are evaluated exactly whenever the budget reaches them.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from pisac_bench.tasks import MILESTONES_ENV_STEPS, TaskSpec
from pisac_bench.validation import positive_int

__all__ = ["EvalSchedule", "agent_steps_to_env_steps", "env_steps_to_agent_steps"]


def agent_steps_to_env_steps(agent_steps: int, action_repeat: int) -> int:
    """Env steps taken by ``agent_steps`` actions at an action repeat.

    Example:
        >>> agent_steps_to_env_steps(250, 4)
        1000
    """
    positive_int(action_repeat, "action_repeat")
    if agent_steps < 0:
        raise ValueError(f"agent_steps must be >= 0, got {agent_steps}")
    return agent_steps * action_repeat


def env_steps_to_agent_steps(env_steps: int, action_repeat: int) -> int:
    """Agent steps that make exactly ``env_steps`` env steps.

    Raises:
        ValueError: ``env_steps`` is negative or not a multiple of the action repeat.

    Example:
        >>> env_steps_to_agent_steps(100_000, 4)
        25000
    """
    positive_int(action_repeat, "action_repeat")
    if env_steps < 0:
        raise ValueError(f"env_steps must be >= 0, got {env_steps}")
    if env_steps % action_repeat:
        raise ValueError(
            f"{env_steps} env steps is not a whole number of agent steps at action repeat "
            f"{action_repeat}; use a multiple of {action_repeat}"
        )
    return env_steps // action_repeat


@dataclass(frozen=True)
class EvalSchedule:
    """The env steps at which a run is evaluated: 0, then every ``eval_every_env_steps``.

    Args:
        eval_every_env_steps: the interval; must be a multiple of the action repeat and divide
            every milestone (100k, 500k), so that milestones are evaluated exactly.
        budget_env_steps: the last env step of the run (inclusive).
        action_repeat: env steps per agent step.

    Example:
        >>> from pisac_bench.tasks import get_task
        >>> s = EvalSchedule.for_task(get_task("cheetah-run"), budget_env_steps=10_000)
        >>> list(s.env_steps())
        [0, 2500, 5000, 7500, 10000]
        >>> s.agent_steps_at(2500)
        625
        >>> EvalSchedule.for_task(get_task("walker-walk"), 500_000).milestones_env_steps()
        (100000, 500000)
    """

    eval_every_env_steps: int
    budget_env_steps: int
    action_repeat: int

    def __post_init__(self) -> None:
        positive_int(self.eval_every_env_steps, "eval_every_env_steps")
        positive_int(self.budget_env_steps, "budget_env_steps")
        positive_int(self.action_repeat, "action_repeat")
        env_steps_to_agent_steps(self.eval_every_env_steps, self.action_repeat)
        env_steps_to_agent_steps(self.budget_env_steps, self.action_repeat)
        for milestone in MILESTONES_ENV_STEPS:
            if milestone % self.eval_every_env_steps:
                raise ValueError(
                    f"eval_every_env_steps={self.eval_every_env_steps} does not divide the "
                    f"{milestone}-env-step milestone; choose a divisor of {milestone}"
                )

    @classmethod
    def for_task(cls, spec: TaskSpec, budget_env_steps: int) -> EvalSchedule:
        """The protocol schedule of a task up to a budget."""
        return cls(spec.eval_every_env_steps, budget_env_steps, spec.action_repeat)

    def env_steps(self) -> Iterator[int]:
        """Every evaluation point in env steps, ascending, from 0 to the budget inclusive."""
        return iter(range(0, self.budget_env_steps + 1, self.eval_every_env_steps))

    def agent_steps_at(self, env_steps: int) -> int:
        """The agent step count at an env step count (exact)."""
        return env_steps_to_agent_steps(env_steps, self.action_repeat)

    def remaining(self, env_steps: int, agent_steps: int) -> tuple[int, int]:
        """``(agent steps, evaluations)`` left after ``env_steps`` (``agent_steps``) to the budget.

        >>> EvalSchedule(10_000, 100_000, 4).remaining(20_000, 5_000)
        (20000, 8)
        """
        left_agent_steps = self.agent_steps_at(self.budget_env_steps) - agent_steps
        return left_agent_steps, sum(1 for e in self.env_steps() if e > env_steps)

    def is_eval_point(self, env_steps: int) -> bool:
        """Whether an evaluation happens once ``env_steps`` env steps have been taken."""
        return 0 <= env_steps <= self.budget_env_steps and env_steps % self.eval_every_env_steps == 0

    def milestones_env_steps(self) -> tuple[int, ...]:
        """The milestones (100k, 500k) within the budget."""
        return tuple(m for m in MILESTONES_ENV_STEPS if m <= self.budget_env_steps)
