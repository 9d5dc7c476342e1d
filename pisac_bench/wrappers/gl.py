"""The one place that chooses MuJoCo's OpenGL backend.

MuJoCo reads ``MUJOCO_GL`` when dm_control is first imported, so it must be set before that.
pisac-bench defaults it to ``egl`` (headless rendering, on the GPU where there is one, else through
Mesa's software renderer) and never overrides a value the user has set: export ``MUJOCO_GL=osmesa``
(or ``glfw`` with a display) before starting Python to choose another backend.
"""

from __future__ import annotations

import os
import sys
import warnings

__all__ = ["DEFAULT_MUJOCO_GL", "configure_mujoco_gl"]

DEFAULT_MUJOCO_GL = "egl"


def configure_mujoco_gl() -> str:
    """Set ``MUJOCO_GL`` to the default if the user has not set it; return the backend in force.

    Called by :mod:`pisac_bench.wrappers.dm_control_env` before it imports dm_control.
    """
    if "MUJOCO_GL" not in os.environ:
        if "dm_control" in sys.modules or "mujoco" in sys.modules:
            warnings.warn(
                "mujoco was imported before pisac_bench set MUJOCO_GL; its default backend is "
                "used. Set MUJOCO_GL (e.g. 'egl') before importing mujoco to choose one.",
                stacklevel=2,
            )
        else:
            os.environ["MUJOCO_GL"] = DEFAULT_MUJOCO_GL
    return os.environ.get("MUJOCO_GL", "")
