"""The runs a report reads: each run record's config, evaluations and state (:class:`RunData`)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pisac_bench.harness.records.run_record import RunRecord, find_runs
from pisac_bench.harness.records.types import ConfigRecord, EvalEntry
from pisac_bench.tasks import DEFAULT_PROTOCOL, TaskSpec, task_table

__all__ = ["RunData", "load_runs"]


@dataclass
class RunData:
    """What the report needs of one run."""

    path: Path
    agent: str
    task: str
    seed: int
    status: str
    reason: str | None
    evals: list[EvalEntry]
    off_protocol: bool
    protocol: str = DEFAULT_PROTOCOL
    """The protocol (variant) the run followed."""

    @property
    def task_label(self) -> str:
        """The task as the report shows it: with the protocol when it is a variant."""
        return (
            self.task if self.protocol == DEFAULT_PROTOCOL else f"{self.task} ({self.protocol} protocol)"
        )

    @property
    def file_stem(self) -> str:
        """The task as the report's files name it: ``TASK``, or ``TASK-PROTOCOL`` for a variant."""
        return self.task if self.protocol == DEFAULT_PROTOCOL else f"{self.task}-{self.protocol}"

    @property
    def spec(self) -> TaskSpec | None:
        """The task's row in the run's protocol table (None off the table)."""
        return task_table(self.protocol).get(self.task)

    def milestone(self, env_steps: int) -> float | None:
        """Mean of the episode returns of the evaluation at exactly ``env_steps``, if there is one."""
        for entry in self.evals:
            if entry["env_steps"] == env_steps:
                return float(np.mean(entry["returns"]))
        return None


def _agent_label(config: ConfigRecord) -> str:
    """The agent as the report names it.

    A transfer run names its frozen source too, and a run trained outside the harness its origin
    (``random-search (own loop)``).
    """
    agent = str(config["config"]["agent"])
    origin = config.get("origin")
    if origin:
        agent = f"{agent} ({str(origin.get('kind', 'outside the harness')).replace('_', ' ')})"
    source = config.get("init_representation")
    if source is None:
        return agent
    return f"{agent} on {source['agent']}'s {source['task']} representation (frozen)"


def load_runs(paths: Iterable[str | Path]) -> list[RunData]:
    """Load every run record under ``paths``."""
    runs = []
    for path in find_runs(paths):
        record = RunRecord(path)
        config, summary = record.config(), record.summary()
        record.checked_milestones()  # the scores shown are those of evals.json's episode returns
        cfg = config["config"]
        runs.append(
            RunData(
                path=path,
                agent=_agent_label(config),
                task=cfg["task"],
                seed=int(cfg["seed"]),
                status=summary.get("status", "running"),
                reason=summary.get("reason"),
                evals=record.evals(),
                off_protocol=bool(config.get("off_protocol_reasons")),
                protocol=str(config.get("protocol", {}).get("name", DEFAULT_PROTOCOL)),
            )
        )
    return runs
