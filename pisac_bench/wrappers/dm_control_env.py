"""A dm_control suite task as a Gymnasium environment, with the protocol's semantics.

Why not Shimmy's ``DmControlCompatibilityV0``: its observations are a key-sorted float64 Dict (the
protocol flattens in the suite's own key order, as dmc2gym and the released PI-SAC code do), and it
renders 240x320 from the free camera. The one piece of its semantics we keep is the step mapping
(:func:`dm_env_step_flags`): a last step with discount > 0 is a truncation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pisac_bench.wrappers.gl import configure_mujoco_gl

configure_mujoco_gl()

import dm_env  # noqa: E402
from dm_control import suite  # noqa: E402

__all__ = ["DMControlEnv", "dm_env_step_flags", "flatten_observation", "suite_task_names"]


def suite_task_names() -> list[str]:
    """Every dm_control suite task as ``domain-task``."""
    return [f"{domain}-{task}" for domain, task in suite.ALL_TASKS]


def flatten_observation(observation: Mapping[str, Any]) -> np.ndarray:
    """Concatenate a dm_control observation dict in its own key order into a float32 vector.

    Example:
        >>> from collections import OrderedDict
        >>> flatten_observation(OrderedDict(b=np.array([1.0, 2.0]), a=3.0))
        array([1., 2., 3.], dtype=float32)
    """
    parts = [np.asarray(value, dtype=np.float64).ravel() for value in observation.values()]
    return np.concatenate(parts).astype(np.float32)


def dm_env_step_flags(timestep: dm_env.TimeStep) -> tuple[bool, bool]:
    """``(terminated, truncated)`` of a dm_env time step.

    A last step with discount 0 is a termination; a last step with discount > 0 (the suite's time
    limit) is a truncation, through which agents bootstrap.
    """
    if not timestep.last():
        return False, False
    terminated = timestep.discount is not None and float(timestep.discount) == 0.0
    return terminated, not terminated


def _validate_seed(seed: int | None) -> int | None:
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int or None, got {type(seed).__name__}")
    if not 0 <= seed < 2**32:
        raise ValueError(f"seed must be in [0, 2**32), got {seed}")
    return int(seed)


class DMControlEnv(gym.Env[np.ndarray, np.ndarray]):
    """One dm_control suite task with flattened float32 state observations.

    One ``step`` is one dm_control control step (one env step). Observations are the task's
    observation dict flattened in the suite's key order. The suite's time limit (1000 env steps for
    the benchmark tasks) ends an episode with ``truncated=True, terminated=False``. ``info`` has
    ``env_steps``: the env steps the call took (1 for a step, 0 for a reset).

    Seeding: ``reset(seed=s)`` reseeds the task's ``RandomState`` with ``s``, so the episode equals
    that of ``suite.load(domain, task, task_kwargs={"random": s})``. ``seed`` at construction seeds
    the first reset when it has no seed of its own. Actions must have the action spec's shape, be
    finite and lie within its bounds ([-1, 1] for the benchmark tasks); otherwise ``ValueError`` is
    raised and nothing is stepped. ``render()`` returns an ``(H, W, 3)`` uint8 frame from
    ``camera_id``, identical to ``physics.render(H, W, camera_id=camera_id)``.

    Example:
        >>> env = DMControlEnv("cartpole", "swingup", seed=0)
        >>> env.observation_space
        Box(-inf, inf, (5,), float32)
        >>> obs, info = env.reset()
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["env_steps"], terminated, truncated
        (1, False, False)
        >>> env.render().shape
        (84, 84, 3)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
    #: The :class:`~pisac_bench.wrappers.EnvSettings` of an env built by ``make_env`` (else None).
    settings: Any = None

    def __init__(
        self,
        domain: str,
        task: str,
        *,
        seed: int | None = None,
        render_height: int = 84,
        render_width: int = 84,
        camera_id: int = 0,
        environment_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if (domain, task) not in suite.ALL_TASKS:
            raise ValueError(f"{domain}-{task} is not a dm_control suite task; see suite_task_names()")
        self._first_seed = _validate_seed(seed)
        self._env = suite.load(
            domain,
            task,
            task_kwargs={"random": self._first_seed},
            environment_kwargs=environment_kwargs,
        )
        self.render_mode = "rgb_array"
        self.render_height, self.render_width, self.camera_id = (
            render_height,
            render_width,
            camera_id,
        )
        self.render_calls = 0
        self._needs_reset = True
        self._validated_action: np.ndarray | None = None
        spec = self._env.action_spec()
        self._action_low = np.asarray(spec.minimum, dtype=np.float64)
        self._action_high = np.asarray(spec.maximum, dtype=np.float64)
        self.action_space = spaces.Box(
            low=self._action_low.astype(np.float32),
            high=self._action_high.astype(np.float32),
            shape=spec.shape,
            dtype=np.float32,
        )
        dim = sum(int(np.prod(s.shape)) for s in self._env.observation_spec().values())
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        fps = round(1.0 / self._env.control_timestep())
        self.metadata = {**self.metadata, "render_fps": fps}

    @property
    def physics(self):
        """The dm_control ``Physics`` of the task."""
        return self._env.physics

    @property
    def dm_env(self):
        """The wrapped ``dm_control.rl.control.Environment``."""
        return self._env

    def validate_action(self, action: Any) -> np.ndarray:
        """The action as float64, or ``ValueError`` saying what is wrong with it."""
        array = np.asarray(action)
        if array.shape != self.action_space.shape:
            raise ValueError(f"action has shape {array.shape}, expected {self.action_space.shape}")
        if not np.issubdtype(array.dtype, np.number) or np.iscomplexobj(array):
            raise ValueError(f"action must be real numbers, got dtype {array.dtype}")
        array = array.astype(np.float64)  # a copy the caller does not hold
        if not np.isfinite(array).all():
            raise ValueError(f"action has non-finite entries (NaN or inf): {array}")
        if (array < self._action_low).any() or (array > self._action_high).any():
            raise ValueError(
                f"action {array} is outside the action bounds "
                f"[{self._action_low.min()}, {self._action_high.max()}]"
            )
        self._validated_action = array
        return array

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; see the class docstring for seeding."""
        seed = _validate_seed(seed)
        super().reset(seed=seed)
        if seed is not None:
            self._env.task.random.seed(seed)
        timestep = self._env.reset()
        self._needs_reset = False
        return flatten_observation(timestep.observation), {"env_steps": 0}

    def step(self, action: Any):
        """One env step."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): the episode has ended or not started")
        if action is not self._validated_action:  # ActionRepeat validates once per agent step
            action = self.validate_action(action)
        timestep = self._env.step(action)
        terminated, truncated = dm_env_step_flags(timestep)
        self._needs_reset = terminated or truncated
        obs = flatten_observation(timestep.observation)
        return obs, float(timestep.reward), terminated, truncated, {"env_steps": 1}

    def render(self) -> np.ndarray:
        """An ``(H, W, 3)`` uint8 frame of the current state from ``camera_id``."""
        self.render_calls += 1
        return self._env.physics.render(
            height=self.render_height, width=self.render_width, camera_id=self.camera_id
        )

    def close(self) -> None:
        """Release the renderer."""
        self._env.close()
