"""``pisac-bench leaderboard ...``: build, validate, aggregate, render, compare, export, reference.

Every command validates its input file first; a bad file, a refused run or a duplicate entry is an
error (exit status 2) and nothing is written. Files are written atomically.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from pisac_bench.harness.records.run_record import atomic_write_text
from pisac_bench.tasks import PROTOCOLS

__all__ = ["add_parsers"]


def _emit(text: str, output: str | None) -> None:
    """Write ``text`` atomically to ``output``, or print it when there is none."""
    if output:
        atomic_write_text(Path(output), text)
        print(f"written {output}")
    else:
        print(text, end="")


def _budget(text: str) -> int:
    from pisac_bench.harness.run.config import parse_env_steps

    return parse_env_steps(text)


def _cmd_build(args: argparse.Namespace) -> int:
    from pisac_bench.harness.run.remote_run import local_view
    from pisac_bench.leaderboards.build import (
        empty_leaderboard,
        file_protocol,
        measured_entries,
        merge_entries,
        write_leaderboard,
    )
    from pisac_bench.leaderboards.validate import load_leaderboard
    from pisac_bench.tasks import DEFAULT_PROTOCOL

    out = Path(args.output)
    if out.exists():
        base = load_leaderboard(out)
        if args.protocol and args.protocol != file_protocol(base):
            raise ValueError(
                f"{out} is a leaderboard of protocol {file_protocol(base)}, not {args.protocol}: "
                "write the entries of another protocol to a file of their own"
            )
    else:
        base = empty_leaderboard(args.description or "", args.protocol or DEFAULT_PROTOCOL)
    with contextlib.ExitStack() as stack:  # a store's records: their files, pulled byte for byte
        runs: list[str | Path] = [stack.enter_context(local_view(path)) for path in args.runs]
        entries, refused = measured_entries(
            runs,
            skip_refused=args.skip_refused,
            agent_name=args.agent_name,
            protocol=file_protocol(base),
        )
    for path, reason in refused.items():
        print(f"skipped {path}: {reason}")
    if not entries:
        raise ValueError("no run record reached a milestone (100k or 500k env steps): nothing to build")
    merged = merge_entries(base, entries, replace=args.replace)
    write_leaderboard(merged, out)
    action = "merged into" if base["entries"] else "written to"
    imported = sum(e["provenance"]["kind"] == "imported" for e in entries)
    kinds = f"{len(entries) - imported} measured" + (f" and {imported} imported" if imported else "")
    print(f"{kinds} entries {action} {out} ({len(merged['entries'])} entries in all)")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.validate import LeaderboardInvalid, load_leaderboard

    failed = False
    for path in args.files:
        try:
            data = load_leaderboard(path)
        except LeaderboardInvalid as error:
            print(error, file=sys.stderr)
            failed = True
            continue
        print(
            f"{path}: valid ({len(data['entries'])} entries, protocol {data['protocol']['version']} {data['protocol']['hash']})"
        )
        if args.records:
            from pisac_bench.leaderboards.build import record_problems

            problems = record_problems(data, args.records)
            for problem in problems:
                print(f"{path}: {problem}", file=sys.stderr)
            if problems:
                failed = True
            else:
                print(f"{path}: every measured entry matches its run records in {args.records}")
    return 2 if failed else 0


def _load_with(path: str, others: list[str] | None) -> dict[str, Any]:
    """The leaderboard at ``path``, with the entries and sources of ``others`` beside its own.

    Each file is validated on its own; the combination is shown, never written.
    """
    from pisac_bench.leaderboards.validate import load_leaderboard

    data = load_leaderboard(path)
    for other in others or []:
        extra = load_leaderboard(other)
        data = {
            **data,
            "sources": {**data.get("sources", {}), **extra.get("sources", {})},
            "entries": [*data["entries"], *extra["entries"]],
        }
    return data


def _cmd_render(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.render import render_html, render_markdown

    data = _load_with(args.file, args.with_files)
    if args.format == "md":
        _emit(render_markdown(data, per_seed=args.per_seed), args.output)
        return 0
    if not args.output:
        raise ValueError("--format html needs -o OUT.html (the page and its PNG plots are files)")
    tasks = args.tasks or None
    written = render_html(
        data,
        args.output,
        run_paths=args.runs or (),
        reps=args.reps,
        **({"aggregate_tasks": tasks} if tasks else {}),
    )
    for path in written:
        print(f"written {path}")
    return 0


def _cmd_aggregate(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.aggregate import METRICS, aggregate_intervals, score_matrices
    from pisac_bench.leaderboards.render import PLANET_TASKS
    from pisac_bench.leaderboards.validate import load_leaderboard

    data = load_leaderboard(args.file)
    matrices = score_matrices(
        data["entries"], args.budget, agents=args.agents or None, tasks=args.tasks or list(PLANET_TASKS)
    )
    estimates = aggregate_intervals(matrices, reps=args.reps)
    tasks = next(iter(matrices.values())).tasks
    print(f"{args.budget} env steps, scores / 1000, over {len(tasks)} tasks: {', '.join(tasks)}")
    print("95% stratified-bootstrap CIs (rliable), " + f"{args.reps} replications")
    print("| agent | runs | " + " | ".join(METRICS) + " |")
    print("| --- | --- |" + " --- |" * len(METRICS))
    for agent, metrics in estimates.items():
        cells = " | ".join(f"{m.point:.3f} [{m.low:.3f}, {m.high:.3f}]" for m in metrics.values())
        print(f"| {agent} | {matrices[agent].scores.shape[0]} | {cells} |")
    for agent, matrix in matrices.items():
        if matrix.note:
            print(f"note: {agent}: {matrix.note}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.compare import compare, format_comparison

    data = _load_with(args.file, args.with_files)
    print(format_comparison(compare(data, args.agent, args.baseline, reps=args.reps)), end="")
    return 0


def _export_curves(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.curves import (
        curves_from_records,
        curves_from_reference,
        select_curves,
        write_curves,
    )

    curves = curves_from_records(args.curves) if args.curves else {}
    if args.reference_dir:
        reference = curves_from_reference(args.reference_dir)
        clash = sorted(set(curves) & set(reference))
        if clash:
            raise ValueError(f"run records and reference curves both give {clash[0]}")
        curves.update(reference)
    max_env_steps = None if args.max_env_steps is None else _budget(args.max_env_steps)
    curves = select_curves(curves, args.agent or None, args.tasks or None, max_env_steps)
    text = write_curves(curves, args.output)
    if args.output is None:
        print(text, end="")
    else:
        print(f"{len(curves)} curves ({text.count(chr(10)) - 1} rows) written to {args.output}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.aggregate import model_index, score_matrices
    from pisac_bench.leaderboards.compare import resolve_label
    from pisac_bench.leaderboards.validate import load_leaderboard

    if args.curves is not None or args.reference_dir:
        if args.file is not None:
            raise ValueError("--curves exports run records' curves, not a leaderboard file: drop FILE")
        return _export_curves(args)
    if args.file is None:
        raise ValueError("give a leaderboard FILE, or --curves RUNS for the long curves CSV")
    data = load_leaderboard(args.file)
    exported: Any
    if args.format == "model-index":
        if not args.agent or len(args.agent) != 1:
            raise ValueError("--format model-index needs exactly one --agent NAME")
        exported = model_index(data, resolve_label(data, args.agent[0]))
    else:
        agents = [resolve_label(data, a) for a in args.agent] if args.agent else None
        exported = {}
        for budget in (100_000, 500_000):
            try:
                matrices = score_matrices(
                    data["entries"], budget, agents=agents, tasks=args.tasks or None
                )
            except ValueError:
                continue
            exported[str(budget)] = {
                agent: {
                    "tasks": list(m.tasks),
                    "seeds": m.seeds,
                    "scores": m.scores.tolist(),
                    "note": m.note,
                }
                for agent, m in matrices.items()
            }
        if not exported:
            raise ValueError("no per-seed scores to export for these agents and tasks")
    _emit(json.dumps(exported, indent=1) + "\n", args.output)
    return 0


def _cmd_reference(args: argparse.Namespace) -> int:
    from pisac_bench.leaderboards.build import write_leaderboard
    from pisac_bench.leaderboards.reference import build_reference

    data = build_reference(args.source)
    write_leaderboard(data, args.output)
    print(f"{len(data['entries'])} reference entries written to {args.output}")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default 2000)")
    p.add_argument(
        "--tasks",
        nargs="*",
        default=None,
        help="tasks to aggregate over (default: the six PlaNet tasks)",
    )


def _with_files(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--with",
        dest="with_files",
        nargs="*",
        default=None,
        metavar="FILE",
        help="other leaderboards to show beside it (e.g. leaderboards/reference.json)",
    )


def _add_reading_commands(cmds: Any) -> None:
    """The subcommands render, aggregate, compare, export and reference."""
    p = cmds.add_parser("render", help="Markdown table, or an HTML page with plots")
    p.add_argument("file")
    _with_files(p)
    p.add_argument("--format", choices=["md", "html"], default="md")
    p.add_argument("-o", "--output", default=None, help="output file (md: default stdout)")
    p.add_argument("--runs", nargs="*", default=None, help="run records for learning curves (html)")
    p.add_argument("--per-seed", action="store_true", help="md: add a table of per-seed scores")
    _common(p)
    p.set_defaults(func=_cmd_render)

    p = cmds.add_parser("aggregate", help="IQM, mean, median, optimality gap with bootstrap CIs")
    p.add_argument("file")
    p.add_argument("--budget", type=_budget, default=100_000, help="100k or 500k env steps")
    p.add_argument(
        "--agents", nargs="*", default=None, help="agent labels (default: all with per-seed scores)"
    )
    _common(p)
    p.set_defaults(func=_cmd_aggregate)

    p = cmds.add_parser("compare", help="an agent against a baseline (default PI-SAC)")
    p.add_argument("file")
    _with_files(p)
    p.add_argument("--agent", required=True)
    p.add_argument("--baseline", default="PI-SAC")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default 2000)")
    p.set_defaults(func=_cmd_compare)

    p = cmds.add_parser(
        "export",
        help="rliable score matrices or Hugging Face model-index metadata of a leaderboard; "
        "--curves: per-seed curves of run records as a long CSV",
    )
    p.add_argument("file", nargs="?", default=None, help="a leaderboard file (not with --curves)")
    p.add_argument(
        "--curves",
        nargs="*",
        default=None,
        metavar="RUNS",
        help="run directories (or directories holding them): every evaluation episode as rows "
        "agent,task,seed,env_steps,episode,return (pisac-bench import reads it)",
    )
    p.add_argument(
        "--reference-dir",
        default=None,
        help="with --curves: also the DrQ and DrQ-v2 per-seed curves of this reference directory",
    )
    p.add_argument(
        "--max-env-steps",
        default=None,
        help="with --curves: only the points up to these env steps (e.g. 500k)",
    )
    p.add_argument("--format", choices=["rliable", "model-index"], default="rliable")
    p.add_argument(
        "--agent", nargs="*", default=None, help="agents (model-index: exactly one; --curves: these)"
    )
    p.add_argument("--tasks", nargs="*", default=None, help="tasks (--curves: these)")
    p.add_argument("-o", "--output", default=None)
    p.set_defaults(func=_cmd_export)

    p = cmds.add_parser("reference", help="the reference leaderboard from published data files")
    p.add_argument(
        "--source", required=True, help="directory with published_scores.json and the per-seed files"
    )
    p.add_argument("-o", "--output", required=True)
    p.set_defaults(func=_cmd_reference)


def add_parsers(sub: Any) -> None:
    """Add ``leaderboard`` and its subcommands to the ``pisac-bench`` parser."""
    lb = sub.add_parser("leaderboard", help="build, validate, render and compare leaderboard files")
    cmds = lb.add_subparsers(dest="leaderboard_command", required=True)

    p = cmds.add_parser("build", help="measured entries from finished run records (merged into FILE)")
    p.add_argument("runs", nargs="+", help="run directories, or directories containing them")
    p.add_argument(
        "-o", "--output", required=True, help="leaderboard file; an existing one is merged into"
    )
    p.add_argument(
        "--skip-refused", action="store_true", help="build from the acceptable runs, listing the others"
    )
    p.add_argument(
        "--agent-name", default=None, help="name of the agent in the entries (default: the run's)"
    )
    p.add_argument(
        "--replace", action="store_true", help="replace entries of the same agent, task and budget"
    )
    p.add_argument("--description", default=None, help="description of a new file")
    p.add_argument(
        "--protocol",
        default=None,
        choices=list(PROTOCOLS),
        help="the protocol of a new file: pisac (default) or representation; runs of another "
        "protocol are refused (an existing file keeps its own)",
    )
    p.set_defaults(func=_cmd_build)

    p = cmds.add_parser("validate", help="schema and consistency checks")
    p.add_argument("files", nargs="+")
    p.add_argument(
        "--records",
        default=None,
        metavar="DIR",
        help="also check each measured entry against its run record DIR/AGENT/TASK/seed_N: the "
        "files' sha256 and the score from evals.json's episode returns",
    )
    p.set_defaults(func=_cmd_validate)

    _add_reading_commands(cmds)
