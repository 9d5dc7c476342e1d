"""A report of run records as files, locally or into a store.

``report.md``, and per task the learning curves and the training metrics' curves
(``pisac-bench report``, and the end of a sweep).
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Sequence
from pathlib import Path

from pisac_bench.harness.records.store import RemoteStore, is_remote, local_path
from pisac_bench.harness.run.remote_run import local_view
from pisac_bench.tasks import TASKS

__all__ = ["write_local_report", "write_report"]


def write_report(
    run_paths: Sequence[str | Path],
    out: str | Path | None,
    random_episodes: int = 10,
    reference_file: str | None = None,
    reference_agents: Sequence[str] = (),
    reference_curves_file: str | None = None,
    reference_curve_agents: Sequence[str] | None = None,
) -> None:
    """:func:`write_local_report` of run paths that may be store URIs, into ``out`` (a URI too)."""
    curves = (reference_curves_file, reference_curve_agents)
    with contextlib.ExitStack() as stack:
        local_paths = [stack.enter_context(local_view(p)) for p in run_paths]
        if out is None or not is_remote(out):
            write_local_report(
                local_paths, None if out is None else local_path(out), random_episodes,
                reference_file, reference_agents, *curves,
            )  # fmt: skip
            return
        staged = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="pisac-bench-report-")))
        write_local_report(
            local_paths, staged, random_episodes, reference_file, reference_agents, *curves
        )
        store = RemoteStore(str(out))
        for path in sorted(staged.rglob("*")):
            if path.is_file():
                store.put_file(path, path.relative_to(staged).as_posix())
        print(f"report uploaded to {out}")


def write_local_report(
    run_paths: Sequence[str | Path],
    out: Path | None,
    random_episodes: int = 10,
    reference_file: str | None = None,
    reference_agents: Sequence[str] = (),
    reference_curves_file: str | None = None,
    reference_curve_agents: Sequence[str] | None = None,
) -> None:
    """Print the milestone report of ``run_paths``; with ``out``, write it and the curves.

    The curves: per task the learning curves and the training metrics' curves.

    ``reference_file`` (a leaderboard): the reported scores of ``reference_agents`` beside the runs.
    ``reference_curves_file`` (a long curves CSV): the per-seed curves of ``reference_curve_agents``
    (None: all of the file's) in the learning curves.

    ``random_episodes`` > 0 measures the random policy on each task for the baseline column/line.
    """
    from pisac_bench.harness.evaluation.baselines import random_policy_returns
    from pisac_bench.harness.records.run_record import atomic_write_text
    from pisac_bench.harness.records.storage import check_writable
    from pisac_bench.harness.report.curves import plot_learning_curves
    from pisac_bench.harness.report.metric_plots import plot_training_metrics
    from pisac_bench.harness.report.references import reference_scores
    from pisac_bench.harness.report.runs import load_runs
    from pisac_bench.harness.report.tables import format_report

    if out is not None:  # refused before the random-policy episodes, not after them
        check_writable(out, "report directory")
    runs = load_runs(run_paths)
    reference_curves = None
    if reference_curves_file is not None:
        from pisac_bench.leaderboards.curves import read_curves, select_curves

        reference_curves = select_curves(read_curves(reference_curves_file), reference_curve_agents)
    references = None
    if reference_file is not None:
        from pisac_bench.leaderboards.validate import load_leaderboard

        references = reference_scores(load_leaderboard(reference_file)["entries"], reference_agents)
    random_returns = None
    if random_episodes > 0:
        on_table = {r.task_label: r for r in runs if r.task in TASKS}
        random_returns = {
            label: random_policy_returns(run.task, random_episodes, protocol=run.protocol)
            for label, run in sorted(on_table.items())
        }
    text = format_report(runs, random_returns, references)
    written: list[str] = []
    if out is not None:  # every file before any output, so a closed pipe (`| head`) loses none
        atomic_write_text(out / "report.md", text + "\n")
        written.append(f"report: {out / 'report.md'}")
        for path in plot_learning_curves(runs, out, random_returns, references, reference_curves):
            written.append(f"learning curve: {path}")
        for path, _ in plot_training_metrics(runs, out):
            written.append(f"training metrics: {path}")
    print("\n".join([text, *written]))
