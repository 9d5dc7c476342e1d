"""The report's learning curves, one figure per task.

Each agent's mean return over seeds against env steps, with the paper's scores, the references
(reported scores, and per-seed curves: :mod:`~pisac_bench.harness.report.reference_curves`) and the
random policy's line.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench.harness.records.storage import save_figure, writing
from pisac_bench.harness.report.reference_curves import curve_bands, plot_curve_bands
from pisac_bench.harness.report.references import ReferenceScore
from pisac_bench.harness.report.runs import RunData
from pisac_bench.leaderboards.curves import Curves
from pisac_bench.tasks import DEFAULT_PROTOCOL, TaskSpec

__all__ = ["dodge_offsets", "learning_curve_figure", "plot_learning_curves"]


def _plot_agent(ax: Any, agent: str, members: Sequence[RunData]) -> None:
    """An agent's mean curve over its seeds, with a mean ± std band where two or more seeds have a point."""
    steps = sorted({e["env_steps"] for r in members for e in r.evals})
    curves = np.array(
        [[r.milestone(s) if r.milestone(s) is not None else np.nan for s in steps] for r in members]
    )
    counts = np.sum(~np.isnan(curves), axis=0)
    mean = np.nanmean(curves, axis=0)
    n = len(members)
    label = f"{agent} ({n} seed{'' if n == 1 else 's'}"
    short = np.flatnonzero(counts < n)
    if n > 1 and short.size:  # some seeds stop earlier than others
        label += f"; fewer from {steps[int(short[0])]:,} env steps"
    ax.plot(steps, mean, label=label + ")")
    if n > 1:
        several = counts > 1  # the std needs two seeds
        std = np.nanstd(np.where(several, curves, 0.0), axis=0, ddof=1)
        ax.fill_between(steps, mean - std, mean + std, where=several, alpha=0.2)


def _plot_paper_scores(ax: Any, spec: TaskSpec | None, reached_env_steps: int) -> None:
    """The paper's PI-SAC scores at 100k and 500k env steps, where the curves reach half of them."""
    if spec and spec.paper_pisac_100k and reached_env_steps >= 50_000:
        ax.errorbar(
            [100_000],
            [spec.paper_pisac_100k[0]],
            yerr=[spec.paper_pisac_100k[1]],
            fmt="k*",
            label="paper PI-SAC",
        )
        if spec.paper_pisac_500k and reached_env_steps >= 250_000:
            ax.errorbar([500_000], [spec.paper_pisac_500k[0]], yerr=[spec.paper_pisac_500k[1]], fmt="k*")


