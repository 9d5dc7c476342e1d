"""Action repeat: one agent step is ``action_repeat`` env steps with the same action."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from pisac_bench.validation import positive_int

__all__ = ["ActionRepeat"]


class ActionRepeat(gym.Wrapper):
    """Repeat each action ``action_repeat`` times; the reward is the sum of the inner rewards.

    The repeat stops early when the episode ends inside it. ``info["env_steps"]`` is the number of
    inner env steps the call took (the sum of the inner steps' ``info["env_steps"]``, each counting
    as 1 where the inner env does not report it), so a counter that adds it up counts env steps.
    The other info keys are those of the last inner step.

    The semantics are those of Gymnasium's ``RepeatAction`` (Gymnasium 1.3); this wrapper adds the
    env step count and validates the action before the first inner step, so an invalid action
    steps nothing. ``metadata["render_fps"]`` is the inner env's divided by the repeat: one frame
    per agent step, so that a video recorded from ``render()`` after each step (Gymnasium's
    ``RecordVideo``) plays in real time.

    Example:
        >>> from pisac_bench.wrappers import DMControlEnv
        >>> env = ActionRepeat(DMControlEnv("cheetah", "run", seed=0), 4)
        >>> _ = env.reset()
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["env_steps"]
        4
        >>> env.unwrapped.metadata["render_fps"], env.metadata["render_fps"]  # control steps of 0.01 s
        (100, 25.0)
    """

    def __init__(self, env: gym.Env, action_repeat: int) -> None:
        super().__init__(env)
        self.action_repeat = positive_int(action_repeat, "action_repeat")
        fps = env.metadata.get("render_fps")
        if fps is not None:
            self.metadata = {**env.metadata, "render_fps": fps / self.action_repeat}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the inner env; ``info["env_steps"]`` is 0."""
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, {**info, "env_steps": 0}

    def step(self, action: Any):
        """Take up to ``action_repeat`` inner steps with ``action``."""
        validate = getattr(self.env.unwrapped, "validate_action", None)
        if validate is not None:
            action = validate(action)
        total_reward = 0.0
        env_steps = 0
        for _ in range(self.action_repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total_reward += float(reward)
            env_steps += int(info.get("env_steps", 1))
            if terminated or truncated:
                break
        return obs, total_reward, terminated, truncated, {**info, "env_steps": env_steps}
