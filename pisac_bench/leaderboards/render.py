"""Leaderboards as a Markdown table, and as a static HTML page with plots.

Tables: one per budget (100k, 500k env steps), one row per agent (reported agents labelled with their
source), one column per task, cells ``mean ± std (n)``. Numbers print as given: integers (the
published tables) without decimals, measured means with one.

The HTML page holds the same tables, sortable by clicking a header (the script and style sheet of ``page/``, inlined: no network), and
PNG plots written beside it: aggregate IQM, mean, median and optimality gap with 95% bootstrap CIs,
and performance profiles (rliable), over the tasks every plotted agent has; learning curves where run
records are given.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench.harness.records.storage import atomic_write_text, save_figure, writing
from pisac_bench.leaderboards.aggregate import (
    METRICS,
    agent_label,
    aggregate_intervals,
    score_matrices,
)
from pisac_bench.leaderboards.versions import simulator_note
from pisac_bench.stats import format_mean_std, format_number
from pisac_bench.tasks import MILESTONES_ENV_STEPS, TASKS

__all__ = [
    "PLANET_TASKS",
    "per_seed_lines",
    "render_html",
    "render_markdown",
    "table_rows",
]

#: The six tasks of the PlaNet benchmark, shared by most published tables.
PLANET_TASKS = (
    "cartpole-swingup",
    "reacher-easy",
    "cheetah-run",
    "finger-spin",
    "walker-walk",
    "ball_in_cup-catch",
)


def _cell(entry: dict[str, Any]) -> str:
    text = format_mean_std(entry["mean"], entry["std"])
    if entry["n_seeds"] is not None:
        text += f" ({entry['n_seeds']})"
    return text


def table_rows(
    data: dict[str, Any], budget_env_steps: int
) -> tuple[list[str], list[tuple[str, dict[str, Any]]]]:
    """Tasks (columns, protocol order) and ``(agent label, {task: entry})`` rows of one budget.

    Measured agents come first, then reported ones in file order.
    """
    rows: dict[str, dict[str, Any]] = {}
    measured: dict[str, bool] = {}
    for entry in data["entries"]:
        if entry["budget_env_steps"] != budget_env_steps:
            continue
        label = agent_label(entry)
        rows.setdefault(label, {})[entry["task"]] = entry
        measured[label] = entry["provenance"]["kind"] == "measured"
    tasks = [t for t in TASKS if any(t in r for r in rows.values())]
    order = sorted(rows, key=lambda label: not measured[label])  # stable: file order within kind
    return tasks, [(label, rows[label]) for label in order]


def _budget_name(budget: int) -> str:
    return f"{budget // 1000}k"


def per_seed_lines(data: dict[str, Any]) -> list[str]:
    """A Markdown table of the per-seed scores of every entry that has them (empty if none).

    Example:
        >>> entry = {"agent": {"name": "a"}, "task": "reacher-easy", "budget_env_steps": 100_000,
        ...          "provenance": {"kind": "measured"},
        ...          "scores": [{"seed": 0, "score": 900.04}, {"seed": 1, "score": 850.0}]}
        >>> for line in per_seed_lines({"entries": [entry]}):
        ...     print(line)
        | agent | task | env steps | seed 0 | seed 1 |
        | --- | --- | --- | --- | --- |
        | a | reacher-easy | 100k | 900.0 | 850 |
    """
    entries = [e for e in data["entries"] if e.get("scores")]
    if not entries:
        return []
    seeds = sorted({s["seed"] for e in entries for s in e["scores"]})
    out = [
        "| agent | task | env steps | " + " | ".join(f"seed {s}" for s in seeds) + " |",
        "| --- | --- | --- |" + " --- |" * len(seeds),
    ]
    for e in entries:
        by_seed = {s["seed"]: s["score"] for s in e["scores"]}
        cells = [format_number(by_seed[s]) if s in by_seed else "-" for s in seeds]
        out.append(
            f"| {agent_label(e)} | {e['task']} | {_budget_name(e['budget_env_steps'])} | "
            + " | ".join(cells)
            + " |"
        )
    return out


def render_markdown(data: dict[str, Any], *, per_seed: bool = False) -> str:
    """The tables of every budget, with the sources of the reported entries.

    ``per_seed`` adds a table of every entry's per-seed scores.
    """
    out = [
        f"# Leaderboard ({data['benchmark']}, protocol {data['protocol']['version']}, "
        f"hash {data['protocol']['hash']})",
        "",
        "Mean ± sample std of the evaluation return over seeds (number of seeds in brackets), at the "
        "budget in environment steps.",
    ]
    if data.get("description"):
        out += ["", data["description"]]
    for budget in MILESTONES_ENV_STEPS:
        tasks, rows = table_rows(data, budget)
        if not rows:
            continue
        out += ["", f"## {_budget_name(budget)} env steps", ""]
        out.append("| agent | " + " | ".join(tasks) + " |")
        out.append("| --- |" + " --- |" * len(tasks))
        for label, cells in rows:
            out.append(
                f"| {label} | "
                + " | ".join(_cell(cells[t]) if t in cells else "-" for t in tasks)
                + " |"
            )
        note = simulator_note(e for _, cells in rows for e in cells.values())
        if note is not None:
            out += ["", note]
    seed_lines = per_seed_lines(data) if per_seed else []
    if seed_lines:
        out += ["", "## Per-seed scores", "", *seed_lines]
    if data.get("sources"):
        out += ["", "## Sources", ""]
        out += [f"- `{key}`: {citation}" for key, citation in data["sources"].items()]
    notes = [
        (agent_label(e), e["task"], e["budget_env_steps"], e["provenance"].get("notes"))
        for e in data["entries"]
        if e["provenance"].get("notes")
    ]
    if notes:
        out += ["", "## Notes", ""]
        out += [f"- {label}, {task}, {_budget_name(b)}: {note}" for label, task, b, note in notes]
    return "\n".join(out) + "\n"


def _html_table(data: dict[str, Any], budget: int) -> str:
    tasks, rows = table_rows(data, budget)
    head = "".join(f"<th>{html.escape(t)}</th>" for t in ["agent", *tasks])
    body = []
    for label, cells in rows:
        tds = [f'<td data-sort="{html.escape(label)}">{html.escape(label)}</td>']
        for task in tasks:
            if task in cells:
                tds.append(
                    f'<td data-sort="{cells[task]["mean"]}">{html.escape(_cell(cells[task]))}</td>'
                )
            else:
                tds.append('<td data-sort="-1">-</td>')
        body.append("<tr>" + "".join(tds) + "</tr>")
    return (
        f'<table class="sortable" id="table-{budget}"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table>"
    )


def _plot_profiles(
    matrices: dict[str, Any],
    agents: list[str],
    colors: dict[str, Any],
    name: str,
    out_dir: Path,
    reps: int,
) -> Path:
    """Rliable's performance profiles of the agents' score matrices, as a PNG."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from rliable import library as rly
    from rliable import plot_utils

    taus = np.linspace(0.0, 1.0, 81)
    profiles, profile_cis = rly.create_performance_profile(
        {a: m.scores for a, m in matrices.items()}, taus, reps=min(reps, 2000)
    )
    fig, ax = plt.subplots(figsize=(6, 4))
    plot_utils.plot_performance_profiles(
        profiles, taus, performance_profile_cis=profile_cis, colors=colors, ax=ax
    )
    handles = [Line2D([0], [0], color=colors[a], lw=2) for a in agents]
    ax.legend(handles, agents, loc="lower left", fontsize=7)
    ax.set_title(f"Performance profiles at {name} env steps")
    profile_png = out_dir / f"profiles_{name}.png"
    save_figure(fig, profile_png, bbox_inches="tight", dpi=110)
    plt.close(fig)
    return profile_png


