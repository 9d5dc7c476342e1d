"""The report's milestone table: per task and agent, the score at each milestone over seeds.

A score at a milestone is the mean return of the evaluation at exactly that env step; over seeds
a cell is mean ± sample standard deviation (ddof=1) and the number of seeds. Runs still running
contribute the milestones they have reached; failed runs are left out and listed. Given the random
policy's returns per task (:func:`pisac_bench.harness.evaluation.baselines.random_policy_returns`),
the table has a column for them.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

from pisac_bench.harness.report.references import ReferenceScore
from pisac_bench.harness.report.runs import RunData
from pisac_bench.stats import format_mean_std, mean_std
from pisac_bench.tasks import DEFAULT_PROTOCOL, MILESTONES_ENV_STEPS

__all__ = ["format_report", "milestone_rows", "paper_std_away"]


def milestone_rows(runs: Sequence[RunData]) -> list[dict[str, Any]]:
    """One row per (agent, task): for each milestone the seeds' scores, mean, std, count."""
    groups: dict[tuple[str, str], list[RunData]] = defaultdict(list)
    for run in runs:
        if run.status != "failed":
            groups[(run.agent, run.task_label)].append(run)
    rows = []
    for (agent, task), members in sorted(groups.items()):
        row: dict[str, Any] = {
            "agent": agent,
            "task": task,
            "off_protocol": any(r.off_protocol for r in members),
        }
        for milestone in MILESTONES_ENV_STEPS:
            scores = {r.seed: s for r in members if (s := r.milestone(milestone)) is not None}
            cell: dict[str, Any] = {"n": len(scores), "scores": scores}
            if scores:
                cell["mean"], cell["std"] = mean_std(list(scores.values()))
            row[str(milestone)] = cell
        spec = members[0].spec
        row["paper_pisac"] = {
            "100000": spec.paper_pisac_100k if spec else None,
            "500000": spec.paper_pisac_500k if spec else None,
        }
        rows.append(row)
    return rows


def _cell(cell: dict[str, Any]) -> str:
    if not cell["n"]:
        return "-"
    return f"{format_mean_std(cell['mean'], cell['std'], decimals=0)} (n={cell['n']})"


def paper_std_away(mean: float, paper: tuple[float, float]) -> float | None:
    """How far a mean lies from the paper's ``(mean, std)``, in the paper's std (None where it is 0).

    >>> round(paper_std_away(783.2, (816.0, 72.0)), 2)
    -0.46
    >>> paper_std_away(1000.0, (1000.0, 0.0)) is None
    True
    """
    return (mean - paper[0]) / paper[1] if paper[1] > 0 else None


def _paper(score: tuple[float, float] | None, cell: dict[str, Any]) -> str:
    if score is None:
        return "-"
    text = format_mean_std(*score)
    if cell["n"] and (away := paper_std_away(cell["mean"], score)) is not None:
        text += f" ({away:+.2f} std)"
    return text


def _random_cell(returns: Sequence[float] | None) -> str:
    if not returns:
        return "-"
    mean, std = mean_std(returns)
    episodes = f" ({len(returns)} episodes)" if len(returns) > 1 else ""
    return format_mean_std(mean, std, decimals=0) + episodes


def format_report(
    runs: Sequence[RunData],
    random_returns: Mapping[str, Sequence[float]] | None = None,
    references: Mapping[str, Sequence[ReferenceScore]] | None = None,
) -> str:
    """The Markdown report: the milestone table, reported scores, then failed runs.

    ``random_returns``: the random policy's episode returns per task (:attr:`RunData.task_label`),
    shown in their own column. ``references``: published scores by task (:func:`reference_scores`),
    listed for the tasks of main-protocol runs.
    """
    head = "| agent | task | 100k env steps | 500k env steps | paper PI-SAC 100k | paper PI-SAC 500k |"
    rule = "| --- | --- | --- | --- | --- | --- |"
    if random_returns is not None:
        head, rule = head + " random policy |", rule + " --- |"
    lines = [head, rule]
    for row in milestone_rows(runs):
        name = row["agent"] + (" (off-protocol)" if row["off_protocol"] else "")
        line = (
            f"| {name} | {row['task']} | {_cell(row['100000'])} | {_cell(row['500000'])} | "
            f"{_paper(row['paper_pisac']['100000'], row['100000'])} | "
            f"{_paper(row['paper_pisac']['500000'], row['500000'])} |"
        )
        if random_returns is not None:
            line += f" {_random_cell(random_returns.get(row['task']))} |"
        lines.append(line)
    lines.append("")
    lines.append(
        "Scores: mean return of the evaluation episodes (protocol: 10) at exactly that env step; mean ± std (ddof=1) over seeds. "
        "In brackets beside the paper's PI-SAC: the row's mean minus the paper's, in the paper's std."
    )
    if references:
        lines += ["", "Reported scores (reference entries), mean ± std over their seeds:"]
        for task in sorted({r.task for r in runs if r.protocol == DEFAULT_PROTOCOL} & set(references)):
            cells = ", ".join(
                f"{ref.name} {format_mean_std(ref.mean, ref.std, decimals=0)} at {ref.budget_env_steps // 1000}k"
                + (f" ({ref.notes()})" if ref.notes() else "")
                for ref in references[task]
            )
            lines.append(f"- {task}: {cells}")
    failed = [r for r in runs if r.status == "failed"]
    if failed:
        lines.append("")
        lines.append("Failed runs (left out):")
        lines += [f"- {r.path}: {r.reason}" for r in failed]
    return "\n".join(lines)
