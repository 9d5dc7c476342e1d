"""Aggregates over tasks with rliable (Agarwal et al., NeurIPS 2021), and exports.

Scores are normalized by 1000 (the maximum return of every DMC task). An agent's score matrix is
``(runs, tasks)``: one row per seed, one column per task, built from entries with per-seed scores.
rliable needs the same number of runs on every task of a matrix: where an agent has more seeds on
some tasks, the matrix keeps the first ``min`` seeds (in seed order) of each task and says so.

Example:
    >>> import numpy as np
    >>> m = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8]])
    >>> point = aggregate_point(m)
    >>> [round(float(point[k]), 4) for k in ("IQM", "Mean", "Median", "Optimality gap")]
    [0.45, 0.45, 0.45, 0.55]
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "METRICS",
    "NORMALIZER",
    "AgentMatrix",
    "Interval",
    "agent_label",
    "aggregate_intervals",
    "aggregate_point",
    "bootstrap_estimates",
    "model_index",
    "probability_of_improvement",
    "score_matrices",
]

#: Returns are divided by this before aggregating (DMC returns lie in [0, 1000]).
NORMALIZER = 1000.0
METRICS = ("IQM", "Mean", "Median", "Optimality gap")


@dataclass(frozen=True)
class Interval:
    """A point estimate and its 95% stratified-bootstrap confidence interval."""

    point: float
    low: float
    high: float


@dataclass(frozen=True)
class AgentMatrix:
    """One agent's normalized scores ``(runs, tasks)``, with the seeds used and any note."""

    scores: np.ndarray
    tasks: tuple[str, ...]
    seeds: dict[str, list[Any]]
    note: str


def agent_label(entry: dict[str, Any]) -> str:
    """How an entry's agent is named in tables.

    Measured by name (trained in a loop of one's own: marked so); imported runs marked so;
    reported with its source.

    >>> agent_label({"agent": {"name": "drqv2"}, "provenance": {"kind": "measured",
    ...              "runs": [{"origin": {"kind": "own_loop", "code": "x"}}]}})
    'drqv2 (own loop)'
    """
    name = entry["agent"]["name"]
    provenance = entry["provenance"]
    if provenance["kind"] == "reported":
        return f"{name} [{provenance['source']}]"
    if provenance["kind"] == "imported":
        return f"{name} (imported)"
    origins = {run["origin"]["kind"] for run in provenance.get("runs", []) if run.get("origin")}
    if origins:
        return f"{name} ({', '.join(sorted(origins)).replace('_', ' ')})"
    return name