def _plot_aggregates(
    data: dict[str, Any], budget: int, tasks: Sequence[str], out_dir: Path, reps: int
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    entries = [
        e
        for e in data["entries"]
        if e["task"] in tasks and e["scores"] is not None and e["budget_env_steps"] == budget
    ]
    tasks_of: dict[str, set[str]] = {}
    for entry in entries:
        tasks_of.setdefault(agent_label(entry), set()).add(entry["task"])
    agents = sorted(a for a, have in tasks_of.items() if have >= set(tasks))
    if not agents:
        return []
    matrices = score_matrices(entries, budget, agents=agents, tasks=list(tasks))
    estimates = aggregate_intervals(matrices, reps=reps)
    points = {a: np.array([estimates[a][m].point for m in METRICS]) for a in agents}
    intervals = {
        a: np.array([[estimates[a][m].low for m in METRICS], [estimates[a][m].high for m in METRICS]])
        for a in agents
    }
    name = _budget_name(budget)
    colors = dict(zip(agents, sns_palette(len(agents)), strict=True))
    fig, _ = plot_utils.plot_interval_estimates(
        points,
        intervals,
        metric_names=list(METRICS),
        algorithms=agents,
        colors=colors,
        row_height=0.6,
        xlabel_y_coordinate=-0.45 / max(len(agents), 1) ** 0.5,
        xlabel="Normalized score (return / 1000)",
    )
    fig.suptitle(
        f"Aggregates over {len(tasks)} tasks at {name} env steps (95% bootstrap CIs)",
        y=1.0 + 0.5 / len(agents),
    )
    aggregate_png = out_dir / f"aggregates_{name}.png"
    save_figure(fig, aggregate_png, bbox_inches="tight", dpi=110)
    plt.close(fig)
    profile_png = _plot_profiles(matrices, agents, colors, name, out_dir, reps)
    return [aggregate_png, profile_png]


def sns_palette(n: int) -> list[Any]:
    """``n`` colours of seaborn's colour-blind palette (rliable's default)."""
    import seaborn as sns

    return list(sns.color_palette("colorblind", n))


def _page_asset(name: str) -> str:
    """A file of the page (``page/sort.js``, ``page/style.css``), shipped with the package."""
    return resources.files("pisac_bench.leaderboards").joinpath(f"page/{name}").read_text()


def render_html(
    data: dict[str, Any],
    out_file: str | Path,
    *,
    run_paths: Sequence[str | Path] = (),
    aggregate_tasks: Sequence[str] = PLANET_TASKS,
    reps: int = 2000,
) -> list[Path]:
    """Write the HTML page and its PNG plots (in ``<stem>_files/`` beside it); returns the files."""
    out_file = Path(out_file)
    assets = out_file.with_name(out_file.stem + "_files")
    with writing(assets, "creating the directory"):
        assets.mkdir(parents=True, exist_ok=True)
    pngs: list[Path] = []
    for budget in MILESTONES_ENV_STEPS:
        pngs += _plot_aggregates(data, budget, aggregate_tasks, assets, reps)
    if run_paths:
        from pisac_bench.harness.report.curves import plot_learning_curves
        from pisac_bench.harness.report.runs import load_runs

        pngs += plot_learning_curves(load_runs(run_paths), assets)
    sections = []
    for budget in MILESTONES_ENV_STEPS:
        if table_rows(data, budget)[1]:
            sections.append(f"<h2>{_budget_name(budget)} env steps</h2>{_html_table(data, budget)}")
    figures = "".join(
        f'<figure><img src="{html.escape(assets.name)}/{html.escape(p.name)}" alt="{html.escape(p.stem)}">'
        f"<figcaption>{html.escape(p.stem)}</figcaption></figure>"
        for p in pngs
    )
    sources = "".join(
        f"<li><code>{html.escape(k)}</code>: {html.escape(v)}</li>"
        for k, v in data.get("sources", {}).items()
    )
    title = (
        f"pisac-bench leaderboard (protocol {data['protocol']['version']}, {data['protocol']['hash']})"
    )
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{html.escape(title)}</title>
<style>
{_page_asset("style.css")}</style>
</head>
<body>
<h1>{html.escape(title)}</h1>
<p>Mean ± sample std of the evaluation return over seeds (number of seeds in brackets) at the budget
in environment steps. Click a column header to sort (or link to <code>?sort=TASK&amp;order=descending</code>). Aggregates (normalized by 1000) over
{html.escape(", ".join(aggregate_tasks))}, for agents with per-seed scores on all of them.</p>
{"".join(sections)}
{figures}
<h2>Sources</h2><ul>{sources}</ul>
<script>
{_page_asset("sort.js")}</script>
</body>
</html>
"""
    atomic_write_text(out_file, page)
    return [out_file, *pngs]
