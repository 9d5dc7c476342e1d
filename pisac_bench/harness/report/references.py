"""Published scores to draw beside a report's runs, from a leaderboard's reference entries."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pisac_bench.tasks import task_table

__all__ = ["ReferenceScore", "reference_scores"]


@dataclass(frozen=True)
class ReferenceScore:
    """A published score to show beside a task's runs.

    Who, at which budget, mean and std, from which of the leaderboard's ``sources``, and the action
    repeat its entry records where that is not the protocol's.
    """

    name: str
    budget_env_steps: int
    mean: float
    std: float | None
    source: str = ""
    action_repeat: int | None = None

    def notes(self) -> str:
        """``drq-dreamer-bench; action repeat 2``: the source and any own action repeat."""
        notes = [self.source] if self.source else []
        if self.action_repeat is not None:
            notes.append(f"action repeat {self.action_repeat}")
        return "; ".join(notes)

    def label(self) -> str:
        """``DrQ (drq-dreamer-bench; action repeat 2)``: the name and its :meth:`notes`."""
        notes = self.notes()
        return f"{self.name} ({notes})" if notes else self.name


def reference_scores(
    entries: Iterable[Mapping[str, Any]], agents: Sequence[str]
) -> dict[str, list[ReferenceScore]]:
    """By task, the leaderboard ``entries`` of the agents named (in the order of ``agents``).

    Each score keeps its source and, where it is not the protocol's, the action repeat its entry
    records.

    Raises:
        ValueError: an agent has no entry; the message lists the file's agents.

    Example:
        >>> entry = {"agent": {"name": "DrQ"}, "task": "cheetah-run", "budget_env_steps": 100000,
        ...          "mean": 344.0, "std": 67.0}
        >>> (score,) = reference_scores([entry], ["DrQ"])["cheetah-run"]
        >>> score
        ReferenceScore(name='DrQ', budget_env_steps=100000, mean=344.0, std=67.0, source='', action_repeat=None)
        >>> entry["provenance"] = {"source": "drq-dreamer-bench"}
        >>> entry["evaluation"] = {"episodes": 10, "action_repeat": 2}
        >>> reference_scores([entry], ["DrQ"])["cheetah-run"][0].label()
        'DrQ (drq-dreamer-bench; action repeat 2)'
    """
    entries = list(entries)
    known = sorted({e["agent"]["name"] for e in entries})
    missing = [a for a in agents if a not in known]
    if missing:
        raise ValueError(f"no reference entries of {missing}; the file's agents: {', '.join(known)}")
    out: dict[str, list[ReferenceScore]] = defaultdict(list)
    protocol_tasks = task_table()
    for agent in agents:
        for e in sorted(
            (e for e in entries if e["agent"]["name"] == agent), key=lambda e: e["budget_env_steps"]
        ):
            std = None if e["std"] is None else float(e["std"])
            repeat = (e.get("evaluation") or {}).get("action_repeat")
            spec = protocol_tasks.get(e["task"])
            if spec is not None and repeat == spec.action_repeat:
                repeat = None  # the protocol's: nothing to say
            out[e["task"]].append(
                ReferenceScore(
                    agent,
                    int(e["budget_env_steps"]),
                    float(e["mean"]),
                    std,
                    source=str((e.get("provenance") or {}).get("source", "")),
                    action_repeat=None if repeat is None else int(repeat),
                )
            )
    return dict(out)
