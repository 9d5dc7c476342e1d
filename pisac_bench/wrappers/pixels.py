"""Pixel observations: the env's rendered frame, channel-first."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["PixelObservation"]


class PixelObservation(gym.ObservationWrapper):
    """Replace the observation with the env's ``render()`` frame as ``(3, H, W)`` uint8.

    The frame is rendered once per ``reset`` and once per ``step`` of this wrapper. Put it outside
    :class:`~pisac_bench.wrappers.ActionRepeat` so one agent step renders one frame, after the last
    repeated env step (the released PI-SAC code renders on every env step; the frames used are the
    same). The size and camera are the inner env's render settings; for
    :class:`~pisac_bench.wrappers.DMControlEnv` the frame is byte-identical to
    ``physics.render(H, W, camera_id=camera_id)``.

    Gymnasium's ``AddRenderObservation`` keeps the channel-last ``(H, W, 3)`` layout; the protocol's
    encoders take channel-first frames, hence this wrapper.

    Args:
        env: an env with ``render_mode="rgb_array"``.
        frame_shape: ``(H, W)``; read from the inner env's ``render_height``/``render_width`` when
            omitted.

    Example:
        >>> from pisac_bench.wrappers import DMControlEnv
        >>> env = PixelObservation(DMControlEnv("cartpole", "swingup", seed=0))
        >>> env.observation_space
        Box(0, 255, (3, 84, 84), uint8)
        >>> obs, info = env.reset()
        >>> obs.shape, obs.dtype
        ((3, 84, 84), dtype('uint8'))
    """

    def __init__(self, env: gym.Env, frame_shape: tuple[int, int] | None = None) -> None:
        if env.render_mode != "rgb_array":
            raise ValueError(
                f"PixelObservation needs an env with render_mode='rgb_array', got {env.render_mode!r}"
            )
        if frame_shape is None:
            base: Any = env.unwrapped
            try:
                frame_shape = (int(base.render_height), int(base.render_width))
            except AttributeError:
                raise TypeError(
                    "the inner env has no render_height/render_width; pass frame_shape=(H, W)"
                ) from None
        height, width = frame_shape
        super().__init__(env)
        self._frame_shape = (height, width, 3)
        self.observation_space = spaces.Box(0, 255, shape=(3, height, width), dtype=np.uint8)

    def observation(self, observation: Any) -> np.ndarray:
        """The rendered frame, ``(3, H, W)`` uint8 (the inner observation is dropped)."""
        frame = np.asarray(self.env.render())
        if frame.shape != self._frame_shape or frame.dtype != np.uint8:
            raise RuntimeError(
                f"render() returned {frame.shape} {frame.dtype}, expected {self._frame_shape} uint8"
            )
        return np.ascontiguousarray(frame.transpose(2, 0, 1))
