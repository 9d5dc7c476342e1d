"""A ring replay buffer that stores each observation frame once and samples windows of agent steps.

Layout: slot ``i`` holds one frame (pixels: the newest ``(3, 84, 84)`` uint8 frame of a stack; states:
the ``(D,)`` float32 observation), and, once the agent acted from it, the action taken, the reward
(summed over the action repeat) and the discount (0 after a termination, else 1). Each slot also
records the absolute index of its episode's first slot. A stack of ``frame_stack`` frames is rebuilt
by index arithmetic, repeating the episode's first frame before the episode start, exactly as
:class:`~pisac_bench.wrappers.FrameStack` does at reset.

A window of ``W`` agent steps starting at slot ``t`` holds the stacks at ``t .. t+W-1`` and the
``W-1`` transitions between them. Only windows inside one episode whose frames are all still in the
ring are sampled, uniformly (as the released PI-SAC code does).

Capacity counts slots: one per agent step plus one per episode start (a 1000-env-step episode at
action repeat 4 takes 251 slots). Memory at capacity is ``capacity x (frame bytes + ~40)`` bytes; the
frames can live in a memory-mapped file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

__all__ = ["Batch", "ReplayBuffer", "replay_for_spaces", "stacks_from_frames"]


class Batch(NamedTuple):
    """A batch of windows of ``W`` consecutive agent steps inside one episode.

    Attributes:
        obs: ``(B, W, *obs_shape)``; pixels ``(B, W, 3 * frame_stack, H, W)`` uint8 stacks, states
            ``(B, W, D)`` float32. ``obs[:, k]`` is the observation at agent step ``t + k``.
        actions: ``(B, W - 1, A)`` float32; ``actions[:, k]`` was taken at ``obs[:, k]``.
        rewards: ``(B, W - 1)`` float32, the reward of ``actions[:, k]`` (summed over the repeat).
        discounts: ``(B, W - 1)`` float32, 0 where the episode terminated after ``actions[:, k]``,
            else 1 (a time-limit truncation keeps 1: agents bootstrap through it).
    """

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    discounts: torch.Tensor


def stacks_from_frames(frames: torch.Tensor, frame_stack: int) -> torch.Tensor:
    """Channel-axis stacks of every ``frame_stack`` consecutive frames, oldest first.

    Args:
        frames: ``(B, W + frame_stack - 1, C, *rest)``, e.g. ``rest = (H, W)`` for pixels.
        frame_stack: frames per stack ``S``.

    Returns:
        ``(B, W, S * C, *rest)``: entry ``k`` concatenates frames ``k .. k + S - 1`` on axis 2.
    """
    b, n, c, *rest = frames.shape
    windows = n - frame_stack + 1
    if windows < 1:
        raise ValueError(f"{n} frames cannot make a stack of {frame_stack}")
    # unfold -> (B, W, C, *rest, S); move S before C so that channels read frame by frame.
    stacked = frames.unfold(1, frame_stack, 1).movedim(-1, 2)
    return stacked.reshape(b, windows, frame_stack * c, *rest)


class ReplayBuffer:
    """Frame-deduplicated ring buffer with window sampling.

    Args:
        frame_shape: shape of one stored frame, ``(3, 84, 84)`` for pixels, ``(D,)`` for states.
        frame_dtype: ``np.uint8`` for pixels, ``np.float32`` for states.
        action_dim: action size ``A``.
        capacity: slots (about agent steps; see the module docstring). The protocol's is 100,000.
        frame_stack: frames per observation (3 for pixels, 1 for states); stacks are concatenated
            on axis 0 of the frames.
        memmap_path: store the frames in this ``.npy`` file (created) instead of in memory.
        seed: seed of the sampling generator.

    Example:
        >>> buf = ReplayBuffer((3, 84, 84), np.uint8, action_dim=1, capacity=100, frame_stack=3)
        >>> frame = lambda v: np.full((9, 84, 84), v, np.uint8)
        >>> buf.add_reset(frame(0))
        >>> for t in range(1, 6):
        ...     buf.add_step(np.zeros(1), 1.0, False, frame(t))
        >>> batch = buf.sample(4, window_agent_steps=2)
        >>> batch.obs.shape, batch.actions.shape, batch.rewards.shape
        (torch.Size([4, 2, 9, 84, 84]), torch.Size([4, 1, 1]), torch.Size([4, 1]))
    """

    def __init__(
        self,
        frame_shape: tuple[int, ...],
        frame_dtype: type | np.dtype,
        action_dim: int,
        capacity: int = 100_000,
        *,
        frame_stack: int = 1,
        memmap_path: str | Path | None = None,
        seed: int | None = None,
    ) -> None:
        if capacity < 2:
            raise ValueError(f"capacity must be >= 2 slots, got {capacity}")
        if frame_stack < 1:
            raise ValueError(f"frame_stack must be >= 1, got {frame_stack}")
        self.frame_shape = tuple(frame_shape)
        self.frame_dtype = np.dtype(frame_dtype)
        self.action_dim = action_dim
        self.capacity = capacity
        self.frame_stack = frame_stack
        shape = (capacity, *self.frame_shape)
        if memmap_path is None:
            self._frames = np.zeros(shape, dtype=self.frame_dtype)
        else:
            self._frames = np.lib.format.open_memmap(
                Path(memmap_path), mode="w+", dtype=self.frame_dtype, shape=shape
            )
        self._actions = np.zeros((capacity, action_dim), dtype=np.float32)
        self._rewards = np.zeros(capacity, dtype=np.float32)
        self._discounts = np.ones(capacity, dtype=np.float32)
        self._has_action = np.zeros(capacity, dtype=bool)
        self._episode_start = np.zeros(capacity, dtype=np.int64)  # absolute slot index
        self._next = 0  # absolute index of the next slot to write
        self._current_start = -1  # absolute index of the current episode's first slot
        self._rng = np.random.default_rng(seed)

    # ----------------------------------------------------------------------------- writing
    def __len__(self) -> int:
        """Slots filled (at most ``capacity``)."""
        return min(self._next, self.capacity)

    @property
    def num_added(self) -> int:
        """Slots written since creation, including overwritten ones."""
        return self._next

    def _newest_frame(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        frame_len = self.frame_shape[0]
        expected = (frame_len * self.frame_stack, *self.frame_shape[1:])
        if obs.shape != expected:
            raise ValueError(f"observation has shape {obs.shape}, expected {expected}")
        return obs[-frame_len:]

    def _write_frame(self, obs: np.ndarray) -> None:
        slot = self._next % self.capacity
        self._frames[slot] = self._newest_frame(obs)
        self._has_action[slot] = False
        self._discounts[slot] = 1.0
        self._episode_start[slot] = self._current_start
        self._next += 1

    def add_reset(self, obs: np.ndarray) -> None:
        """Start an episode with the observation ``reset()`` returned."""
        self._current_start = self._next
        self._write_frame(obs)

    def add_step(
        self, action: np.ndarray, reward: float, terminated: bool, next_obs: np.ndarray
    ) -> None:
        """Record the action taken at the newest observation, its reward, and the next observation."""
        if self._current_start < 0:
            raise RuntimeError("call add_reset() with the first observation of an episode first")
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (self.action_dim,):
            raise ValueError(f"action has shape {action.shape}, expected ({self.action_dim},)")
        slot = (self._next - 1) % self.capacity
        if self._has_action[slot]:
            raise RuntimeError("the newest observation already has an action; call add_reset()")
        self._newest_frame(next_obs)  # validate before writing anything
        self._actions[slot] = action
        self._rewards[slot] = reward
        self._discounts[slot] = 0.0 if terminated else 1.0
        self._has_action[slot] = True
        self._write_frame(next_obs)

    # ---------------------------------------------------------------------------- sampling
    def valid_window_starts(self, window_agent_steps: int) -> np.ndarray:
        """Absolute slot indices where a window of ``window_agent_steps`` can start (ascending)."""
        oldest = self._next - len(self)
        candidates = np.arange(oldest, self._next - window_agent_steps + 1)
        return candidates[self._is_valid(candidates, window_agent_steps)]

    def _is_valid(self, starts: np.ndarray, window: int) -> np.ndarray:
        oldest = self._next - len(self)
        slots = starts % self.capacity
        first_needed = np.maximum(starts - (self.frame_stack - 1), self._episode_start[slots])
        valid = (first_needed >= oldest) & (starts + window - 1 < self._next)
        offsets = np.arange(window - 1)
        valid &= self._has_action[(starts[:, None] + offsets) % self.capacity].all(axis=1)
        return valid

    def sample_starts(
        self, batch_size: int, window_agent_steps: int, max_rounds: int = 100
    ) -> np.ndarray:
        """``batch_size`` uniformly drawn valid window starts (absolute indices), by rejection."""
        if window_agent_steps < 1:
            raise ValueError(f"window_agent_steps must be >= 1, got {window_agent_steps}")
        low, high = self._next - len(self), self._next - window_agent_steps + 1
        starts = np.empty(batch_size, dtype=np.int64)
        todo = np.arange(batch_size)
        for _ in range(max_rounds):
            if high > low:
                draw = self._rng.integers(low, high, size=todo.size)
                ok = self._is_valid(draw, window_agent_steps)
                starts[todo[ok]] = draw[ok]
                todo = todo[~ok]
            if todo.size == 0:
                return starts
        raise ValueError(
            f"the buffer has no (or too few) windows of {window_agent_steps} agent steps inside one "
            f"episode: {len(self)} slots filled; collect more steps before sampling"
        )

    def gather(self, starts: np.ndarray, window_agent_steps: int) -> tuple[np.ndarray, ...]:
        """Numpy arrays of the windows at ``starts``: frames, actions, rewards, discounts.

        Frames are ``(B, W + S - 1, *frame_shape)``, the frames of the ``W`` stacks.
        """
        slots = starts % self.capacity
        positions = starts[:, None] + np.arange(-(self.frame_stack - 1), window_agent_steps)
        positions = np.maximum(positions, self._episode_start[slots][:, None])
        frames = self._frames[positions % self.capacity]
        steps = (starts[:, None] + np.arange(window_agent_steps - 1)) % self.capacity
        return frames, self._actions[steps], self._rewards[steps], self._discounts[steps]

    def sample(
        self,
        batch_size: int,
        window_agent_steps: int,
        device: torch.device | str = "cpu",
    ) -> Batch:
        """A :class:`Batch` of uniformly drawn windows, on ``device``."""
        starts = self.sample_starts(batch_size, window_agent_steps)
        return self.to_batch(self.gather(starts, window_agent_steps), device)

    def to_batch(self, arrays: tuple[np.ndarray, ...], device: torch.device | str = "cpu") -> Batch:
        """Move gathered arrays to ``device`` and rebuild the stacks there."""
        device = torch.device(device)
        cuda = device.type == "cuda"

        def move(array: np.ndarray) -> torch.Tensor:
            tensor = torch.from_numpy(np.ascontiguousarray(array))
            if cuda:
                tensor = tensor.pin_memory()
            return tensor.to(device, non_blocking=cuda)

        frames, actions, rewards, discounts = (move(a) for a in arrays)
        obs = frames if self.frame_stack == 1 else stacks_from_frames(frames, self.frame_stack)
        return Batch(obs, actions, rewards, discounts)

    # ------------------------------------------------------------------------- checkpoints
    def state_arrays(self) -> dict[str, Any]:
        """Everything but the frames, for a checkpoint: small arrays, counters, the sampler state."""
        return {
            "actions": self._actions.copy(),
            "rewards": self._rewards.copy(),
            "discounts": self._discounts.copy(),
            "has_action": self._has_action.copy(),
            "episode_start": self._episode_start.copy(),
            "next": self._next,
            "current_start": self._current_start,
            "rng": self._rng.bit_generator.state,
        }

    @property
    def frames(self) -> np.ndarray:
        """The frame store ``(capacity, *frame_shape)`` (a memmap when ``memmap_path`` was given)."""
        return self._frames

    @property
    def stored_frames(self) -> np.ndarray:
        """The slots written so far, ``(min(slots added, capacity), *frame_shape)``.

        What a checkpoint needs: slots beyond are never read before they are written.
        """
        return self._frames[: min(self._next, self.capacity)]

    def load_state(self, arrays: dict[str, Any], frames: np.ndarray) -> None:
        """Restore :meth:`state_arrays` and the frames.

        ``frames`` is :attr:`stored_frames` of the saved buffer, or its whole frame store (older
        checkpoints); either way its frame shape and dtype must be this buffer's.
        """
        written = min(int(arrays["next"]), self.capacity)
        if (
            frames.shape[1:] != self._frames.shape[1:]
            or frames.dtype != self._frames.dtype
            or frames.shape[0] not in (written, self.capacity)
        ):
            raise ValueError(
                f"checkpoint frames are {frames.shape} {frames.dtype}; this buffer needs "
                f"({written} or {self.capacity}, {', '.join(map(str, self._frames.shape[1:]))}) "
                f"{self._frames.dtype}"
            )
        for name in ("actions", "rewards", "discounts", "has_action", "episode_start"):
            target = getattr(self, f"_{name}")
            source = np.asarray(arrays[name])
            if source.shape != target.shape:
                raise ValueError(
                    f"checkpoint replay array {name} is {source.shape}, expected {target.shape}"
                )
            target[...] = source
        self._frames[: frames.shape[0]] = frames
        self._next = int(arrays["next"])
        self._current_start = int(arrays["current_start"])
        self._rng.bit_generator.state = arrays["rng"]

    # ------------------------------------------------------------------------- bookkeeping
    def nbytes_per_slot(self) -> float:
        """Bytes of storage per slot (frames and per-step data)."""
        arrays = (
            self._frames,
            self._actions,
            self._rewards,
            self._discounts,
            self._has_action,
            self._episode_start,
        )
        return sum(a.nbytes for a in arrays) / self.capacity


def replay_for_spaces(
    observation_space: Any,
    action_space: Any,
    capacity: int,
    *,
    frame_stack: int | None = None,
    seed: int | None = None,
) -> ReplayBuffer:
    """A replay buffer for an env's spaces: pixel stacks of ``frame_stack`` frames, or states.

    Pixels: ``observation_space`` is a uint8 ``(C * frame_stack, H, W)`` stack and each slot keeps
    its newest ``(C, H, W)`` frame. States (``frame_stack`` None): each slot keeps the observation.

    Example:
        >>> from gymnasium.spaces import Box
        >>> pixels = Box(0, 255, (9, 84, 84), np.uint8)
        >>> buffer = replay_for_spaces(pixels, Box(-1, 1, (1,)), 1000, frame_stack=3)
        >>> buffer.frame_shape, buffer.frame_stack
        ((3, 84, 84), 3)
        >>> replay_for_spaces(Box(-1, 1, (5,)), Box(-1, 1, (1,)), 1000).frame_shape
        (5,)
    """
    action_dim = int(action_space.shape[0])
    shape = tuple(int(n) for n in observation_space.shape)
    if frame_stack is None:
        return ReplayBuffer(shape, np.float32, action_dim, capacity, seed=seed)
    if shape[0] % frame_stack:
        raise ValueError(f"a stack of {frame_stack} frames cannot have {shape[0]} channels")
    frame_shape = (shape[0] // frame_stack, *shape[1:])
    return ReplayBuffer(frame_shape, np.uint8, action_dim, capacity, frame_stack=frame_stack, seed=seed)
