"""The run record: one directory per run, every file written atomically (temp file + rename).

Files:
    config.json    the resolved run config, protocol version and hash, package versions, device
    evals.json     per evaluation point: env_steps, agent_steps, the 10 episode returns, their mean
    metrics.jsonl  training metrics (means over windows of updates), one JSON object per line
    summary.json   status (running / finished / failed), reason, progress, milestone scores
    traceback.txt  the full traceback of a run that failed (the summary has its last line)
    checkpoint/    the latest checkpoint (see :mod:`pisac_bench.harness.checkpoint`)
    superseded-<UTC time>/  the files of an earlier try that had to start over (its checkpoint was
                   gone); kept, never read as a run

Status values: ``running`` (also a run that was killed: resume it), ``finished``, ``failed``.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench.errors import AgentError
from pisac_bench.harness.record_types import ConfigRecord, EvalEntry, RunSummary

__all__ = [
    "MetricWriter",
    "RunRecord",
    "RunRecordError",
    "atomic_write_json",
    "atomic_write_text",
    "read_json",
]

STATUSES = ("running", "finished", "failed")
SUPERSEDED_PREFIX = "superseded-"
_RECORD_FILES = ("config.json", "evals.json", "metrics.jsonl", "summary.json")


class RunRecordError(ValueError):
    """A run directory is unusable for what was asked (another run's, unreadable, ...)."""


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old or the new file, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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


def read_json(path: Path) -> Any:
    """Read a JSON file, with a :class:`RunRecordError` that names the file if it is broken."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (OSError, json.JSONDecodeError) as error:
        raise RunRecordError(
            f"{path} is not readable JSON ({error}); the run record is damaged"
        ) from error


class RunRecord:
    """Reads and writes the files of one run directory."""

    def __init__(self, run_dir: str | Path) -> None:
        self.dir = Path(run_dir)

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
        return read_json(self.config_path)

    def evals(self) -> list[EvalEntry]:
        """The evaluations so far (empty if none)."""
        return read_json(self.evals_path) if self.evals_path.exists() else []

    def summary(self) -> RunSummary:
        """The summary (``{"status": "running"}`` if none yet)."""
        if self.summary_path.exists():
            return read_json(self.summary_path)
        return {"status": "running", "reason": None}

    def status(self) -> str:
        """``running``, ``finished`` or ``failed``."""
        return str(self.summary().get("status", "running"))

    def metrics(self) -> list[dict[str, Any]]:
        """The training metrics lines."""
        if not self.metrics_path.exists():
            return []
        lines = self.metrics_path.read_text(encoding="utf-8").splitlines()
        return [json.loads(line) for line in lines if line.strip()]

    # Writing.
    def write_config(self, config: ConfigRecord) -> None:
        """Write ``config.json``."""
        atomic_write_json(self.config_path, config)

    def write_evals(self, evals: list[EvalEntry]) -> None:
        """Rewrite ``evals.json``."""
        atomic_write_json(self.evals_path, evals)

    def write_metrics(self, lines: list[dict[str, Any]]) -> None:
        """Rewrite ``metrics.jsonl`` with ``lines``."""
        text = "".join(json.dumps(_finite_or_none(line)) + "\n" for line in lines)
        atomic_write_text(self.metrics_path, text)

    def write_summary(self, summary: RunSummary) -> None:
        """Rewrite ``summary.json`` (``status`` must be one of :data:`STATUSES`)."""
        if summary.get("status") not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {summary.get('status')!r}")
        atomic_write_json(self.summary_path, {**summary, "updated_unix_s": time.time()})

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
        return path


class MetricWriter:
    """Training metrics: averaged over windows of updates, checked for NaN, kept as metrics.jsonl lines.

    ``add`` takes an update's metrics as the agent gave them (floats or 0-dim tensors, read lazily);
    ``flush`` reads the window at once, one host synchronisation, and appends its means as a line
    with the run's counters. With ``tensorboard_dir`` every line also goes to TensorBoard.
    """

    def __init__(
        self,
        agent: str,
        every_updates: int,
        lines: list[dict[str, Any]] | None = None,
        tensorboard_dir: Path | None = None,
    ) -> None:
        self.agent, self.every_updates = agent, every_updates
        self.lines: list[dict[str, Any]] = list(lines or [])
        self._pending: list[Any] = []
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
        bad = {k: v for k, v in means.items() if not math.isfinite(v)}
        if bad:
            raise AgentError(
                f"{self.agent} gave non-finite training metrics {bad} by update {counters['updates']}"
            )
        self.lines.append({**counters, **means})
        self._pending = []
        for key, value in means.items():
            self.scalar(key, value, counters["env_steps"])

    def scalar(self, key: str, value: float, env_steps: int) -> None:
        """One value at ``env_steps`` to TensorBoard (when on)."""
        if self._tensorboard is not None:
            self._tensorboard.add_scalar(key, value, env_steps)

    def close(self) -> None:
        """Close TensorBoard's writer."""
        if self._tensorboard is not None:
            self._tensorboard.close()
