"""pisac-bench: benchmark continuous-control agents on the DeepMind Control Suite against PI-SAC.

The command's parsers and handlers, each command's parser beside its handler, one module per group.

Subcommands (``pisac-bench --help`` lists them from the parser; a test holds this list to it):
    tasks        print the protocol table
    env          build a task's environment, step it, and print what it observes
    agents       list the registered agents
    check-agent  drive an agent (a name or module:Class) briefly through the contract
    train        train and evaluate one run (resumes a killed run from its checkpoint)
    sweep        agents x tasks x seeds, locally (a process pool) or on a Ray cluster
    import       per-seed evaluation curves made elsewhere (a long CSV) as run records, marked imported
    report       milestone scores and learning curves of run records
    verify       re-run a record from scratch and compare its evaluations bit for bit
    track        how closely two runs' training metrics follow each other
    doctor       check what a (GPU) run needs: torch's CUDA build and the driver, rendering, a compiler
    numerics     a numerics mode's settings as shell exports, or the numerics in force here
    leaderboard  build, validate, render, aggregate, compare and export leaderboard files

Groups: :mod:`~pisac_bench.cli.environment` (tasks, env, agents, check-agent),
:mod:`~pisac_bench.cli.runs` (train, sweep), :mod:`~pisac_bench.cli.records` (import, report,
verify, track, doctor, numerics), :mod:`~pisac_bench.cli.leaderboard` (leaderboard ...).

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
from collections.abc import Sequence
from pathlib import Path

from pisac_bench.errors import AgentError
from pisac_bench.harness.records.store import is_remote
from pisac_bench.harness.run.interrupt import RunInterrupted
from pisac_bench.harness.run.remote_run import RunSuperseded

__all__ = ["build_parser", "command_names", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pisac-bench``: every group's commands."""
    from pisac_bench.cli import environment, leaderboard, records, runs

    doc = __doc__ or ""
    parser = argparse.ArgumentParser(
        prog="pisac-bench",
        description=doc.split("\n")[0].removeprefix("pisac-bench: "),
        epilog=doc[doc.index("Exit status") :].strip().replace("``", "'"),
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in (environment, runs, records, leaderboard):
        group.add_parsers(sub)
    return parser


def command_names() -> list[str]:
    """The subcommands the parser has, in its order."""
    parser = build_parser()
    subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return [name for action in subparsers for name in action.choices]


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
    from pisac_bench.harness.records.run_lock import RunDirBusy
    from pisac_bench.harness.records.storage import StorageError, directory_error, storage_error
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
        if converted is error:  # not a refusal: a file where a directory is needed (mkdir -p)?
            converted = directory_error(error, error.filename or "?")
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
