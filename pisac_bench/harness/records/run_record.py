"""The run record: one directory per run, every file written atomically (temp file + rename).

Files:
    config.json    the resolved run config, protocol version and hash, package versions, device
    evals.json     per evaluation point: env_steps, agent_steps, the 10 episode returns, their mean
    metrics.jsonl  training metrics (means over windows of updates), one JSON object per line
    summary.json   status (running / finished / failed), reason, progress, milestone scores
    traceback.txt  the full traceback of a run that failed (the summary has its last line)
    checkpoint/    the latest checkpoint (see :mod:`pisac_bench.harness.run.checkpoint`)
    superseded-<UTC time>/  the files of an earlier try that had to start over (its checkpoint was
                   gone); kept, never read as a run

Status values: ``running`` (also a run that was killed: resume it), ``finished``, ``failed``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench.errors import AgentError
from pisac_bench.harness.records.storage import atomic_write_text, writing
from pisac_bench.harness.records.types import ConfigRecord, EvalEntry, RunSummary

__all__ = [
    "find_runs",
    "MetricWriter",
    "RunRecord",
    "RunRecordError",
    "atomic_write_json",
    "atomic_write_text",
    "check_eval_entries",
    "check_summary",
    "milestones_from_evals",
    "read_json",
]

STATUSES = ("running", "finished", "failed")
SUPERSEDED_PREFIX = "superseded-"
_RECORD_FILES = ("config.json", "evals.json", "metrics.jsonl", "summary.json")


class RunRecordError(ValueError):
    """A run directory is unusable for what was asked (another run's, unreadable, ...)."""


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def atomic_write_json(path: Path, data: Any) -> None:
    """Atomically write ``data`` as indented JSON (non-finite floats become null)."""
    atomic_write_text(path, json.dumps(_finite_or_none(data), indent=1, sort_keys=False) + "\n")


_JSON_NAMES = {dict: "an object ({...})", list: "a list ([...])"}
#: What to do about a damaged record file (the end of every such :class:`RunRecordError`).
DAMAGED_FILE_ADVICE = "restore it from a copy, or set the run directory aside and train the run again"


def read_json(path: Path, shape: type[dict] | type[list] | None = None) -> Any:
    """Read a JSON file, with a :class:`RunRecordError` that names the file if it is broken.

    ``shape``: the JSON value the file must hold at its top (``dict`` or ``list``; a list's items
    objects); anything else is damage too.
    """
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as error:  # ValueError: json's decode error, or not UTF-8 text
        raise RunRecordError(
            f"{path} is damaged: not readable JSON ({error}); {DAMAGED_FILE_ADVICE}"
        ) from error
    if shape is None:
        return data
    where, value, wanted = "it holds", data, shape
    if isinstance(data, list) and shape is list:
        bad = [i for i, item in enumerate(data) if not isinstance(item, dict)]
        if not bad:
            return data
        where, value, wanted = f"its item {bad[0]} is", data[bad[0]], dict
    elif isinstance(data, shape):
        return data
    raise RunRecordError(
        f"{path} is damaged: {where} {type(value).__name__} JSON where {_JSON_NAMES[wanted]} "
        f"belongs; {DAMAGED_FILE_ADVICE}"
    )


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _is_finite_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _eval_entry_problem(entry: dict[str, Any]) -> str | None:
    """What is wrong with one ``evals.json`` entry, or None (see :func:`check_eval_entries`)."""
    if not _is_count(entry.get("env_steps")):
        return f"env_steps is {entry.get('env_steps')!r}, not a whole number >= 0"
    returns = entry.get("returns")
    if not isinstance(returns, list) or not returns:
        return f"returns is {returns!r}, not a list of episode returns"
    bad = [i for i, r in enumerate(returns) if not _is_finite_number(r)]
    if bad:
        return f"episode {bad[0]}'s return is {returns[bad[0]]!r}, not a finite number"
    if not _is_finite_number(entry.get("mean_return")):
        return f"mean_return is {entry.get('mean_return')!r}, not a finite number"
    for key in ("agent_steps", "updates"):  # None: an imported curve's, not known
        if key in entry and entry[key] is not None and not _is_count(entry[key]):
            return f"{key} is {entry[key]!r}, not a whole number >= 0"
    if "milestone" in entry and not isinstance(entry["milestone"], bool):
        return f"milestone is {entry['milestone']!r}, not true or false"
    return None


def check_eval_entries(evals: list[dict[str, Any]], where: str | Path) -> list[EvalEntry]:
    """``evals`` as read from ``evals.json`` (a list of objects), checked entry by entry.

    Each entry has ``env_steps`` (a whole number, larger than the entry before's), ``returns`` (a
    non-empty list of finite numbers), a finite ``mean_return``, and where present whole-number
    ``agent_steps`` and ``updates`` (or null) and a boolean ``milestone``.

    Raises:
        RunRecordError: the first entry that breaks this, with what is wrong and what to do.

    >>> check_eval_entries([{"env_steps": 0, "returns": [1.0], "mean_return": 1.0}], "evals.json")
    [{'env_steps': 0, 'returns': [1.0], 'mean_return': 1.0}]
    >>> try:
    ...     check_eval_entries([{"env_steps": 0, "returns": [1.0, None], "mean_return": 1.0}], "e")
    ... except RunRecordError as error:
    ...     print(str(error)[:85])
    e is damaged: its entry 0 (the evaluation at 0 env steps): episode 1's return is None
    """
    previous: int | None = None
    for index, entry in enumerate(evals):
        problem = _eval_entry_problem(entry)
        if problem is None and previous is not None and entry["env_steps"] <= previous:
            problem = f"its env_steps do not follow the entry before's ({previous})"
        if problem is not None:
            raise RunRecordError(
                f"{where} is damaged: its entry {index} (the evaluation at "
                f"{entry.get('env_steps')!r} env steps): {problem}; {DAMAGED_FILE_ADVICE}"
            )
        previous = entry["env_steps"]
    return evals  # type: ignore[return-value]  # checked above


def _is_finite_or_none(value: Any) -> bool:
    return value is None or _is_finite_number(value)


def _is_milestones(value: Any) -> bool:
    return isinstance(value, dict) and all(
        isinstance(k, str) and k.isdigit() and _is_finite_number(v) for k, v in value.items()
    )


#: What each ``summary.json`` field must be where present, and how a message says it.
_SUMMARY_FIELDS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "status": (lambda v: v in STATUSES, "one of " + ", ".join(STATUSES)),
    "reason": (lambda v: v is None or isinstance(v, str), "text or null"),
    "agent": (lambda v: isinstance(v, str), "text"),
    "task": (lambda v: isinstance(v, str), "text"),
    "off_protocol": (lambda v: isinstance(v, bool), "true or false"),
    "milestones": (_is_milestones, "an object of env steps to finite returns"),
    "agent_state_sha256": (lambda v: isinstance(v, str), "text"),
    **{
        key: (_is_count, "a whole number >= 0")
        for key in ("seed", "budget_env_steps", "env_steps", "agent_steps", "updates", "evals")
    },
    **{
        key: (_is_finite_or_none, "a finite number or null")
        for key in (
            "last_eval_mean_return",
            "wall_s_this_session",
            "train_agent_steps_per_s_this_session",
            "eval_wall_s_this_session",
            "updated_unix_s",
        )
    },
}


