"""``pisac-bench train | sweep``: one run, or agents x tasks x seeds (locally or on Ray)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parsers"]


def _cmd_train(args: argparse.Namespace) -> int:
    from pisac_bench.harness.run.options import options_in_errors, run_config_from_args
    from pisac_bench.harness.run.sweep import default_run_dir
    from pisac_bench.harness.run.train import TrainingFailed, train

    config = run_config_from_args(args, args.agent, args.task, args.seed)
    run_dir = args.run_dir or default_run_dir(args.root, args.agent, args.task, args.seed)
    try:
        with options_in_errors():
            summary = train(config, run_dir, progress="bar" if args.progress == "on" else args.progress)
    except TrainingFailed as error:
        print(f"pisac-bench: run {run_dir} failed: {error}", file=sys.stderr)
        return 1
    scores = ", ".join(f"{int(k) // 1000}k env steps: {v:.1f}" for k, v in summary["milestones"].items())
    rate = summary.get("train_agent_steps_per_s_this_session")
    print(
        f"run {run_dir}: {summary['status']} at {summary['env_steps']} env steps; "
        f"last eval {summary['last_eval_mean_return']:.1f}"
        + (f"; {scores}" if scores else "")
        + (f"; {rate:.3g} training agent steps/s" if rate else "")
        + (f"\n{summary['reason']}" if summary.get("reason") else "")
    )
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from pisac_bench.harness.records.store import join_root
    from pisac_bench.harness.report.files import write_report
    from pisac_bench.harness.run.options import options_in_errors, run_config_from_args
    from pisac_bench.harness.run.sweep import plan_sweep, run_sweep

    if args.workers < 1:  # refused before the sweep's first line
        raise ValueError(f"--workers must be 1 or more (runs in parallel), got {args.workers}")
    template = run_config_from_args(args, args.agents[0], args.tasks[0], args.seeds[0])
    with options_in_errors():
        plan = plan_sweep(args.agents, args.tasks, args.seeds, template, args.root)
    print(f"sweep of {len(plan)} runs under {args.root} ({args.backend} backend)")

    def show(result):
        print(
            f"  {result.outcome:9s} {result.agent} {result.task} seed {result.seed}: {result.detail}",
            flush=True,
        )

    with options_in_errors():  # the check of every run before the first starts
        results = run_sweep(
            plan,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            on_result=show,
            progress=args.progress,
            max_retries=args.max_retries,
        )
    results = [r for r in results if r.outcome != "superseded"]  # their retries' results count
    failed = [r for r in results if r.outcome == "failed"]
    skipped = sum(r.outcome == "skipped" for r in results)
    stopped = sum(r.outcome == "stopped" for r in results)
    done = len(results) - len(failed) - stopped
    print(
        f"{done} of {len(results)} runs done ({skipped} skipped as finished)"
        + (
            f"; {stopped} stopped at their wall-time limit: re-run the sweep to continue"
            if stopped
            else ""
        )
    )
    finished = [r.run_dir for r in results if r.outcome != "failed"]
    if finished and not args.no_report:
        write_report(finished, join_root(args.root, "report"))
    return 1 if failed else 0


def _add_run_options(p: argparse.ArgumentParser) -> None:
    from pisac_bench.harness.run.options import add_run_options

    p.add_argument("--root", default="runs", help="directory of run records (default: runs)")
    add_run_options(p)


def add_parsers(sub: Any) -> None:
    """The subcommands train and sweep."""
    p = sub.add_parser("train", help="train and evaluate one run (resumes from its checkpoint)")
    p.add_argument("--agent", required=True, help="pisac, sac, state-sac, or package.module:Class")
    p.add_argument("--task", required=True, help="a benchmark task, e.g. cartpole-swingup")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--run-dir", default=None, help="default: ROOT/AGENT/TASK/seed_N")
    p.add_argument(
        "--progress",
        choices=["auto", "bar", "lines", "off", "on"],
        default="auto",
        help="bar (on), a line per evaluation on stderr (lines), or off; auto: the bar on a "
        "terminal, else lines",
    )
    _add_run_options(p)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("sweep", help="agents x tasks x seeds; finished runs are skipped")
    p.add_argument("--agents", nargs="+", required=True)
    p.add_argument("--tasks", nargs="+", required=True)
    p.add_argument("--seeds", nargs="+", type=int, required=True)
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--workers", type=int, default=1, help="local backend: runs in parallel")
    p.add_argument(
        "--progress",
        choices=["lines", "off"],
        default="lines",
        help="lines: each run writes a line per evaluation to stderr (env steps, return, speed, "
        "time left)",
    )
    p.add_argument(
        "--no-report", action="store_true", help="do not print and write ROOT/report at the end"
    )
    p.add_argument(
        "--address", default=None, help="ray backend: cluster address (default: start a local Ray)"
    )
    p.add_argument(
        "--max-retries",
        type=int,
        default=3,
        help="ray backend: retries of a run whose worker or node died (default 3); a retry resumes "
        "from the run's last committed checkpoint",
    )
    _add_run_options(p)
    p.set_defaults(func=_cmd_sweep)
