"""Frame stack on the channel axis."""

from __future__ import annotations

import collections
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pisac_bench.validation import positive_int

__all__ = ["FrameStack"]


class FrameStack(gym.ObservationWrapper):
    """Concatenate the last ``num_frames`` channel-first observations on the channel axis.

    Observations ``(C, H, W)`` become ``(num_frames * C, H, W)``, oldest first; at reset the stack
    holds ``num_frames`` copies of the first observation, so a stack never mixes two episodes.

    Gymnasium's ``FrameStackObservation`` stacks on a new leading axis, ``(num_frames, C, H, W)``,
    and pads with zeros by default; the protocol (DrQ, CURL, PI-SAC) stacks on the channel axis and
    repeats the first frame, hence this wrapper.

    Example:
        >>> from pisac_bench.wrappers import DMControlEnv, PixelObservation
        >>> env = FrameStack(PixelObservation(DMControlEnv("cartpole", "swingup", seed=0)), 3)
        >>> env.observation_space
        Box(0, 255, (9, 84, 84), uint8)
        >>> obs, info = env.reset()
        >>> bool((obs[0:3] == obs[6:9]).all())
        True
    """

    def __init__(self, env: gym.Env, num_frames: int) -> None:
        num_frames = positive_int(num_frames, "num_frames")
        inner = env.observation_space
        if not isinstance(inner, spaces.Box) or len(inner.shape) != 3:
            raise ValueError(f"FrameStack needs channel-first (C, H, W) Box observations, got {inner}")
        super().__init__(env)
        self.num_frames = num_frames
        self._frames: collections.deque[np.ndarray] = collections.deque(maxlen=num_frames)
        low = np.concatenate([inner.low] * num_frames, axis=0)
        high = np.concatenate([inner.high] * num_frames, axis=0)
        self.observation_space = spaces.Box(low=low, high=high, dtype=inner.dtype)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset and fill the stack with copies of the first observation."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._frames.clear()
        self._frames.extend([obs] * self.num_frames)
        return self._stacked(), info

    def observation(self, observation: Any) -> np.ndarray:
        """Push the newest observation and return the stack."""
        self._frames.append(observation)
        return self._stacked()

    def _stacked(self) -> np.ndarray:
        return np.concatenate(list(self._frames), axis=0)