def check_summary(summary: dict[str, Any], where: str | Path) -> RunSummary:
    """``summary`` as read from ``summary.json`` (an object), checked field by field.

    ``status`` must be there; every other field of :class:`RunSummary` is checked where present
    (records of older versions lack some), and fields it does not know are left alone.

    Raises:
        RunRecordError: the first field that is not what it must be, named with its value.

    >>> check_summary({"status": "finished", "milestones": {"100000": 512.5}}, "s")["status"]
    'finished'
    >>> try:
    ...     check_summary({"status": "finished", "milestones": [512.5]}, "s")
    ... except RunRecordError as error:
    ...     print(str(error)[:85])
    s is damaged: its milestones is [512.5], not an object of env steps to finite returns
    """
    if "status" not in summary:
        raise RunRecordError(f"{where} is damaged: it has no status; {DAMAGED_FILE_ADVICE}")
    for key, (valid, wanted) in _SUMMARY_FIELDS.items():
        if key in summary and not valid(summary[key]):
            raise RunRecordError(
                f"{where} is damaged: its {key} is {summary[key]!r}, not {wanted}; {DAMAGED_FILE_ADVICE}"
            )
    return summary  # type: ignore[return-value]  # checked above


def milestones_from_evals(evals: list[EvalEntry], where: str | Path) -> dict[str, float]:
    """``{"100000": score}``: each milestone's score, the mean of its per-episode returns.

    Derived numbers are never trusted over their source: every evaluation's ``mean_return`` must be
    the mean of its ``returns``.

    Raises:
        RunRecordError: an evaluation's mean is not the mean of its returns (names both).

    >>> milestones_from_evals([{"env_steps": 100000, "returns": [1.0, 2.0], "mean_return": 1.5,
    ...                         "milestone": True}], "evals.json")
    {'100000': 1.5}
    """
    out: dict[str, float] = {}
    for entry in evals:
        returns = entry.get("returns")
        if not isinstance(returns, list) or not returns:
            raise RunRecordError(
                f"{where}: the evaluation at {entry.get('env_steps')} env steps has no returns"
            )
        mean = float(np.mean(returns))
        if entry.get("mean_return") != mean:
            raise RunRecordError(
                f"{where}: the evaluation at {entry.get('env_steps')} env steps says mean return "
                f"{entry.get('mean_return')} but its {len(returns)} episode returns average {mean}; "
                "the record was edited or damaged"
            )
        if entry.get("milestone"):
            out[str(entry["env_steps"])] = mean
    return out


