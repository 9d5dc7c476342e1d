"""The harness: train and evaluate any agent on the protocol, keep its records, report them.

Four wings:

- :mod:`pisac_bench.harness.run`: a run's config (``config``, ``options``), its plan (``plan``:
  resolved before anything is built) and wiring (``setup``, ``agent_setup``, ``prefetch``), the train
  loop (``train``, ``schedule``, ``progress``, ``interrupt``), checkpoints and resume
  (``checkpoint``, ``resume``, ``transfer``), sweeps (``sweep``, ``ray_preflight``,
  ``remote_run``) and the contract check (``check_agent``);
- :mod:`pisac_bench.harness.evaluation`: episodes and worker pools (``episodes``), a run's
  evaluator (``run_evals``), videos and the random policy's baseline;
- :mod:`pisac_bench.harness.records`: run records (``run_record``, ``types``), storage faults
  (``storage``), object stores (``store``) and the one-owner lock (``run_lock``);
- :mod:`pisac_bench.harness.report`: the runs a report reads, its tables, curves and files, metric
  plots, tracking and verification.

This package is a lazy face (as Gymnasium's wrappers package is): ``import pisac_bench.harness``
loads none of the wings (nor torch), and each name below is imported from its wing on first use,
e.g. ``from pisac_bench.harness import train, RunConfig``.
"""

from __future__ import annotations

import importlib
from typing import Any

#: The face's names and the wing modules they come from.
_EXPORTS = {
    "EvalSchedule": "run.schedule",
    "agent_steps_to_env_steps": "run.schedule",
    "env_steps_to_agent_steps": "run.schedule",
    "RunConfig": "run.config",
    "parse_env_steps": "run.config",
    "RunPlan": "run.plan",
    "plan_run": "run.plan",
    "build_run": "run.setup",
    "TrainingFailed": "run.train",
    "train": "run.train",
    "check_agent": "run.check_agent",
    "plan_sweep": "run.sweep",
    "run_sweep": "run.sweep",
    "RunRecord": "records.run_record",
    "RunRecordError": "records.run_record",
    "find_runs": "records.run_record",
    "load_runs": "report.runs",
    "format_report": "report.tables",
    "milestone_rows": "report.tables",
    "plot_learning_curves": "report.curves",
    "verify_run": "report.verify",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """The face's ``name``, imported from its wing (then kept in this module)."""
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
