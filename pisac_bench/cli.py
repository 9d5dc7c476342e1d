"""The ``pisac-bench`` command.

Subcommands:
    tasks        print the protocol table
    env          build a task's environment, step it, and print what it observes
    agents       list the registered agents
    check-agent  drive an agent (a name or module:Class) briefly through the contract
    train        train and evaluate one run (resumes a killed run from its checkpoint)
    sweep        agents x tasks x seeds, locally (a process pool) or on a Ray cluster
    report       milestone scores and learning curves of run records
    verify       re-run a record from scratch and compare its evaluations bit for bit
    import       per-seed evaluation curves made elsewhere (a long CSV) as run records, marked imported
    doctor       check what a (GPU) run needs: torch's CUDA build and the driver, rendering, a compiler
    numerics     a numerics mode's settings as shell exports, or the numerics in force here

Exit status: 0 done, 1 a run failed (reason in its summary.json; verify: the rerun differs),
2 bad input (a damaged record file is named with its line), 3 agent error, 4 the storage refused a
write (a full disk or quota, a read-only mount, no permission, an I/O error: the message names the
path; the record is left as the last write before it), 5 the run directory is being trained by
another live process (its pid and host are named), or another attempt of a store's run committed
its next checkpoint first (this one stops, superseded), 130 interrupted (``train``: a first Ctrl-C
stops the run at the end of its episode, with a checkpoint; a second stops it at once).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pisac_bench.errors import AgentError
from pisac_bench.harness.interrupt import RunInterrupted
from pisac_bench.harness.remote_run import RunSuperseded, local_view
from pisac_bench.harness.store import RemoteStore, is_remote, join_root, local_path
from pisac_bench.tasks import PROTOCOL_VERSION, TASKS, protocol_hash

__all__ = ["main"]


def _fmt_score(score: tuple[float, float] | None) -> str:
    from pisac_bench.stats import format_mean_std

    return "-" if score is None else format_mean_std(*score)


def format_task_table() -> str:
    """The protocol table as Markdown."""
    header = (
        "| task | action repeat | collect (agent steps) | CEB pre-train (updates) | "
        "updates / agent step | eval every (env steps) | camera | PI-SAC 100k | PI-SAC 500k |"
    )
    lines = [header, "|" + " --- |" * 9]
    for spec in TASKS.values():
        lines.append(
            f"| {spec.name} | {spec.action_repeat} | {spec.initial_collect_agent_steps} | "
            f"{spec.ceb_pretrain_updates} | {spec.updates_per_agent_step} | "
            f"{spec.eval_every_env_steps} | {spec.camera_id} | "
            f"{_fmt_score(spec.paper_pisac_100k)} | {_fmt_score(spec.paper_pisac_500k)} |"
        )
    lines.append("")
    lines.append(f"protocol {PROTOCOL_VERSION}, hash {protocol_hash()}; episodes are 1000 env steps")
    return "\n".join(lines)


def _cmd_tasks(args: argparse.Namespace) -> int:
    print(format_task_table())
    return 0


def _cmd_env(args: argparse.Namespace) -> int:
    from pisac_bench.wrappers import make_env

    env = make_env(args.task, obs=args.obs, seed=args.seed)
    obs, _ = env.reset()
    total_reward, env_steps = 0.0, 0
    env.action_space.seed(args.seed)
    for _ in range(args.agent_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total_reward += float(reward)
        env_steps += info["env_steps"]
        if terminated or truncated:
            obs, _ = env.reset()
    print(f"task {args.task} ({args.obs}), action repeat {env.settings.action_repeat}")
    print(f"observation space {env.observation_space}; one observation: {obs.shape} {obs.dtype}")
    print(f"action space {env.action_space}")
    print(f"{args.agent_steps} random agent steps = {env_steps} env steps, return {total_reward:.3f}")
    env.close()
    return 0


def _cmd_agents(args: argparse.Namespace) -> int:
    from pisac_bench.agents import agent_names, resolve_agent_class

    names = agent_names()
    width = max(len(name) for name in names)
    for name in names:
        cls = resolve_agent_class(name)
        where = f"{cls.__module__}:{cls.__qualname__}"
        print(f"{name:{width}s} {where} ({cls.obs_kind}, window {cls.window_agent_steps} agent steps)")
    return 0


def _cmd_check_agent(args: argparse.Namespace) -> int:
    from pisac_bench.agents.device import torch_threads
    from pisac_bench.harness.check_agent import check_agent
    from pisac_bench.harness.run_options import key_values
    from pisac_bench.validation import positive_int

    if args.torch_threads is not None:
        torch_threads(positive_int(args.torch_threads, "--torch-threads"))
    report = check_agent(
        args.agent,
        args.task,
        random_agent_steps=args.random_agent_steps,
        agent_steps=args.agent_steps,
        seed=args.seed,
        device=args.device,
        agent_config=key_values(args.agent_config, "--agent-config"),
    )
    print(
        f"agent {report.agent} passed on {report.task} ({report.device}): {report.agent_steps} "
        f"agent steps, {report.updates} updates; last metrics:"
    )
    for key, value in sorted(report.last_metrics.items()):
        print(f"  {key} = {value:.6g}")
    print(
        "run context: bound (bind_run_context)"
        if report.binds_run_context
        else "run context: not taken (no bind_run_context; see docs/agents.md)"
    )
    if report.device_findings:
        print(
            "on a GPU, these calls in update would wait for the device or make tensors on the "
            "default device (pass device= to factories; keep values as tensors):"
        )
        for finding in report.device_findings:
            print(f"  {finding}")
    else:
        print("device: update reads nothing back to the host and makes no tensor on the default device")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from pisac_bench.harness.run_options import run_config_from_args
    from pisac_bench.harness.sweep import default_run_dir
    from pisac_bench.harness.train import TrainingFailed, train

    config = run_config_from_args(args, args.agent, args.task, args.seed)
    run_dir = args.run_dir or default_run_dir(args.root, args.agent, args.task, args.seed)
    try:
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
    from pisac_bench.harness.run_options import run_config_from_args
    from pisac_bench.harness.sweep import plan_sweep, run_sweep

    template = run_config_from_args(args, args.agents[0], args.tasks[0], args.seeds[0])
    plan = plan_sweep(args.agents, args.tasks, args.seeds, template, args.root)
    print(f"sweep of {len(plan)} runs under {args.root} ({args.backend} backend)")

    def show(result):
        print(
            f"  {result.outcome:9s} {result.agent} {result.task} seed {result.seed}: {result.detail}",
            flush=True,
        )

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
        _write_report(finished, join_root(args.root, "report"))
    return 1 if failed else 0


def _write_report(
    run_paths: Sequence[str | Path],
    out: str | Path | None,
    random_episodes: int = 10,
    reference_file: str | None = None,
    reference_agents: Sequence[str] = (),
) -> None:
    """:func:`_write_local_report` of run paths that may be store URIs, into ``out`` (a URI too)."""
    with contextlib.ExitStack() as stack:
        local_paths = [stack.enter_context(local_view(p)) for p in run_paths]
        if out is None or not is_remote(out):
            _write_local_report(
                local_paths, None if out is None else local_path(out), random_episodes,
                reference_file, reference_agents,
            )  # fmt: skip
            return
        staged = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="pisac-bench-report-")))
        _write_local_report(local_paths, staged, random_episodes, reference_file, reference_agents)
        store = RemoteStore(str(out))
        for path in sorted(staged.rglob("*")):
            if path.is_file():
                store.put_file(path, path.relative_to(staged).as_posix())
        print(f"report uploaded to {out}")


def _write_local_report(
    run_paths: Sequence[str | Path],
    out: Path | None,
    random_episodes: int = 10,
    reference_file: str | None = None,
    reference_agents: Sequence[str] = (),
) -> None:
    """Print the milestone report of ``run_paths``; with ``out``, write it and the curves.

    The curves: per task the learning curves and the training metrics' curves.

    ``reference_file`` (a leaderboard): the reported scores of ``reference_agents`` beside the runs.

    ``random_episodes`` > 0 measures the random policy on each task for the baseline column/line.
    """
    from pisac_bench.harness.baselines import random_policy_returns
    from pisac_bench.harness.metric_plots import plot_training_metrics
    from pisac_bench.harness.records import atomic_write_text
    from pisac_bench.harness.report import (
        format_report,
        load_runs,
        plot_learning_curves,
        reference_scores,
    )
    from pisac_bench.harness.storage import check_writable

    if out is not None:  # refused before the random-policy episodes, not after them
        check_writable(out, "report directory")
    runs = load_runs(run_paths)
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
        for path in plot_learning_curves(runs, out, random_returns, references):
            written.append(f"learning curve: {path}")
        for path, _ in plot_training_metrics(runs, out):
            written.append(f"training metrics: {path}")
    print("\n".join([text, *written]))


def _cmd_verify(args: argparse.Namespace) -> int:
    from pisac_bench.harness.config import parse_env_steps
    from pisac_bench.harness.verify import format_verification, verify_run

    env_steps = parse_env_steps(args.env_steps) if args.env_steps is not None else None
    with local_view(args.run_dir) as run_dir:  # a store's record: its files, pulled
        result = verify_run(run_dir, env_steps)
    result.run_dir = str(args.run_dir)
    print(format_verification(result))
    return 0 if result.identical else 1


def _cmd_track(args: argparse.Namespace) -> int:
    from pisac_bench.harness.records import RunRecord

    with local_view(args.run_a) as run_a, local_view(args.run_b) as run_b:
        return _track(args, RunRecord(run_a), RunRecord(run_b))


def _track(args: argparse.Namespace, *records: Any) -> int:
    from pisac_bench.harness.config import parse_env_steps
    from pisac_bench.harness.tracking import format_tracking, metric_tracking

    for record in records:
        if not record.exists():
            raise ValueError(f"{record.dir} holds no run record (config.json missing)")
    limit = parse_env_steps(args.env_steps) if args.env_steps is not None else None
    a, b = records
    rows = metric_tracking(a.metrics(), b.metrics(), limit)
    print(f"A: {args.run_a}\nB: {args.run_b}\n")
    print(format_tracking(rows, "A", "B"))
    returns_b = {e["env_steps"]: e["mean_return"] for e in b.evals()}
    print("| env steps | return A | return B |\n| --- | --- | --- |")
    for entry in a.evals():
        if entry["env_steps"] in returns_b and (limit is None or entry["env_steps"] <= limit):
            print(
                f"| {entry['env_steps']} | {entry['mean_return']:.1f} | {returns_b[entry['env_steps']]:.1f} |"
            )
    return 0


def _cmd_doctor(args: argparse.Namespace) -> int:
    from pisac_bench.doctor import checks_as_dicts, doctor_checks, format_checks

    checks = doctor_checks(render=not args.no_render)
    print(json.dumps(checks_as_dicts(checks), indent=1) if args.json else format_checks(checks))
    return 1 if any(c.status == "fail" for c in checks) else 0


def _cmd_numerics(args: argparse.Namespace) -> int:
    from pisac_bench.numerics import numerics_record, run_kernels, shell_assignments

    if args.here:
        with run_kernels(args.mode):
            print(json.dumps(numerics_record(args.mode), indent=1))
    else:
        print(shell_assignments(args.mode))
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    if args.random_episodes < 0:
        raise ValueError(f"--random-episodes must be 0 (off) or more, got {args.random_episodes}")
    _write_report(
        args.runs,
        args.out,
        args.random_episodes,
        args.references,
        args.reference_agents,
    )
    return 0


def _add_run_options(p: argparse.ArgumentParser) -> None:
    from pisac_bench.harness.run_options import add_run_options

    p.add_argument("--root", default="runs", help="directory of run records (default: runs)")
    add_run_options(p)


def _add_environment_commands(sub: Any) -> None:
    """The subcommands tasks, env, agents and check-agent."""
    p = sub.add_parser("tasks", help="print the protocol table")
    p.set_defaults(func=_cmd_tasks)
    p = sub.add_parser("env", help="build a task's env, take random steps, print observations")
    p.add_argument("task", help="a benchmark task, e.g. cheetah-run")
    p.add_argument("--obs", choices=["pixels", "states"], default="pixels")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--agent-steps", type=int, default=10, help="random agent steps to take")
    p.set_defaults(func=_cmd_env)
    p = sub.add_parser("agents", help="list the registered agents")
    p.set_defaults(func=_cmd_agents)
    p = sub.add_parser("check-agent", help="drive an agent briefly through the contract")
    p.add_argument("agent", help="a registered name (pisac, sac, state-sac) or package.module:Class")
    p.add_argument("--task", default="cartpole-swingup")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="cpu, cuda, cuda:N (default: CUDA when present)")
    p.add_argument(
        "--agent-config",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="agent options, as train takes them (e.g. batch_size=32 for a quicker check)",
    )
    p.add_argument("--random-agent-steps", type=int, default=20)
    p.add_argument("--agent-steps", type=int, default=5, help="agent steps with act + update")
    p.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch intra-op threads of the check, as train takes them (default: torch's, one per core)",
    )
    p.set_defaults(func=_cmd_check_agent)


def _add_run_commands(sub: Any) -> None:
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


def _cmd_import(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.curves import import_curves

    provenance = {
        "source": args.source,
        "code": args.code,
        "hardware": args.hardware,
        "protocol_statement": args.protocol_statement,
    }
    written = import_curves(args.csv, args.root, provenance)
    print(f"{len(written)} run records imported under {args.root} (marked imported):")
    for path in written:
        print(f"  {path}")
    return 0


def _add_import_command(sub: Any) -> None:
    p = sub.add_parser(
        "import",
        help="per-seed evaluation curves made elsewhere (long CSV) as run records marked imported",
        description="Columns: agent,task,seed,env_steps,episode,return (episode: 0, 1, ... or "
        "'mean' for a row that is an evaluation's mean). Nothing is written unless the whole file "
        "and every target directory are good.",
    )
    p.add_argument("csv", help="the curves file (pisac-bench leaderboard export --curves writes one)")
    p.add_argument("--root", required=True, help="records go to ROOT/AGENT/TASK/seed_N")
    p.add_argument("--source", default=None, help="where the curves come from (a paper, a results file)")
    p.add_argument("--code", default=None, help="the code that made them (a URL with its commit)")
    p.add_argument("--hardware", default=None, help="what they ran on (e.g. 'one NVIDIA V100')")
    p.add_argument(
        "--protocol-statement",
        default=None,
        help="how the runs followed the protocol (action repeat, evaluation episodes, "
        "deterministic policy) and what differs; required",
    )
    p.set_defaults(func=_cmd_import)


def _add_record_commands(sub: Any) -> None:
    """The subcommands report, verify, import, track and doctor."""
    _add_import_command(sub)
    p = sub.add_parser("report", help="milestone table and learning curves of run records")
    p.add_argument("runs", nargs="+", help="run directories, or directories containing them")
    p.add_argument(
        "--out",
        default=None,
        help="write report.md and, per task, the learning curves (TASK.png) and the training "
        "metrics' curves (TASK-training.png: losses, temperature, entropy, CEB bounds) here",
    )
    p.add_argument(
        "--random-episodes",
        type=int,
        default=10,
        help="episodes of the uniform random policy per task, for the baseline (0: none)",
    )
    p.add_argument(
        "--references",
        default=None,
        metavar="LEADERBOARD",
        help="a leaderboard file (e.g. leaderboards/reference.json) whose reported scores to show "
        "beside the runs of the main protocol",
    )
    p.add_argument(
        "--reference-agents",
        nargs="+",
        default=["DrQ", "DrQ-v2"],
        help="the agents of --references to show (default: DrQ DrQ-v2)",
    )
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("verify", help="re-run a record from scratch and compare it bit for bit")
    p.add_argument("run_dir", help="a run directory (with config.json, evals.json)")
    p.add_argument(
        "--env-steps",
        default=None,
        help="how far to re-run (default: the record's checkpoint interval, e.g. 10k)",
    )
    p.set_defaults(func=_cmd_verify)

    p = sub.add_parser(
        "track", help="how closely two runs' training metrics track each other (bf16 vs fp32)"
    )
    p.add_argument("run_a", help="the reference run directory")
    p.add_argument("run_b", help="the run compared with it")
    p.add_argument("--env-steps", default=None, help="compare up to this env step (e.g. 10k)")
    p.set_defaults(func=_cmd_track)

    p = sub.add_parser("doctor", help="check torch/CUDA/driver, rendering and a C compiler, with fixes")
    p.add_argument("--json", action="store_true", help="the checks as JSON")
    p.add_argument("--no-render", action="store_true", help="skip building a pixel env")
    p.set_defaults(func=_cmd_doctor)

    p = sub.add_parser(
        "numerics",
        help="a numerics mode's settings as shell exports (for your own program), or what is in force",
    )
    p.add_argument("--mode", choices=("fast", "portable"), default="portable")
    p.add_argument(
        "--here", action="store_true", help="print this process's numerics as a run records them"
    )
    p.set_defaults(func=_cmd_numerics)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pisac-bench``."""
    parser = argparse.ArgumentParser(prog="pisac-bench", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_environment_commands(sub)
    _add_run_commands(sub)
    _add_record_commands(sub)

    from pisac_bench.leaderboards.cli import add_leaderboard_parser

    add_leaderboard_parser(sub)
    return parser


def _numerics_of(args: argparse.Namespace) -> str | None:
    """The numerics mode a command's runs need: ``--numerics``, or the record's for ``verify``."""
    if getattr(args, "numerics", None):
        return str(args.numerics)
    if args.command == "verify" and not is_remote(args.run_dir):
        config = Path(args.run_dir) / "config.json"
        with contextlib.suppress(OSError, ValueError, AttributeError):
            return str(json.loads(config.read_text()).get("config", {}).get("numerics", "fast"))
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``pisac-bench``; returns the exit status.

    As a command (``argv`` None), a run in ``--numerics portable`` (or the verification of such a
    record) first restarts itself with the mode's settings, before torch loads
    (:func:`pisac_bench.numerics.restart_with_settings`); called with ``argv``, it refuses such a
    run where the settings are not in force.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    from pisac_bench.harness.run_lock import RunDirBusy
    from pisac_bench.harness.storage import StorageError, storage_error
    from pisac_bench.numerics import NumericsError, restart_with_settings

    mode = _numerics_of(args)
    if argv is None and mode is not None:
        try:
            restart_with_settings(mode, sys.argv[1:])
        except NumericsError as error:
            print(f"pisac-bench: error: {error}", file=sys.stderr)
            return 2
    try:
        return int(args.func(args))
    except BrokenPipeError:  # the reader went away (`pisac-bench agents | head`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except (FileNotFoundError, ValueError, TypeError) as error:
        print(f"pisac-bench: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a StorageError, a refusal by errno, a store's (credentials, endpoint)
        converted = storage_error(error, error.filename or "?", "accessing")
        text = (
            str(converted) if isinstance(converted, StorageError) else f"{type(error).__name__}: {error}"
        )
        print(f"pisac-bench: storage error: {text}", file=sys.stderr)
        return 4
    except (RunDirBusy, RunSuperseded) as error:  # another process or attempt owns the run
        print(f"pisac-bench: error: {error}", file=sys.stderr)
        return 5
    except AgentError as error:
        print(f"pisac-bench: agent error: {error}", file=sys.stderr)
        return 3
    except RunInterrupted as stopped:
        print(f"pisac-bench: {stopped}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(
            "pisac-bench: interrupted; run the same command again to continue from the last checkpoints",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