class RunRecord:
    """Reads and writes the files of one run directory."""

    def __init__(self, run_dir: str | Path, sink: Any = None) -> None:
        self.dir = Path(run_dir)
        self.sink = sink
        """Where each written file is also pushed: a :class:`~pisac_bench.harness.run.remote_run.RemoteSink`
        for a run whose record lives in a store (None: the directory is the record)."""

    def _written(self, path: Path) -> None:
        if self.sink is not None:
            self.sink.pushed(path)

    # Paths.
    @property
    def config_path(self) -> Path:
        """``config.json``."""
        return self.dir / "config.json"

    @property
    def evals_path(self) -> Path:
        """``evals.json``."""
        return self.dir / "evals.json"

    @property
    def metrics_path(self) -> Path:
        """``metrics.jsonl``."""
        return self.dir / "metrics.jsonl"

    @property
    def summary_path(self) -> Path:
        """``summary.json``."""
        return self.dir / "summary.json"

    @property
    def checkpoint_dir(self) -> Path:
        """``checkpoint/``."""
        return self.dir / "checkpoint"

    def exists(self) -> bool:
        """Whether the directory holds a run (has a config)."""
        return self.config_path.exists()

    # Reading.
    def config(self) -> ConfigRecord:
        """The saved config."""
        return read_json(self.config_path, dict)

    def evals(self) -> list[EvalEntry]:
        """The evaluations so far (empty if none), checked by :func:`check_eval_entries`."""
        if not self.evals_path.exists():
            return []
        return check_eval_entries(read_json(self.evals_path, list), self.evals_path)

    def summary(self) -> RunSummary:
        """The summary (``{"status": "running"}`` if none yet), checked by :func:`check_summary`."""
        if self.summary_path.exists():
            return check_summary(read_json(self.summary_path, dict), self.summary_path)
        return {"status": "running", "reason": None}

    def checked_milestones(self) -> dict[str, float]:
        """The milestone scores from ``evals.json``, refused where ``summary.json`` disagrees.

        Raises:
            RunRecordError: an evaluation's mean is not its returns' mean, or the summary's
                milestones are not those of the evaluations (both values named).
        """
        from_evals = milestones_from_evals(self.evals(), self.evals_path)
        summary_record = self.summary()
        summary = summary_record.get("milestones", {})
        # A running run's summary (written at checkpoints) may lag its evals.json.
        keys = set(summary) | (set(from_evals) if summary_record.get("status") != "running" else set())
        for key in sorted(keys, key=int):
            if summary.get(key) != from_evals.get(key):
                raise RunRecordError(
                    f"{self.summary_path} gives {summary.get(key)} at {key} env steps, but "
                    f"{self.evals_path}'s episode returns give {from_evals.get(key)}; one was edited "
                    "or damaged: restore the record from a copy, or re-run it"
                )
        return from_evals

    def status(self) -> str:
        """``running``, ``finished`` or ``failed``."""
        return str(self.summary().get("status", "running"))

    def metrics(self) -> list[dict[str, Any]]:
        """The training metrics lines.

        Raises:
            RunRecordError: a line is not a JSON object (torn or corrupt): names the file and line.
        """
        lines, damaged = self._metric_lines()
        if damaged is not None:
            raise RunRecordError(
                f"{self.metrics_path}, line {damaged[0]}, is damaged ({damaged[1]}); restore the "
                "file from a copy, or remove that line and the ones after it"
            )
        return lines

    def _metric_lines(self) -> tuple[list[dict[str, Any]], tuple[int, str] | None]:
        """The lines before the first damaged one, and (its 1-based number, why) or None."""
        if not self.metrics_path.exists():
            return [], None
        lines: list[dict[str, Any]] = []
        raw = self.metrics_path.read_text(encoding="utf-8", errors="replace").splitlines()
        for number, line in enumerate(raw, start=1):
            if not line.strip():
                continue
            try:
                value = json.loads(line)
            except json.JSONDecodeError as error:
                return lines, (number, f"not JSON: {error.msg} at column {error.colno}")
            if not isinstance(value, dict) or not isinstance(value.get("updates"), int):
                return lines, (number, "not a metrics object with its update count")
            lines.append(value)
        return lines, None

    def metrics_through(
        self, updates: int, pretrain_updates: int, window_updates: int = 0
    ) -> list[dict[str, Any]]:
        """The metrics lines before the window of a checkpoint with these counters.

        ``window_updates``: how many updates (and pre-training steps) the checkpoint's metrics window
        holds; its lines end that many before its counters. What came after them is rewound: the
        lines of later windows, and a finished run's last window, which it wrote early at its end
        (a run extended past its budget takes the window back from the checkpoint, so that its
        lines are those of a run made with the longer budget at once). A damaged line past them (a
        torn tail: the line before it already reached the window) is rewound with the rest. A
        damaged line that may lie before them is refused, with the two ways on.

        Raises:
            RunRecordError: a damaged line that may lie before the checkpoint's window.
        """
        through = updates + pretrain_updates - window_updates
        lines, damaged = self._metric_lines()
        kept = [m for m in lines if m["updates"] + m.get("pretrain_updates", 0) <= through]
        if damaged is None:
            return kept
        reached = bool(kept) and kept[-1]["updates"] + kept[-1].get("pretrain_updates", 0) == through
        if reached or len(kept) < len(lines) or through == 0:
            print(
                f"warning: {self.metrics_path}, line {damaged[0]}, is damaged ({damaged[1]}); it "
                f"lies past the lines the checkpoint ({updates} updates) keeps, and is rewound "
                "with what follows (the resume computes them again)",
                file=sys.stderr,
            )
            return kept
        raise RunRecordError(
            f"{self.metrics_path}, line {damaged[0]}, is damaged ({damaged[1]}) and may hold "
            f"metrics from before the checkpoint ({updates} updates, {pretrain_updates} "
            f"pre-training updates), which cannot be recomputed. Either restore the file from a "
            f"copy and run the same command again, or keep only the {len(lines)} lines before it "
            f"(head -n {damaged[0] - 1} {self.metrics_path} > metrics.tmp && mv metrics.tmp "
            f"{self.metrics_path}) and run it again: the run resumes with a gap in its training "
            "metrics (its evaluations are unaffected)"
        )

    # Writing.
    def write_config(self, config: ConfigRecord) -> None:
        """Write ``config.json``."""
        atomic_write_json(self.config_path, config)
        self._written(self.config_path)

    def write_evals(self, evals: list[EvalEntry]) -> None:
        """Rewrite ``evals.json``."""
        atomic_write_json(self.evals_path, evals)
        self._written(self.evals_path)

    def write_metrics(self, lines: list[dict[str, Any]]) -> None:
        """Rewrite ``metrics.jsonl`` with ``lines``."""
        text = "".join(json.dumps(_finite_or_none(line)) + "\n" for line in lines)
        atomic_write_text(self.metrics_path, text)
        self._written(self.metrics_path)

    def write_summary(self, summary: RunSummary) -> None:
        """Rewrite ``summary.json`` (``status`` must be one of :data:`STATUSES`)."""
        if summary.get("status") not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {summary.get('status')!r}")
        atomic_write_json(self.summary_path, {**summary, "updated_unix_s": time.time()})
        self._written(self.summary_path)

    def set_aside(self) -> Path | None:
        """Move the record's files into ``superseded-<UTC time>/``; returns it (None: no files).

        For a run that starts over (it has evaluations but no checkpoint to continue from), so
        that what the earlier try measured is kept, not overwritten.
        """
        present = [name for name in _RECORD_FILES if (self.dir / name).exists()]
        if not present:
            return None
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        target = self.dir / f"{SUPERSEDED_PREFIX}{stamp}"
        n = 1
        while target.exists():
            n += 1
            target = self.dir / f"{SUPERSEDED_PREFIX}{stamp}-{n}"
        with writing(target, "setting the earlier try aside in"):
            target.mkdir()
            for name in present:
                os.replace(self.dir / name, target / name)
        return target

    def mark_failed(self, reason: str) -> None:
        """Set the status to failed with ``reason``, keeping the rest of the summary."""
        summary = self.summary()
        summary["status"], summary["reason"] = "failed", reason
        self.write_summary(summary)

    def write_traceback(self, text: str) -> Path:
        """Write ``traceback.txt`` (the full traceback of a failure); returns its path."""
        path = self.dir / "traceback.txt"
        atomic_write_text(path, text)
        self._written(path)
        return path


