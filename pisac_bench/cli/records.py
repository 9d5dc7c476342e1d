"""``pisac-bench import | report | verify | track | doctor | numerics``: records and checks."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pisac_bench.harness.run.remote_run import local_view

__all__ = ["add_parsers"]


def _cmd_import(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.curves import format_imported, import_curves

    provenance = {
        "source": args.source,
        "code": args.code,
        "hardware": args.hardware,
        "protocol_statement": args.protocol_statement,
    }
    written = import_curves(args.csv, args.root, provenance)
    print(f"{len(written)} run records imported under {args.root} (marked imported), by agent and task:")
    print(format_imported(written))
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    if args.random_episodes < 0:
        raise ValueError(f"--random-episodes must be 0 (off) or more, got {args.random_episodes}")
    from pisac_bench.harness.report.files import write_report

    write_report(
        args.runs,
        args.out,
        args.random_episodes,
        args.references,
        args.reference_agents,
        args.reference_curves,
        args.reference_curve_agents,
    )
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from pisac_bench.harness.report.verify import format_verification, verify_run
    from pisac_bench.harness.run.config import parse_env_steps

    env_steps = parse_env_steps(args.env_steps) if args.env_steps is not None else None
    with local_view(args.run_dir) as run_dir:  # a store's record: its files, pulled
        result = verify_run(run_dir, env_steps)
    result.run_dir = str(args.run_dir)
    print(format_verification(result))
    return 0 if result.identical else 1


def _cmd_track(args: argparse.Namespace) -> int:
    from pisac_bench.harness.records.run_record import RunRecord

    with local_view(args.run_a) as run_a, local_view(args.run_b) as run_b:
        return _track(args, RunRecord(run_a), RunRecord(run_b))


def _track(args: argparse.Namespace, *records: Any) -> int:
    from pisac_bench.harness.report.tracking import format_eval_pairs, format_tracking, metric_tracking
    from pisac_bench.harness.run.config import parse_env_steps

    for record in records:
        if not record.exists():
            raise ValueError(f"{record.dir} holds no run record (config.json missing)")
    limit = parse_env_steps(args.env_steps) if args.env_steps is not None else None
    a, b = records
    lines = a.metrics(), b.metrics()
    for record, run_lines in zip(records, lines, strict=True):
        if not run_lines:
            raise ValueError(
                f"{record.dir} has no training metrics ({record.metrics_path.name} is missing or "
                "empty: a run stopped before its first metrics window, or an imported curve); "
                "track compares two runs' metric windows"
            )
    rows = metric_tracking(*lines, limit)
    evals = format_eval_pairs(a.evals(), b.evals(), limit)  # read all before printing any
    print(f"A: {args.run_a}\nB: {args.run_b}\n")
    print(format_tracking(rows, "A", "B"))
    print(evals)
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


def add_parsers(sub: Any) -> None:
    """The subcommands import, report, verify, track, doctor and numerics."""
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
    p.add_argument(
        "--reference-curves",
        default=None,
        metavar="CSV",
        help="a long curves CSV (e.g. leaderboards/sources/reference_curves.csv, DrQ's and "
        "DrQ-v2's per-seed curves) whose seeds to draw in the learning curves of main-protocol "
        "runs: each agent's mean and its lowest to highest seed",
    )
    p.add_argument(
        "--reference-curve-agents",
        nargs="+",
        default=None,
        help="the agents of --reference-curves to draw (default: all of the file's)",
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
