"""The types of a run record's files, shared by its writer and every reader.

The harness writes them; reports, leaderboards, verify and the resume rule read them. They are ``TypedDict``s: the files are plain JSON, read and written as dicts, and the types say (and
mypy checks) which keys each one has. Records of older versions may lack keys added later
(``total=False`` parts), which readers get with ``.get``.
"""

from __future__ import annotations

from typing import Any, TypedDict

__all__ = ["ConfigRecord", "EvalEntry", "MetricLine", "RunSummary"]


class _EvalEntryRequired(TypedDict):
    env_steps: int
    agent_steps: int
    updates: int
    returns: list[float]
    """The return of each evaluation episode, in seed order."""
    mean_return: float
    milestone: bool
    """Whether ``env_steps`` is a milestone (100k, 500k) of the run's budget."""


class EvalEntry(_EvalEntryRequired, total=False):
    """One evaluation point of ``evals.json``."""

    video: str
    """The MP4 of the first episode, relative to the run directory, where one was asked for."""
    video_return: float


class _SummaryRequired(TypedDict):
    status: str
    """``running``, ``finished`` or ``failed``."""
    reason: str | None


class RunSummary(_SummaryRequired, total=False):
    """``summary.json``: the run's state now."""

    agent: str
    task: str
    seed: int
    budget_env_steps: int
    env_steps: int
    agent_steps: int
    updates: int
    evals: int
    last_eval_mean_return: float | None
    milestones: dict[str, float]
    """Milestone env steps (as strings) -> mean return there."""
    off_protocol: bool
    wall_s_this_session: float
    train_agent_steps_per_s_this_session: float | None
    eval_wall_s_this_session: float
    agent_state_sha256: str
    """The digest of the final agent state (finished runs)."""
    updated_unix_s: float


class ConfigRecord(TypedDict, total=False):
    """``config.json``: what the run is and where it ran."""

    identity: dict[str, Any]
    """The fields that must match for a directory to be this run's."""
    config: dict[str, Any]
    """The ``RunConfig`` as given."""
    resolved: dict[str, Any]
    """The protocol's values filled in (action repeat, collection, updates, schedule, batch)."""
    agent_class: str
    protocol: dict[str, str]
    off_protocol_reasons: list[str]
    versions: dict[str, str]
    device: str
    compute: dict[str, Any]
    render: dict[str, Any]
    dtype: str
    torch_threads: int
    numerics: dict[str, Any]
    """The numerics mode, the CPU and its flags, the kernels and libraries in use and the
    settings that move them (:func:`pisac_bench.numerics.numerics_record`)."""
    machine: dict[str, str]
    init_representation: dict[str, Any]
    """The source of a frozen representation (task transfer), when the run started from one."""
    origin: dict[str, Any]
    """Where the run was trained when not by ``train``: ``kind`` (``own_loop``), ``code``, the
    user's stated ``settings`` (:mod:`pisac_bench.own_loop`)."""


#: One line of ``metrics.jsonl``: the counters, then the mean of each metric over its window.
MetricLine = dict[str, float]
