"""``pisac-bench report``: milestone scores over seeds and learning curves from run records.

A score at a milestone is the mean return of the evaluation at exactly that env step; over seeds
a cell is mean ± sample standard deviation (ddof=1) and the number of seeds. Runs still running
contribute the milestones they have reached; failed runs are left out and listed. Given the random
policy's returns per task (:func:`pisac_bench.harness.baselines.random_policy_returns`), the table
has a column and the curves a dashed line for them.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench.harness.record_types import ConfigRecord, EvalEntry
from pisac_bench.harness.records import SUPERSEDED_PREFIX, RunRecord
from pisac_bench.harness.storage import save_figure, writing
from pisac_bench.stats import format_mean_std, mean_std
from pisac_bench.tasks import DEFAULT_PROTOCOL, MILESTONES_ENV_STEPS, TaskSpec, task_table

__all__ = [
    "ReferenceScore",
    "RunData",
    "find_runs",
    "format_report",
    "load_runs",
    "milestone_rows",
    "plot_learning_curves",
    "reference_scores",
]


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


def _is_run_record(config_path: Path) -> bool:
    """Not a file inside a checkpoint or a superseded try's folder."""
    return not any(
        part == "checkpoint" or part.startswith(SUPERSEDED_PREFIX) for part in config_path.parts
    )


def find_runs(paths: Iterable[str | Path]) -> list[Path]:
    """Run directories named, or found below the directories named (those with config.json)."""
    found: list[Path] = []
    for path in map(Path, paths):
        if not path.exists():
            raise ValueError(f"{path} does not exist")
        if (path / "config.json").exists():
            found.append(path)
        else:
            found.extend(sorted(p.parent for p in path.rglob("config.json") if _is_run_record(p)))
    if not found:
        raise ValueError(
            f"no run records (directories with config.json) under {', '.join(map(str, paths))}"
        )
    return found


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


def _paper(score: tuple[float, float] | None) -> str:
    return "-" if score is None else format_mean_std(*score)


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
            f"{_paper(row['paper_pisac']['100000'])} | {_paper(row['paper_pisac']['500000'])} |"
        )
        if random_returns is not None:
            line += f" {_random_cell(random_returns.get(row['task']))} |"
        lines.append(line)
    lines.append("")
    lines.append(
        "Scores: mean return of the evaluation episodes (protocol: 10) at exactly that env step; mean ± std (ddof=1) over seeds."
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
) -> Any:
    """The matplotlib figure of one task's curves, as :func:`plot_learning_curves` saves it.

    ``agents`` maps each agent's name to its runs of ``task`` (each with at least one evaluation).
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
) -> list[Path]:
    """One PNG per task: mean evaluation return vs env steps, mean ± std over seeds per agent.

    The paper's PI-SAC scores are marked at 100k and 500k env steps when the curves reach half of
    that budget (a short run's curve is not squeezed against the axis); ``random_returns`` adds the
    random policy's mean return per task as a dashed line, ``references`` the reported scores
    (:func:`reference_scores`) on the tasks of main-protocol runs.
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
        fig = learning_curve_figure(task, agents, random_returns, references)
        path = out / f"{next(iter(agents.values()))[0].file_stem}.png"
        save_figure(fig, path, dpi=100, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths
