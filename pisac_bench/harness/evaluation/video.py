"""Evaluation videos: one deterministic episode rendered to MP4 through OpenCV.

The episode is the first evaluation episode of that evaluation point (same seed, same deterministic
policy), so its return equals ``returns[0]`` of the evaluation record. Frames are rendered from the
task's camera once per agent step at ``height × width`` (larger than the agent's 84×84, for viewing);
rendering them does not change the episode.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["VIDEO_FPS", "record_episode_video", "video_path"]

#: Playback speed of the videos: control steps of 10 ms shown in real time at action repeat 4.
VIDEO_FPS = 25


def video_path(run_dir: Path, env_steps: int) -> Path:
    """Where the video of the evaluation at ``env_steps`` goes."""
    return Path(run_dir) / "videos" / f"eval_{env_steps:08d}_env_steps.mp4"


def record_episode_video(
    env: Any,
    policy: Callable[[np.ndarray], np.ndarray],
    seed: int,
    path: Path,
    *,
    height: int = 240,
    width: int = 320,
    fps: int = VIDEO_FPS,
) -> tuple[float, int]:
    """Run one episode from ``env.reset(seed=seed)`` and write it to ``path`` as MP4.

    Args:
        env: an env from ``make_env`` (pixels or states): it renders the view with ``render_view``.
        policy: observation → action (the deterministic policy).
        seed: the episode's reset seed.
        path: the MP4 file to write (written to a temporary name, then renamed).
        height: frame height in pixels.
        width: frame width in pixels.
        fps: playback frames per second.

    Returns:
        ``(episode return, frames written)``; frames = agent steps + 1 (the first frame is the reset).
    """
    try:
        import cv2
    except ImportError as error:
        raise ValueError(
            "evaluation videos need OpenCV: pip install opencv-python-headless "
            "(or install pisac-bench with the [video] extra)"
        ) from error
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.mp4")
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")  # type: ignore[attr-defined]
    writer = cv2.VideoWriter(str(tmp), fourcc, fps, (width, height))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV could not open an MP4 writer for {tmp}")
    frames, total = 0, 0.0
    try:
        obs, _ = env.reset(seed=seed)
        writer.write(cv2.cvtColor(env.render_view(height, width), cv2.COLOR_RGB2BGR))
        frames, done = 1, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
            writer.write(cv2.cvtColor(env.render_view(height, width), cv2.COLOR_RGB2BGR))
            frames += 1
    finally:
        writer.release()
    tmp.replace(path)
    return total, frames
