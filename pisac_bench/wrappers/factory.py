"""``make_env``: the one factory that builds a protocol environment."""

from __future__ import annotations

import gymnasium as gym

from pisac_bench.tasks import (
    DEFAULT_PROTOCOL,
    PROTOCOLS,
    TASKS,
    WRAPPER_SETTINGS,
    default_camera_id,
    task_table,
)
from pisac_bench.validation import did_you_mean, positive_int
from pisac_bench.wrappers.action_repeat import ActionRepeat
from pisac_bench.wrappers.dm_control_env import DMControlEnv, suite_task_names
from pisac_bench.wrappers.frame_stack import FrameStack
from pisac_bench.wrappers.pixels import PixelObservation
from pisac_bench.wrappers.protocol_env import ProtocolEnv
from pisac_bench.wrappers.settings import EnvSettings, ObsKind

__all__ = ["EnvSettings", "make_env", "resolve_env_settings"]

#: The render modes :func:`make_env` takes (``None``: the same as ``"rgb_array"``).
_RENDER_MODES = (None, "rgb_array")


def _split_task(task: str) -> tuple[str, str]:
    if not isinstance(task, str):
        raise ValueError(f"task must be a 'domain-task' string, got {task!r}")
    known = list(TASKS) + [t for t in suite_task_names() if t not in TASKS]
    if task not in known:
        raise ValueError(
            f"unknown task {task!r}{did_you_mean(task, known)}. "
            f"The benchmark tasks are: {', '.join(TASKS)}; "
            "any other dm_control suite task ('domain-task') runs off-protocol."
        )
    domain, name = task.split("-", 1)
    return domain, name


def _image_hw(image_size: object) -> tuple[int, int]:
    """``84`` -> ``(84, 84)``; ``(64, 96)`` stays; anything else is refused."""
    if isinstance(image_size, tuple) and len(image_size) == 2:
        return positive_int(image_size[0], "image height"), positive_int(image_size[1], "image width")
    if isinstance(image_size, (list, tuple)):
        raise ValueError(f"image_size must be an int or an (height, width) tuple, got {image_size!r}")
    size = positive_int(image_size, "image_size")
    return size, size


def resolve_env_settings(
    task: str,
    *,
    obs: ObsKind = "pixels",
    action_repeat: int | None = None,
    frame_stack: int | None = None,
    image_size: int | tuple[int, int] | None = None,
    camera_id: int | None = None,
    protocol: str = DEFAULT_PROTOCOL,
) -> EnvSettings:
    """Validate the arguments of :func:`make_env` and fill in the protocol's settings.

    Raises:
        ValueError: an unknown task, obs kind or protocol, an invalid override, a pixel setting for
            a state env, or an off-protocol task without an explicit ``action_repeat``.
    """
    domain, _ = _split_task(task)
    if obs not in ("pixels", "states"):
        raise ValueError(f"obs must be 'pixels' or 'states', got {obs!r}")
    reasons = []
    spec = task_table(protocol).get(task)
    # A variant that sets the action repeat sets it for every task, benchmark or not.
    protocol_ar = spec.action_repeat if spec else PROTOCOLS[protocol].get("action_repeat")
    if spec is None:
        reasons.append(f"task {task} is not a benchmark task")
        if action_repeat is None and protocol_ar is None:
            raise ValueError(
                f"{task} is not one of the 9 benchmark tasks, so it has no protocol action repeat; "
                "pass action_repeat=N explicitly"
            )
    if obs == "states":
        given = {"frame_stack": frame_stack, "image_size": image_size, "camera_id": camera_id}
        extra = [name for name, value in given.items() if value is not None]
        if extra:
            raise ValueError(f"{', '.join(extra)} apply to pixel observations only, not to states")
    ar = positive_int(action_repeat, "action_repeat") if action_repeat is not None else protocol_ar
    assert ar is not None
    if spec is not None and ar != spec.action_repeat:
        reasons.append(f"action_repeat {ar} != protocol {spec.action_repeat}")

    default_stack = int(WRAPPER_SETTINGS["frame_stack"])
    stack = positive_int(frame_stack, "frame_stack") if frame_stack is not None else default_stack
    if obs == "pixels" and stack != default_stack:
        reasons.append(f"frame_stack {stack} != protocol {default_stack}")

    default_hw = (int(WRAPPER_SETTINGS["image_height"]), int(WRAPPER_SETTINGS["image_width"]))
    hw = default_hw if image_size is None else _image_hw(image_size)
    if obs == "pixels" and hw != default_hw:
        reasons.append(f"image size {hw} != protocol {default_hw}")

    protocol_camera = default_camera_id(domain)
    camera = (
        protocol_camera
        if camera_id is None
        else positive_int(camera_id, "camera_id", minimum=-1)  # -1: the free camera
    )
    if obs == "pixels" and camera != protocol_camera:
        reasons.append(f"camera {camera} != protocol {protocol_camera}")

    return EnvSettings(task, obs, ar, stack, hw[0], hw[1], camera, tuple(reasons), protocol)