def dodge_offsets(count: int, spacing_env_steps: float) -> list[float]:
    """Offsets along x that set ``count`` markers at one budget side by side, none on the budget itself.

    The paper's PI-SAC star keeps the budget; the reported scores around it alternate left and
    right, ``spacing_env_steps`` apart; the offsets are in env steps.

    Example:
        >>> dodge_offsets(4, 1500.0)
        [-1500.0, 1500.0, -3000.0, 3000.0]
    """
    return [(-1.0 if k % 2 == 0 else 1.0) * (k // 2 + 1) * spacing_env_steps for k in range(count)]


def _plot_references(ax: Any, references: Sequence[ReferenceScore], reached_env_steps: int) -> None:
    """Reported scores as markers at their budgets, where the curves reach half of them.

    Markers at one budget are dodged (:func:`dodge_offsets`, 1.5% of the x range apart) so that
    their error bars do not hide one another; their legend labels name the budget.
    """
    markers = "osD^v<>ph"  # by the score's place in ``references``; repeated past nine
    at_budget: dict[int, list[tuple[int, ReferenceScore]]] = defaultdict(list)
    for i, ref in enumerate(references):
        if reached_env_steps >= ref.budget_env_steps // 2:
            at_budget[ref.budget_env_steps].append((i, ref))
    x_range_env_steps = max([reached_env_steps, *at_budget])
    for budget_env_steps, group in at_budget.items():
        offsets = dodge_offsets(len(group), 0.015 * x_range_env_steps)
        for (i, ref), offset in zip(group, offsets, strict=True):
            ax.errorbar(
                [budget_env_steps + offset],
                [ref.mean],
                yerr=[ref.std or 0.0],
                fmt=markers[i % len(markers)],
                capsize=3,
                markerfacecolor="none",
                label=f"{ref.label()}: reported at {budget_env_steps // 1000}k",
            )


def learning_curve_figure(
    task: str,
    agents: Mapping[str, Sequence[RunData]],
    random_returns: Mapping[str, Sequence[float]] | None = None,
    references: Mapping[str, Sequence[ReferenceScore]] | None = None,
    reference_curves: Curves | None = None,
) -> Any:
    """The matplotlib figure of one task's curves, as :func:`plot_learning_curves` saves it.

    ``agents`` maps each agent's name to its runs of ``task`` (each with at least one evaluation).
    ``reference_curves``: per-seed curves of other agents, drawn up to where the runs reach
    (:func:`~pisac_bench.harness.report.reference_curves.curve_bands`).
    The legend sits below the axes, so that it hides no curve or marker. The caller closes the
    figure (``matplotlib.pyplot.close``). It keeps matplotlib's backend (a notebook's stays inline).
    """
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for agent, members in sorted(agents.items()):
        _plot_agent(ax, agent, members)
    reached_env_steps = max(e["env_steps"] for m in agents.values() for r in m for e in r.evals)
    if random_returns is not None and random_returns.get(task):
        floor = float(np.mean(random_returns[task]))
        ax.axhline(floor, color="grey", linestyle="--", linewidth=1, label="random policy")
    first = next(iter(agents.values()))[0]
    _plot_paper_scores(ax, first.spec, reached_env_steps)
    if reference_curves and first.protocol == DEFAULT_PROTOCOL:
        plot_curve_bands(ax, curve_bands(reference_curves, first.task, reached_env_steps))
    if references and first.protocol == DEFAULT_PROTOCOL:
        _plot_references(ax, references.get(first.task, ()), reached_env_steps)
    ax.set_xlabel("env steps")
    episodes = {len(e["returns"]) for m in agents.values() for r in m for e in r.evals}
    per = f"mean of {episodes.pop()} episodes" if len(episodes) == 1 else "mean over episodes"
    ax.set_ylabel(f"evaluation return ({per})")
    ax.set_title(task)
    ax.set_ylim(0, 1000)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def plot_learning_curves(
    runs: Sequence[RunData],
    out_dir: str | Path,
    random_returns: Mapping[str, Sequence[float]] | None = None,
    references: Mapping[str, Sequence[ReferenceScore]] | None = None,
    reference_curves: Curves | None = None,
) -> list[Path]:
    """One PNG per task: mean evaluation return vs env steps, mean ± std over seeds per agent.

    The paper's PI-SAC scores are marked at 100k and 500k env steps when the curves reach half of
    that budget (a short run's curve is not squeezed against the axis); ``random_returns`` adds the
    random policy's mean return per task as a dashed line, ``references`` the reported scores
    (:func:`reference_scores`) and ``reference_curves`` other agents' per-seed curves, on the tasks
    of main-protocol runs.
    """
    import matplotlib

    matplotlib.use("Agg")  # files only: no display needed
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    with writing(out, "creating the directory"):
        out.mkdir(parents=True, exist_ok=True)
    by_task: dict[str, dict[str, list[RunData]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        if run.status != "failed" and run.evals:
            by_task[run.task_label][run.agent].append(run)
    paths = []
    for task, agents in sorted(by_task.items()):
        fig = learning_curve_figure(task, agents, random_returns, references, reference_curves)
        path = out / f"{next(iter(agents.values()))[0].file_stem}.png"
        save_figure(fig, path, dpi=100, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths
