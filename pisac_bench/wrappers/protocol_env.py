"""The outermost wrapper of every ``make_env`` env: typed access to what the harness needs.

Gymnasium wrappers do not forward attributes, so without it the harness would reach through
``env.unwrapped`` for the settings, the task's random state (checkpoints) and larger renders
(videos). :class:`ProtocolEnv` forwards ``reset``/``step``/spaces unchanged and adds those three as
methods; it changes no observation, reward or random number.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from pisac_bench.wrappers.dm_control_env import DMControlEnv
from pisac_bench.wrappers.settings import EnvSettings

__all__ = ["ProtocolEnv"]


class ProtocolEnv(gym.Wrapper):
    """``env`` (the stack of protocol wrappers over ``base``) with its settings and task state.

    Example:
        >>> from pisac_bench.wrappers import make_env
        >>> env = make_env("cartpole-swingup", obs="states", seed=0)
        >>> env.settings.action_repeat
        4
        >>> state = env.task_random_state()
        >>> first = env.reset()[0]
        >>> env.set_task_random_state(state)
        >>> bool((env.reset()[0] == first).all())
        True
    """

    def __init__(self, env: gym.Env, base: DMControlEnv, settings: EnvSettings) -> None:
        super().__init__(env)
        self._base, self._settings = base, settings

    @property
    def settings(self) -> EnvSettings:
        """The resolved settings (task, obs kind, action repeat, frame stack, image size, camera)."""
        return self._settings

    def task_random_state(self) -> list[Any]:
        """The task's ``RandomState`` as plain values (a list, its key array as a list of ints).

        At an episode end this is the whole state of the env that the next episode depends on.
        """
        name, keys, *rest = self._base.dm_env.task.random.get_state()
        return [name, np.asarray(keys).tolist(), *rest]

    def set_task_random_state(self, state: list[Any]) -> None:
        """Restore what :meth:`task_random_state` returned."""
        name, keys, *rest = state
        self._base.dm_env.task.random.set_state((name, np.asarray(keys, dtype=np.uint32), *rest))

    def gl_strings(self) -> dict[str, str]:
        """The OpenGL renderer, vendor and version of the render context (it is created if need be).

        Raises:
            Exception: whatever the GL backend raises where no context can be made.
        """
        from OpenGL import GL

        out = {}
        with self._base.physics.contexts.gl.make_current() as ctx:
            for key, name in (
                ("renderer", GL.GL_RENDERER),
                ("vendor", GL.GL_VENDOR),
                ("version", GL.GL_VERSION),
            ):
                value = ctx.call(GL.glGetString, name)
                out[key] = value.decode() if isinstance(value, bytes) else str(value)
        return out

    def render_view(self, height: int, width: int) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 frame of the current state from the task's camera.

        For videos; the agent's observations are rendered at the settings' size.
        """
        return self._base.physics.render(height, width, camera_id=self._settings.camera_id)
