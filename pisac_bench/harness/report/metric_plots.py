"""Training-metric curves of run records: losses, temperature, entropy and CEB bounds vs env steps.

What a diagnosis of a pixel run compares (a PI-SAC run's SAC losses and entropy beside state SAC's on
the same task, its I(Y;Z) and I(X;Z|Y) bounds over training, a bf16 run beside its fp32 twin): one
PNG per task, one panel per metric, one line per run. The points are the windows of
``metrics.jsonl`` (means over ``metrics_every_updates`` updates) at the env steps they end at.
Pre-training windows are left out: they all sit at the collection's env steps.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.records.storage import save_figure, writing
from pisac_bench.harness.report.runs import RunData

__all__ = ["PLOTTED_METRICS", "metric_curve", "plot_training_metrics"]

#: The metrics plotted, in this order, where a task's runs record them (nats for the CEB bounds).
PLOTTED_METRICS = (
    "loss/critic",
    "loss/actor",
    "train/alpha",
    "train/entropy",
    "train/q1",
    "loss/ceb",
    "ceb/I_YZ_y0_nats",
    "ceb/I_XZ_given_Y_y0_nats",
    "ceb/I_YZ_y1_nats",
    "ceb/I_XZ_given_Y_y1_nats",
    "ceb/z_mean_rms",
    "ceb/KL_b_y0_b_y1_nats",
    "ceb/KL_b_y0_nearest_other_nats",
)


def metric_curve(lines: Sequence[Mapping[str, Any]], name: str) -> tuple[list[int], list[float]]:
    """``(env_steps, values)`` of metric ``name`` over a run's metrics lines, training windows only.

    A window counts as training when it has SAC updates (``updates`` > 0); the windows of the
    pre-training (``updates`` == 0) and the lines without ``name`` are left out.

    >>> metric_curve([{"updates": 0, "env_steps": 4000, "loss/ceb": 9.0},
    ...               {"updates": 100, "env_steps": 4200, "loss/ceb": 7.5},
    ...               {"updates": 200, "env_steps": 4400}], "loss/ceb")
    ([4200], [7.5])
    """
    steps, values = [], []
    for line in lines:
        if int(line.get("updates", 0)) > 0 and name in line:
            steps.append(int(line["env_steps"]))
            values.append(float(line[name]))
    return steps, values


def plot_training_metrics(runs: Sequence[RunData], out_dir: str | Path) -> list[tuple[Path, list[str]]]:
    """Per task, ``TASK-training.png`` in ``out_dir`` and the metrics it plots.

    A task whose runs record none of :data:`PLOTTED_METRICS` gets no file. Failed runs are left
    out, as in the learning curves. Each agent has one colour; its seeds are its lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    with writing(out, "creating the directory"):
        out.mkdir(parents=True, exist_ok=True)
    by_task: dict[str, list[tuple[RunData, list[dict[str, Any]]]]] = defaultdict(list)
    for run in runs:
        if run.status != "failed":
            by_task[run.task_label].append((run, RunRecord(run.path).metrics()))
    written = []
    for label, members in sorted(by_task.items()):
        curves = {
            name: [(run, metric_curve(lines, name)) for run, lines in members]
            for name in PLOTTED_METRICS
        }
        names = [name for name in PLOTTED_METRICS if any(c[1][0] for c in curves[name])]
        if not names:
            continue
        rows = (len(names) + 1) // 2
        fig, axes = plt.subplots(rows, 2, figsize=(10, 2.6 * rows), squeeze=False)
        agents = sorted({run.agent for run, _ in members})
        colours = {agent: f"C{i % 10}" for i, agent in enumerate(agents)}
        for ax, name in zip(axes.flat, names, strict=False):
            labelled: set[str] = set()
            for run, (steps, values) in curves[name]:
                if steps:
                    first = run.agent not in labelled
                    labelled.add(run.agent)
                    ax.plot(steps, values, color=colours[run.agent], linewidth=0.8, alpha=0.8,
                            label=run.agent if first else None)  # fmt: skip
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("env steps", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(names) :]:
            ax.set_visible(False)
        axes.flat[0].legend(fontsize=7, loc="best")
        fig.suptitle(f"{label}: training metrics (windows of updates; pre-training left out)")
        fig.tight_layout()
        path = out / f"{members[0][0].file_stem}-training.png"
        save_figure(fig, path, dpi=100)
        plt.close(fig)
        written.append((path, names))
    return written