def _rliable_functions(matrix: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array(
        [
            metrics.aggregate_iqm(matrix),
            metrics.aggregate_mean(matrix),
            metrics.aggregate_median(matrix),
            metrics.aggregate_optimality_gap(matrix),
        ]
    )


def aggregate_point(matrix: np.ndarray) -> dict[str, float]:
    """IQM, mean, median and optimality gap of a normalized ``(runs, tasks)`` matrix."""
    values = _rliable_functions(np.asarray(matrix, dtype=float))
    return dict(zip(METRICS, map(float, values), strict=True))


def score_matrices(
    entries: list[dict[str, Any]],
    budget_env_steps: int,
    *,
    agents: list[str] | None = None,
    tasks: list[str] | None = None,
) -> dict[str, AgentMatrix]:
    """Normalized score matrices by agent label, over the tasks every chosen agent has.

    Only entries with per-seed scores count. Raises ``ValueError`` if no task is common.
    """
    by_agent: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    for entry in entries:
        if entry["budget_env_steps"] != budget_env_steps or entry["scores"] is None:
            continue
        by_agent[agent_label(entry)][entry["task"]] = entry["scores"]
    chosen = agents if agents is not None else sorted(by_agent)
    missing = [a for a in chosen if a not in by_agent]
    if missing:
        known = ", ".join(sorted(by_agent)) or "none"
        raise ValueError(
            f"no per-seed scores at {budget_env_steps} env steps for {', '.join(missing)} "
            f"(agents with per-seed scores: {known})"
        )
    common = set.intersection(*(set(by_agent[a]) for a in chosen)) if chosen else set()
    if tasks is not None:
        common &= set(tasks)
    if not common:
        raise ValueError(f"the agents {', '.join(chosen)} share no task with per-seed scores")
    columns = tuple(sorted(common))
    out = {}
    for agent in chosen:
        per_task = {
            t: sorted(by_agent[agent][t], key=lambda s: (str(type(s["seed"])), s["seed"]))
            for t in columns
        }
        runs = min(len(v) for v in per_task.values())
        dropped = {t: len(v) - runs for t, v in per_task.items() if len(v) > runs}
        note = (
            f"{runs} seeds per task; dropped the later seeds of "
            + ", ".join(f"{t} ({n})" for t, n in dropped.items())
            if dropped
            else ""
        )
        matrix = np.array([[per_task[t][r]["score"] for t in columns] for r in range(runs)], dtype=float)
        out[agent] = AgentMatrix(
            scores=matrix / NORMALIZER,
            tasks=columns,
            seeds={t: [s["seed"] for s in per_task[t][:runs]] for t in columns},
            note=note,
        )
    return out


def bootstrap_estimates(
    score_dict: dict[str, Any], func: Any, reps: int, seed: int
) -> tuple[dict, dict]:
    """Rliable's point estimates and 95% stratified-bootstrap CIs of ``func``, seeded."""
    from rliable import library as rly

    # rliable 1.2's stratified bootstrap draws its indices from NumPy's global generator (its
    # ``random_state`` reaches arch, which does not use it for them): seed the global generator
    # for the call and restore it after, so that estimates are reproducible.
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            # arch deprecates RandomState in favour of Generator; rliable 1.2 passes a RandomState.
            warnings.simplefilter("ignore", FutureWarning)
            return rly.get_interval_estimates(
                score_dict, func, reps=reps, random_state=np.random.RandomState(seed)
            )
    finally:
        np.random.set_state(saved)


def aggregate_intervals(
    matrices: dict[str, AgentMatrix], *, reps: int = 50_000, seed: int = 0
) -> dict[str, dict[str, Interval]]:
    """Every metric of every agent with its 95% stratified-bootstrap CI (rliable)."""
    points, intervals = bootstrap_estimates(
        {a: m.scores for a, m in matrices.items()}, _rliable_functions, reps, seed
    )
    return {
        agent: {
            name: Interval(
                float(points[agent][i]), float(intervals[agent][0, i]), float(intervals[agent][1, i])
            )
            for i, name in enumerate(METRICS)
        }
        for agent in matrices
    }


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, *, reps: int = 2_000, seed: int = 0
) -> Interval:
    """P(X > Y) averaged over tasks (rliable), with its 95% stratified-bootstrap CI.

    ``x`` ``(runs_x, tasks)`` and ``y`` ``(runs_y, tasks)`` are score matrices of the same tasks.
    """
    from rliable import metrics

    points, intervals = bootstrap_estimates(
        {"x,y": [np.asarray(x, float), np.asarray(y, float)]},
        lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
        reps,
        seed,
    )
    return Interval(
        float(points["x,y"][0]), float(intervals["x,y"][0, 0]), float(intervals["x,y"][1, 0])
    )


def model_index(data: dict[str, Any], agent: str) -> dict[str, Any]:
    """The Hugging Face ``model-index`` metadata of one agent's entries (by label).

    One result per task and budget: ``mean_reward`` as "mean +/- std", the format of the Hub's RL
    model cards; ``verified`` is false (the Hub did not evaluate it).
    """
    results = []
    for entry in data["entries"]:
        if agent_label(entry) != agent:
            continue
        std = entry["std"]
        value = f"{entry['mean']:.2f} +/- {std:.2f}" if std is not None else f"{entry['mean']:.2f}"
        results.append(
            {
                "task": {"type": "reinforcement-learning", "name": "reinforcement-learning"},
                "dataset": {
                    "name": f"dm_control {entry['task']} ({entry['budget_env_steps']} env steps)",
                    "type": f"dm_control-{entry['task']}",
                },
                "metrics": [
                    {"type": "mean_reward", "value": value, "name": "mean_reward", "verified": False}
                ],
            }
        )
    if not results:
        raise ValueError(f"no entries of agent {agent!r} in the leaderboard")
    return {"model-index": [{"name": agent, "results": results}]}
