"""What a run directory asks of ``train``: nothing, resume, extend, start over, or a fresh run.

One rule, used by ``train`` and by sweeps (which report a finished run as skipped):

- ``finished``: the record finished with at least this budget; nothing is done.
- ``start_over``: it has evaluations but no checkpoint to continue from (a fresh machine, a
  deleted folder); its record is set aside in ``superseded-*/`` and the run starts from scratch.
- ``extend``: it finished with a smaller budget; it continues from its final checkpoint.
- ``resume``: it stopped (killed, or at its wall-time limit) with a checkpoint; it continues.
- ``fresh``: nothing to continue from; the run starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from pisac_bench.harness.records.run_record import DAMAGED_FILE_ADVICE, RunRecord, RunRecordError
from pisac_bench.harness.run.checkpoint import has_checkpoint
from pisac_bench.harness.run.config import RunConfig

__all__ = [
    "ResumeAction",
    "check_same_device_type",
    "ResumePlan",
    "RunDirState",
    "decide_resume",
    "plan_resume",
    "read_run_dir",
]

ResumeAction = Literal["finished", "start_over", "extend", "resume", "fresh"]


@dataclass(frozen=True)
class RunDirState:
    """What a run directory holds, as far as the resume rule needs it.

    ``status`` is None when the directory holds no run (no config.json).
    """

    status: str | None = None
    done_budget_env_steps: int = 0
    has_evals: bool = False
    has_checkpoint: bool = False


def decide_resume(state: RunDirState, budget_env_steps: int) -> ResumeAction:
    """The action for a run of ``budget_env_steps`` in a directory in ``state``.

    >>> decide_resume(RunDirState(), 100_000)
    'fresh'
    >>> done = RunDirState("finished", 100_000, has_evals=True, has_checkpoint=True)
    >>> decide_resume(done, 100_000), decide_resume(done, 50_000), decide_resume(done, 500_000)
    ('finished', 'finished', 'extend')
    >>> decide_resume(RunDirState("running", 100_000, has_evals=True), 100_000)
    'start_over'
    >>> decide_resume(RunDirState("running", 100_000, True, True), 100_000)
    'resume'
    """
    if state.status == "finished" and budget_env_steps <= state.done_budget_env_steps:
        return "finished"
    if state.has_evals and not state.has_checkpoint:
        return "start_over"
    if state.has_checkpoint:
        return "extend" if state.status == "finished" else "resume"
    return "fresh"


def _identity_differences(saved: dict[str, Any], wanted: dict[str, Any]) -> list[str]:
    keys = sorted(set(saved) | set(wanted))
    return [
        f"{k}: directory has {saved.get(k)!r}, asked {wanted.get(k)!r}"
        for k in keys
        if saved.get(k) != wanted.get(k)
    ]


def read_run_dir(record: RunRecord, config: RunConfig) -> RunDirState:
    """The state of ``record``'s directory for ``config``; reads files, writes none.

    Raises:
        RunRecordError: the directory holds another run (a different identity), or a damaged record.
    """
    if not record.exists():
        return RunDirState(has_checkpoint=has_checkpoint(record.checkpoint_dir))
    saved = record.config()
    for key in ("identity", "config"):
        if not isinstance(saved.get(key), dict):
            raise RunRecordError(
                f"{record.config_path} is damaged: its {key!r} is {type(saved.get(key)).__name__}, "
                f"not an object; {DAMAGED_FILE_ADVICE}"
            )
    differences = _identity_differences(saved["identity"], config.identity())
    if differences:
        raise RunRecordError(
            f"run directory {record.dir} holds another run ({'; '.join(differences)}); "
            "choose another --run-dir, or delete that directory to replace it"
        )
    return RunDirState(
        status=record.status(),
        done_budget_env_steps=int(saved["config"].get("budget_env_steps", 0)),
        has_evals=bool(record.evals()),
        has_checkpoint=has_checkpoint(record.checkpoint_dir),
    )


def check_same_device_type(record: RunRecord, device: str) -> None:
    """Refuse to continue a run on another kind of device than it trained on.

    Random generators are device-specific (a CPU generator's state is 5056 bytes, a CUDA one's 16),
    so a checkpoint's generator cannot continue on another device type, nor would its numbers.

    Raises:
        RunRecordError: the record trained on another device type than ``device``.
    """
    recorded = str(record.config().get("device") or "cpu") if record.exists() else None
    if recorded is None or recorded.split(":")[0] == device.split(":")[0]:
        return
    raise RunRecordError(
        f"run {record.dir} trained on {recorded}; it continues only there (its checkpoint's random "
        f"generators are {recorded.split(':')[0]}'s): run it with --device {recorded}, or give "
        f"--run-dir a new directory to train this seed on {device} from scratch"
    )


@dataclass(frozen=True)
class ResumePlan:
    """The action for a run directory and, for ``start_over``, the warning to print."""

    action: ResumeAction
    state: RunDirState
    warning: str | None = None


def plan_resume(record: RunRecord, config: RunConfig) -> ResumePlan:
    """:func:`decide_resume` on ``record``'s directory, with the warning of a start-over."""
    state = read_run_dir(record, config)
    action = decide_resume(state, config.budget_env_steps)
    warning = None
    if action == "start_over" and state.status == "finished":
        warning = (
            f"run {record.dir} finished at {state.done_budget_env_steps} env steps without a final "
            f"checkpoint to extend it from; it starts over for {config.budget_env_steps} env steps "
            "(a seeded CPU run with the same torch threads repeats the earlier evaluations)"
        )
    elif action == "start_over":
        warning = f"run {record.dir} has evaluations but no checkpoint to continue from; it starts over"
    return ResumePlan(action, state, warning)
