"""An agent against a baseline: per-task differences, IQM difference, probability of improvement.

With per-seed scores on both sides, the IQM difference gets a 95% stratified-bootstrap CI and the
probability of improvement is rliable's (both over the tasks the two share). A baseline known only by
its published mean ± std (no per-seed scores) allows only the per-task differences of means; the
report says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pisac_bench.leaderboards.aggregate import (
    NORMALIZER,
    Interval,
    agent_label,
    bootstrap_estimates,
    probability_of_improvement,
    score_matrices,
)
from pisac_bench.leaderboards.versions import simulator_note
from pisac_bench.stats import format_mean_std
from pisac_bench.tasks import MILESTONES_ENV_STEPS, TASKS

__all__ = ["Comparison", "compare", "format_comparison", "resolve_label"]


@dataclass
class Comparison:
    """The result of :func:`compare` at one budget."""

    agent: str
    baseline: str
    budget_env_steps: int
    rows: list[dict[str, Any]]
    iqm_difference: Interval | None = None
    probability_of_improvement: Interval | None = None
    caveats: list[str] = field(default_factory=list)


def resolve_label(data: dict[str, Any], name: str) -> str:
    """An agent label of the file for ``name``: a label itself, or a name (measured first)."""
    labels = {agent_label(e): e for e in data["entries"]}
    if name in labels:
        return name
    matches = [label for label, e in labels.items() if e["agent"]["name"] == name]
    if not matches:
        raise ValueError(
            f"no agent {name!r} in the leaderboard; its agents are: {', '.join(sorted(labels))}"
        )
    measured = [m for m in matches if labels[m]["provenance"]["kind"] == "measured"]
    return (measured or matches)[0]


def _iqm_difference(x: np.ndarray, y: np.ndarray, reps: int, seed: int) -> Interval:
    from rliable import metrics

    points, intervals = bootstrap_estimates(
        {"x-y": [x, y]},
        lambda a, b: np.array([metrics.aggregate_iqm(a) - metrics.aggregate_iqm(b)]),
        reps,
        seed,
    )
    return Interval(
        float(points["x-y"][0]), float(intervals["x-y"][0, 0]), float(intervals["x-y"][1, 0])
    )


def compare(
    data: dict[str, Any], agent: str, baseline: str = "PI-SAC", *, reps: int = 2000, seed: int = 0
) -> list[Comparison]:
    """One :class:`Comparison` per budget where both agents have entries."""
    agent, baseline = resolve_label(data, agent), resolve_label(data, baseline)
    if agent == baseline:
        raise ValueError(f"the agent and the baseline are the same ({agent!r})")
    out = []
    for budget in MILESTONES_ENV_STEPS:
        cells: dict[str, dict[str, Any]] = {agent: {}, baseline: {}}
        for entry in data["entries"]:
            label = agent_label(entry)
            if entry["budget_env_steps"] == budget and label in cells:
                cells[label][entry["task"]] = entry
        tasks = [t for t in TASKS if t in cells[agent] and t in cells[baseline]]
        if not tasks:
            continue
        rows = []
        for task in tasks:
            a, b = cells[agent][task], cells[baseline][task]
            rows.append(
                {
                    "task": task,
                    "agent_mean": a["mean"],
                    "agent_std": a["std"],
                    "baseline_mean": b["mean"],
                    "baseline_std": b["std"],
                    "difference": a["mean"] - b["mean"],
                }
            )
        result = Comparison(agent, baseline, budget, rows)
        note = simulator_note(cells[k][t] for k in (agent, baseline) for t in tasks)
        if note is not None:
            result.caveats.append(note.removeprefix("note: "))
        both_per_seed = all(cells[k][t]["scores"] is not None for k in (agent, baseline) for t in tasks)
        if both_per_seed:
            matrices = score_matrices(data["entries"], budget, agents=[agent, baseline], tasks=tasks)
            x, y = matrices[agent].scores, matrices[baseline].scores
            result.iqm_difference = _iqm_difference(x, y, reps, seed)
            result.probability_of_improvement = probability_of_improvement(x, y, reps=reps, seed=seed)
            result.caveats += [m.note for m in matrices.values() if m.note]
        else:
            lacking = [k for k in (agent, baseline) if any(cells[k][t]["scores"] is None for t in tasks)]
            result.caveats.append(
                f"{' and '.join(lacking)} {'is' if len(lacking) == 1 else 'are'} known only by "
                "published mean ± std (no per-seed scores): the per-task differences of means are "
                "shown, but no IQM confidence interval or probability of improvement can be computed "
                "against it; read a difference as significant only where it is large against both stds."
            )
        out.append(result)
    if not out:
        raise ValueError(f"{agent!r} and {baseline!r} share no task at any budget")
    return out


def format_comparison(results: list[Comparison]) -> str:
    """Markdown of :func:`compare`'s results."""
    out = []
    for r in results:
        out += [
            f"## {r.agent} vs {r.baseline} at {r.budget_env_steps // 1000}k env steps",
            "",
            f"| task | {r.agent} | {r.baseline} | difference |",
            "| --- | --- | --- | --- |",
        ]
        for row in r.rows:
            out.append(
                f"| {row['task']} | {format_mean_std(row['agent_mean'], row['agent_std'])} | "
                f"{format_mean_std(row['baseline_mean'], row['baseline_std'])} | "
                f"{row['difference']:+.1f} |"
            )
        out.append("")
        if r.iqm_difference is not None and r.probability_of_improvement is not None:
            d, p = r.iqm_difference, r.probability_of_improvement
            out.append(
                f"IQM difference (normalized by {NORMALIZER:.0f}): {d.point:+.3f} "
                f"[95% CI {d.low:+.3f}, {d.high:+.3f}] over {len(r.rows)} tasks"
            )
            out.append(
                f"Probability of improvement P({r.agent} > {r.baseline}): {p.point:.3f} "
                f"[95% CI {p.low:.3f}, {p.high:.3f}]"
            )
        for caveat in r.caveats:
            out.append(f"Caveat: {caveat}")
        out.append("")
    return "\n".join(out)