class MetricWriter:
    """Training metrics: averaged over windows of updates, checked for NaN, kept as metrics.jsonl lines.

    ``add`` takes an update's metrics as the agent gave them (floats or 0-dim tensors, read lazily);
    a window of ``every_updates`` of them is read at once, one host synchronisation, and appended
    as a line of their means with the run's counters. A checkpoint carries the window in progress
    (:meth:`window`; a new writer takes it back as ``window``), so that the lines do not depend on
    where a run's invocations stopped; ``flush`` writes it early, at the run's end. With
    ``tensorboard_dir`` every line also goes to TensorBoard.
    """

    def __init__(
        self,
        agent: str,
        every_updates: int,
        lines: list[dict[str, Any]] | None = None,
        tensorboard_dir: Path | None = None,
        window: list[dict[str, float]] | None = None,
    ) -> None:
        self.agent, self.every_updates = agent, every_updates
        self.lines: list[dict[str, Any]] = list(lines or [])
        self._pending: list[Any] = list(window or [])
        self._tensorboard: Any = None
        if tensorboard_dir is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as error:
                raise ValueError(
                    "tensorboard=True needs the tensorboard package: pip install tensorboard"
                ) from error
            self._tensorboard = SummaryWriter(str(tensorboard_dir))

    def add(self, metrics: Any, counters: Callable[[], dict[str, int]]) -> None:
        """One update's metrics; a full window is flushed with ``counters()`` (updates, env steps, ...).

        ``counters`` is called only when a window is full, not at every update.
        """
        self._pending.append(metrics)
        if len(self._pending) >= self.every_updates:
            self.flush(counters())

    def window(self, counters: dict[str, int]) -> list[dict[str, float]]:
        """The window in progress, each update's metrics as floats: what a checkpoint carries.

        Raises:
            AgentError: a value is NaN or infinite (so that no checkpoint holds one).
        """
        from pisac_bench.agents.checks import metrics_to_floats

        self._pending = [metrics_to_floats(m) for m in self._pending]
        for row in self._pending:
            self._check_finite(row, counters)
        return list(self._pending)

    def flush(self, counters: dict[str, int]) -> None:
        """Append the pending window's means as a line (nothing if none is pending).

        Raises:
            AgentError: a mean is NaN or infinite (the line names the update count).
        """
        from pisac_bench.agents.checks import metrics_to_floats

        if not self._pending:
            return
        keys = sorted({k for m in self._pending for k in m})
        rows = [metrics_to_floats(m) for m in self._pending]
        means = {k: float(np.mean([r[k] for r in rows if k in r])) for k in keys}
        self._check_finite(means, counters)
        self.lines.append({**counters, **means})
        self._pending = []
        for key, value in means.items():
            self.scalar(key, value, counters["env_steps"])

    def _check_finite(self, values: dict[str, float], counters: dict[str, int]) -> None:
        bad = {k: v for k, v in values.items() if not math.isfinite(v)}
        if bad:
            raise AgentError(
                f"{self.agent} gave non-finite training metrics {bad} by update {counters['updates']}"
            )

    def scalar(self, key: str, value: float, env_steps: int) -> None:
        """One value at ``env_steps`` to TensorBoard (when on)."""
        if self._tensorboard is not None:
            self._tensorboard.add_scalar(key, value, env_steps)

    def close(self) -> None:
        """Close TensorBoard's writer."""
        if self._tensorboard is not None:
            self._tensorboard.close()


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