def make_env(
    task: str,
    *,
    obs: ObsKind = "pixels",
    seed: int | None = None,
    action_repeat: int | None = None,
    frame_stack: int | None = None,
    image_size: int | tuple[int, int] | None = None,
    camera_id: int | None = None,
    protocol: str = DEFAULT_PROTOCOL,
    render_mode: str | None = None,
) -> ProtocolEnv:
    """Build a protocol environment for ``task`` (``"cheetah-run"``).

    Pixels: ``(9, 84, 84)`` uint8, the last 3 rendered frames, oldest first. States: the flattened
    float32 observation in the suite's key order. Overrides change a setting and mark the env
    off-protocol (``env.settings.off_protocol``). ``protocol`` picks a protocol variant of
    :data:`pisac_bench.tasks.PROTOCOLS` (``"representation"``: action repeat 2 on every task).
    ``seed`` seeds the first reset that has no seed of its own. Every env renders offscreen, so its
    ``render_mode`` is ``"rgb_array"`` (``None`` means the same): ``env.render()`` is the current
    ``(H, W, 3)`` uint8 frame from the protocol camera at the observation's size, as Gymnasium's
    ``gymnasium.make(id, render_mode=...)`` and its video and render wrappers expect.

    Example:
        >>> env = make_env("cheetah-run", seed=0)
        >>> env.observation_space, env.action_space
        (Box(0, 255, (9, 84, 84), uint8), Box(-1.0, 1.0, (6,), float32))
        >>> make_env("cheetah-run", obs="states").observation_space
        Box(-inf, inf, (17,), float32)
        >>> make_env("cheetah-run", action_repeat=2).settings.off_protocol_reasons
        ('action_repeat 2 != protocol 4',)
    """
    if render_mode not in _RENDER_MODES:
        raise ValueError(
            f"render_mode must be one of {_RENDER_MODES}, got {render_mode!r}: these envs render "
            "offscreen (rgb_array frames); gymnasium.make(id, render_mode='rgb_array_list') collects "
            "them and gymnasium.make(id, render_mode='human') shows them in a window (pygame)"
        )
    settings = resolve_env_settings(
        task,
        obs=obs,
        action_repeat=action_repeat,
        frame_stack=frame_stack,
        image_size=image_size,
        camera_id=camera_id,
        protocol=protocol,
    )
    domain, name = _split_task(task)
    # dm_control task; its time limit (1000 env steps) ends episodes as truncations.
    base = DMControlEnv(
        domain,
        name,
        seed=seed,
        render_height=settings.image_height,
        render_width=settings.image_width,
        camera_id=settings.camera_id,
    )
    ncam = base.physics.model.ncam
    if settings.obs == "pixels" and settings.camera_id >= ncam:
        base.close()
        raise ValueError(f"camera_id {settings.camera_id} does not exist: {task} has {ncam} cameras")
    base.settings = settings
    # Same action for action_repeat env steps, rewards summed: one agent step.
    env: gym.Env = ActionRepeat(base, settings.action_repeat)
    if settings.obs == "pixels":
        # Render once per agent step, after the last repeated env step: (3, H, W) uint8.
        env = PixelObservation(env)
        # Last frame_stack frames on the channel axis, oldest first: (3 * frame_stack, H, W).
        env = FrameStack(env, settings.frame_stack)
    return ProtocolEnv(env, base, settings)


#: What ``gymnasium.make`` reads off an entry point: the one render mode, so that it can wrap the
#: env for ``render_mode="human"`` (HumanRendering) and ``"rgb_array_list"`` (RenderCollection).
make_env.metadata = {"render_modes": ["rgb_array"]}  # type: ignore[attr-defined]
