"""dm_control -> Gymnasium: the protocol's wrappers and ``make_env``.

Importing this package imports dm_control; ``MUJOCO_GL`` defaults to ``egl`` (see
:mod:`pisac_bench.wrappers.gl`).
"""

from pisac_bench.wrappers.action_repeat import ActionRepeat
from pisac_bench.wrappers.dm_control_env import (
    DMControlEnv,
    dm_env_step_flags,
    flatten_observation,
    suite_task_names,
)
from pisac_bench.wrappers.factory import EnvSettings, make_env, resolve_env_settings
from pisac_bench.wrappers.frame_stack import FrameStack
from pisac_bench.wrappers.pixels import PixelObservation
from pisac_bench.wrappers.registration import env_id, register_envs

__all__ = [
    "ActionRepeat",
    "DMControlEnv",
    "EnvSettings",
    "FrameStack",
    "PixelObservation",
    "dm_env_step_flags",
    "env_id",
    "flatten_observation",
    "make_env",
    "register_envs",
    "resolve_env_settings",
    "suite_task_names",
]
