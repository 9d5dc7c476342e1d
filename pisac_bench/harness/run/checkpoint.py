"""Checkpoints: everything a killed run needs to continue as if it had not stopped.

A checkpoint is a directory ``checkpoint/`` in the run record with
    state.pt       agent state dict, loop counters, random generator states, replay bookkeeping,
                   the metrics window in progress (tensors and plain values only: loaded with
                   ``torch.load(weights_only=True)``)
    frames.npy     the replay buffer's frame store
    manifest.json  size and sha256 of both files, written last

It is written into ``checkpoint.tmp/`` and swapped in by renames, so a kill at any moment leaves
either the previous or the new checkpoint whole. Checkpoints are taken at episode ends, where the
training env's state is its task's random state alone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pisac_bench.agents.checks import AgentError, checked_state_dict, class_path
from pisac_bench.harness.records.run_record import atomic_write_json
from pisac_bench.harness.records.storage import file_sha256, writing

__all__ = [
    "CheckpointError",
    "LoopState",
    "METRIC_COUNTERS",
    "checkpoint_bytes_estimate",
    "has_checkpoint",
    "load_checkpoint",
    "restore_run",
    "save_checkpoint",
    "save_run",
    "state_sha256",
]


#: The counters that go with each metrics line, in their order there.
METRIC_COUNTERS = ("updates", "pretrain_updates", "agent_steps", "env_steps")


class CheckpointError(ValueError):
    """A checkpoint is missing a file, truncated, corrupt, or of another run."""


@dataclass
class LoopState:
    """Counters of the train loop (all restored from a checkpoint)."""

    agent_steps: int = 0
    env_steps: int = 0
    updates: int = 0
    pretrain_updates: int = 0
    episodes: int = 0
    evals_done: int = 0
    next_checkpoint_env_steps: int = 0

    def counters(self) -> dict[str, int]:
        """The counters that go with each metrics line (:data:`METRIC_COUNTERS`)."""
        return {name: getattr(self, name) for name in METRIC_COUNTERS}


def _to_tensors(value: Any) -> Any:
    """Convert numpy arrays to tensors, recursively, so that ``weights_only`` loading accepts them."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, dict):
        return {k: _to_tensors(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_to_tensors(v) for v in value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def state_sha256(state: Any) -> str:
    """A digest of a (nested) state dict: tensors and arrays by dtype, shape and bytes; keys sorted.

    Equal for bit-identical weights and optimizer states, so two runs can be compared by it.

    Example:
        >>> a = {"w": torch.zeros(2), "step": 3}
        >>> state_sha256(a) == state_sha256({"step": 3, "w": torch.zeros(2)})
        True
        >>> state_sha256(a) == state_sha256({"w": torch.ones(2), "step": 3})
        False
    """
    digest = hashlib.sha256()

    def visit(value: Any) -> None:
        if isinstance(value, torch.Tensor):
            value = value.detach().cpu()
            if value.dtype == torch.bfloat16:
                value = value.view(torch.int16)
            value = value.contiguous().numpy()
        if isinstance(value, np.ndarray):
            digest.update(f"array {value.dtype} {value.shape};".encode())
            digest.update(np.ascontiguousarray(value).tobytes())
        elif isinstance(value, dict):
            digest.update(b"{")
            for key in sorted(value, key=str):
                digest.update(f"{key!r}:".encode())
                visit(value[key])
            digest.update(b"}")
        elif isinstance(value, (list, tuple)):
            digest.update(b"[")
            for item in value:
                visit(item)
            digest.update(b"]")
        else:
            digest.update(f"{value!r};".encode())

    visit(state)
    return digest.hexdigest()


def _tensor_bytes(value: Any) -> int:
    if isinstance(value, (torch.Tensor, np.ndarray)):
        return int(value.nbytes)
    if isinstance(value, dict):
        return sum(_tensor_bytes(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return sum(_tensor_bytes(v) for v in value)
    return 0


def checkpoint_bytes_estimate(agent: Any, buffer: Any, slots: int) -> int:
    """About how many bytes a checkpoint of ``agent`` and ``buffer`` takes with ``slots`` frames.

    The agent's state (weights, optimizer moments), the replay buffer's per-step arrays, and
    ``min(slots, capacity)`` stored frames; the files' headers are left out (a few kB).
    """
    frame_bytes = int(np.prod(buffer.frame_shape)) * np.dtype(buffer.frame_dtype).itemsize
    frames = min(int(slots), int(buffer.capacity)) * frame_bytes
    return _tensor_bytes(checked_state_dict(agent)) + _tensor_bytes(buffer.state_arrays()) + frames


def save_checkpoint(directory: Path, state: dict[str, Any], frames: np.ndarray) -> None:
    """Write a checkpoint to ``directory`` atomically (see the module docstring).

    Raises:
        StorageError: the storage refused a write (full, read-only, ...): the partial
            ``checkpoint.tmp/`` is removed and the previous checkpoint is left as it was.
    """
    tmp = directory.with_name(directory.name + ".tmp")
    try:
        with writing(tmp, "writing the checkpoint"):
            _write_checkpoint_files(tmp, state, frames)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # give back the space of a partial checkpoint
        raise
    with writing(directory, "swapping in the checkpoint"):
        _swap_in(tmp, directory)


def _write_checkpoint_files(tmp: Path, state: dict[str, Any], frames: np.ndarray) -> None:
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save(_to_tensors(state), tmp / "state.pt")
    if isinstance(frames, np.memmap):
        frames.flush()
    np.save(tmp / "frames.npy", np.asarray(frames))
    manifest = {
        name: {"bytes": (tmp / name).stat().st_size, "sha256": file_sha256(tmp / name)}
        for name in ("state.pt", "frames.npy")
    }
    atomic_write_json(tmp / "manifest.json", manifest)


def _swap_in(tmp: Path, directory: Path) -> None:
    """Replace ``directory`` by ``tmp`` with two renames (``.old`` is loaded if killed between)."""
    old = directory.with_name(directory.name + ".old")
    if directory.exists():
        shutil.rmtree(old, ignore_errors=True)
        directory.rename(old)
    tmp.rename(directory)
    shutil.rmtree(old, ignore_errors=True)


def _checkpoint_to_load(directory: Path) -> Path | None:
    if (directory / "manifest.json").exists():
        return directory
    old = directory.with_name(directory.name + ".old")  # killed between the two renames
    if (old / "manifest.json").exists():
        return old
    return None


def has_checkpoint(directory: Path) -> bool:
    """Whether a complete checkpoint (or the previous one, after a kill mid-swap) is there."""
    return _checkpoint_to_load(directory) is not None


def load_checkpoint(directory: Path) -> tuple[dict[str, Any], np.ndarray]:
    """The state dict and frames of the checkpoint, verified against its manifest.

    Raises:
        CheckpointError: a file is missing, of the wrong size or hash, or unreadable.
    """
    source = _checkpoint_to_load(directory)
    if source is None:
        raise CheckpointError(f"no complete checkpoint in {directory} (manifest.json missing)")
    hint = (
        f"delete {source} to restart the run from scratch, or the whole run directory "
        f"{directory.parent} to discard it"
    )
    try:
        manifest = json.loads((source / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:  # ValueError: json's decode error, or not UTF-8 text
        raise CheckpointError(
            f"checkpoint manifest {source / 'manifest.json'} is unreadable ({error}); {hint}"
        ) from error
    for name in ("state.pt", "frames.npy"):
        path = source / name
        if not path.exists():
            raise CheckpointError(f"checkpoint file {path} is missing; {hint}")
        expected = manifest.get(name) if isinstance(manifest, dict) else None
        if not isinstance(expected, dict):
            raise CheckpointError(
                f"checkpoint manifest {source / 'manifest.json'} has no entry for {name}; {hint}"
            )
        size = path.stat().st_size
        if size != expected.get("bytes"):
            raise CheckpointError(
                f"checkpoint file {path} is truncated or altered ({size} bytes, manifest says "
                f"{expected.get('bytes')}); {hint}"
            )
        if file_sha256(path) != expected.get("sha256"):
            raise CheckpointError(
                f"checkpoint file {path} is corrupt (sha256 differs from the manifest); {hint}"
            )
    try:
        state = torch.load(source / "state.pt", map_location="cpu", weights_only=True)
        frames = np.load(source / "frames.npy", allow_pickle=False)
    except Exception as error:
        raise CheckpointError(
            f"checkpoint in {source} cannot be read ({type(error).__name__}: {error}); {hint}"
        ) from error
    return state, frames


def _unpickler_reason(message: str) -> str:
    r"""The line of a ``torch.load``/``torch.save`` error that names the object, else its first line.

    >>> _unpickler_reason("Weights only load failed. ...\n\tWeightsUnpickler error: Unsupported "
    ...                   "global: GLOBAL numpy.random.X was not an allowed global by default. Please")
    'Unsupported global: GLOBAL numpy.random.X was not an allowed global by default'
    >>> _unpickler_reason("Can't pickle local object 'f.<locals>.<lambda>'")
    "Can't pickle local object 'f.<locals>.<lambda>'"
    """
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    for line in lines:
        if line.startswith("WeightsUnpickler error:"):
            return line.removeprefix("WeightsUnpickler error:").strip().split(". ")[0]
    return lines[0] if lines else ""


def check_state_loads(agent: Any, state: dict[str, Any]) -> None:
    """Check that ``agent``'s ``state`` comes back from a checkpoint, in memory.

    Written by ``torch.save`` and read by ``torch.load(weights_only=True)``, as :func:`save_run`
    and :func:`restore_run` do; the agent's part alone (the rest is the harness's own).

    Raises:
        AgentError: it cannot be written, or not read back: which, and what to keep in a state.
    """
    memory = io.BytesIO()
    step = "written"
    try:
        torch.save(_to_tensors(state), memory)
        step = "read back"
        memory.seek(0)
        torch.load(memory, map_location="cpu", weights_only=True)
    except Exception as error:
        said = _unpickler_reason(str(error))
        raise AgentError(
            f"{class_path(agent)}.state_dict returned state that a checkpoint cannot hold: it cannot "
            f"be {step} ({type(error).__name__}: {said}); keep tensors, arrays, numbers, text, "
            "lists and dicts in it (an optimizer's or a generator's own state, not the object), "
            "no functions, open files or locks"
        ) from error


def save_run(
    directory: Path,
    loop: LoopState,
    agent: Any,
    buffer: Any,
    env: Any,
    action_rng: np.random.Generator,
    metrics_window: list[dict[str, float]] | None = None,
) -> None:
    """Checkpoint a run at an episode end: counters, agent, replay, random streams, metrics window.

    ``env`` is the training env (a :class:`~pisac_bench.wrappers.ProtocolEnv` or a fake with its
    ``task_random_state``); ``action_rng`` draws the collection's random actions;
    ``metrics_window`` holds each update's metrics (floats) since the last metrics line.
    """
    agent_state = checked_state_dict(agent)
    state = {
        "loop": dataclasses.asdict(loop),
        "agent": agent_state,
        "replay": buffer.state_arrays(),
        "task_random": env.task_random_state(),
        "action_rng": action_rng.bit_generator.state,
        "metrics_window": [dict(row) for row in metrics_window or []],
    }
    check_state_loads(agent, agent_state)
    save_checkpoint(directory, state, buffer.stored_frames)


def restore_run(
    directory: Path, agent: Any, buffer: Any, env: Any, action_rng: np.random.Generator
) -> tuple[LoopState, list[dict[str, float]]]:
    """Load the checkpoint in ``directory`` into the run's objects.

    Returns:
        Its counters, and the metrics window it carries (empty for a checkpoint written before
        checkpoints carried one: such a run wrote its window as a line when it checkpointed).

    Raises:
        CheckpointError: the checkpoint is damaged, or the agent cannot load its state.
    """
    state, frames = load_checkpoint(directory)
    try:
        loop = LoopState(**state["loop"])
        agent.load_state_dict(state["agent"])
    except Exception as error:
        raise CheckpointError(
            f"the agent cannot load the checkpoint's state in {directory} "
            f"({type(error).__name__}: {error}); delete {directory} to restart the run from scratch"
        ) from error
    try:
        window = [{str(k): float(v) for k, v in row.items()} for row in state.get("metrics_window", [])]
    except (AttributeError, TypeError, ValueError) as error:
        raise CheckpointError(
            f"the checkpoint in {directory} holds a metrics window that is not a list of "
            f"name-to-number rows ({type(error).__name__}: {error}); delete {directory} to restart "
            "the run from scratch"
        ) from error
    replay = {k: (v.numpy() if hasattr(v, "numpy") else v) for k, v in state["replay"].items()}
    buffer.load_state(replay, frames)
    env.set_task_random_state(state["task_random"])
    action_rng.bit_generator.state = state["action_rng"]
    return loop, window
