"""The harness: the evaluation schedule, step units and (later) the train loop."""

from pisac_bench.harness.schedule import (
    EvalSchedule,
    agent_steps_to_env_steps,
    env_steps_to_agent_steps,
)

__all__ = ["EvalSchedule", "agent_steps_to_env_steps", "env_steps_to_agent_steps"]
