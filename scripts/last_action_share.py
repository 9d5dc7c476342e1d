"""How much of the frame at t+4 the action at t+3 decides: what PI-SAC's y1 target cannot predict.

    MUJOCO_GL=egl python scripts/last_action_share.py [TASK ...] [--states N] [--seed S]
        [--upright-spread RAD ...]

PI-SAC's forward encoder sees the stack at t and the actions t..t+2; its target y0 is the stack at
t+3, and the forward-smoothing target y1 the stack at t+4, whose last frame also depends on the
action at t+3, which the encoder does not see. For states of a task, this script renders that last
frame twice, after one agent step (the task's action repeat) under two independent uniform random
actions, and prints the share

    share = mean_i |f(s_i, a_i) - f(s_i, a'_i)|^2 / mean_{i != j} |f(s_i, a_i) - f(s_j, a_j)|^2

of the frame's spread across states (the scale at which CatGen tells a batch's targets apart) that
the unknown action alone makes (pixels in 0..255, 84x84, the protocol's camera). For two
independent draws ``E|f - f'|^2`` is twice the variance, so the share is the fraction of the
frame's variance the last action accounts for (about 0: y1 as predictable as y0; 1: y1's last
frame is as unknown as another state's). The same share of the physical state after the step
(``qpos`` and ``qvel``, each dimension in units of its spread across the states) says what the
action changes that a stack of frames shows as motion: a force moves velocities at once and
positions, which the pixels see, only later.

States: by default those a uniform random policy visits (the protocol's initial collection), N
per task, spread over episodes. ``--upright-spread`` adds, for cartpole-swingup, states near the
balanced pole a trained agent holds: pole angle and cart position uniform within +-RAD radians and
+-RAD metres of upright at the centre, velocities normal with standard deviation RAD.

Raw dm_control (``suite.load``, ``physics.render``), not the package's wrappers.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

DEFAULT_TASKS = ("cartpole-swingup", "reacher-easy", "ball_in_cup-catch", "cheetah-run", "walker-walk")


def action_share(frames_a: np.ndarray, frames_b: np.ndarray) -> float:
    """The last action's share of the frames' spread (the formula of the module docstring).

    ``frames_a[i]`` and ``frames_b[i]`` are state ``i``'s frame (or any observation) after two
    independent actions, ``(N, ...)``, ``N >= 2``; the spread across states is over ``frames_a``.

    >>> a = np.array([[[[0]]], [[[10]]], [[[20]]]], dtype=np.uint8)   # 3 states, 1 pixel
    >>> b = a + np.uint8(1)                                           # the other action: +1
    >>> round(action_share(a, b), 6)  # 1 / mean of (10^2, 20^2, 10^2, 10^2, 20^2, 10^2)
    0.005
    """
    if frames_a.shape != frames_b.shape or frames_a.shape[0] < 2:
        raise ValueError(f"expected two (N >= 2, ...) sets, got {frames_a.shape} and {frames_b.shape}")
    a = frames_a.reshape(len(frames_a), -1).astype(np.float64)
    b = frames_b.reshape(len(frames_b), -1).astype(np.float64)
    within = ((a - b) ** 2).sum(1).mean()
    squared = (a**2).sum(1)
    pairs = squared[:, None] + squared[None, :] - 2 * a @ a.T
    n = len(a)
    across = (pairs.sum() - np.trace(pairs)) / (n * (n - 1))
    return float(within / across)


#: One state's next observations under each action: frames (A, 84, 84, 3), ``[qpos, qvel]`` (A, D).
Next = tuple[np.ndarray, np.ndarray]


def step_from(env: Any, state: np.ndarray, actions: list[np.ndarray], action_repeat: int,
              camera_id: int) -> Next:  # fmt: skip
    """From ``state`` (``physics.get_state()``), one agent step under each action, then back.

    Steps the physics as ``Environment.step`` does (the task's ``before_step``, the control
    step's physics substeps, ``after_step``) without the environment's step counter or a reset,
    so the episode's model parameters (reacher's target, for one) stay as they are; afterwards
    the physics is back at ``state``.
    """
    physics = env.physics
    substeps = round(env.control_timestep() / physics.timestep())
    frames, physical = [], []
    for action in actions:
        with physics.reset_context():
            physics.set_state(state)
        for _ in range(action_repeat):
            env.task.before_step(action, physics)
            physics.step(substeps)
            env.task.after_step(physics)
        frames.append(physics.render(84, 84, camera_id=camera_id))
        physical.append(np.concatenate([physics.data.qpos, physics.data.qvel]))
    with physics.reset_context():
        physics.set_state(state)
    return np.stack(frames), np.stack(physical)


def random_policy_next(env: Any, action_repeat: int, camera_id: int, n: int,
                       rng: np.random.Generator) -> list[Next]:  # fmt: skip
    """The next observations under two independent uniform random actions at ``n`` states.

    The states a uniform random policy visits, 8 per episode at random agent steps.
    """
    spec = env.action_spec()
    agent_steps = 1000 // action_repeat - 1
    out: list[Next] = []
    while len(out) < n:
        env.reset()
        keep = set(rng.choice(agent_steps, size=min(8, n - len(out)), replace=False).tolist())
        for step in range(agent_steps):
            if step in keep:
                actions = [rng.uniform(spec.minimum, spec.maximum, spec.shape) for _ in range(2)]
                out.append(step_from(env, env.physics.get_state(), actions, action_repeat, camera_id))
            action = rng.uniform(spec.minimum, spec.maximum, spec.shape)
            for _ in range(action_repeat):
                env.step(action)
    return out


def upright_cartpole_next(env: Any, spread: float, action_repeat: int, camera_id: int, n: int,
                          rng: np.random.Generator) -> list[Next]:  # fmt: skip
    """The next observations under two independent uniform random actions at ``n`` cartpole states.

    The states lie within ``spread`` of the balanced pole at the centre: ``qpos`` (cart position,
    pole angle; 0 upright) uniform in ``+-spread``, ``qvel`` normal with standard deviation
    ``spread``.
    """
    spec = env.action_spec()
    out = []
    for _ in range(n):
        env.reset()
        state = np.concatenate([rng.uniform(-spread, spread, 2), rng.normal(0.0, spread, 2)])
        actions = [rng.uniform(spec.minimum, spec.maximum, spec.shape) for _ in range(2)]
        out.append(step_from(env, state, actions, action_repeat, camera_id))
    return out


def standardized(states_a: np.ndarray, states_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both ``(N, D)`` sets in units of each dimension's std across ``states_a``.

    As the heads' BatchNorm scales each code dimension by its batch std; constant dimensions are
    dropped.

    >>> standardized(np.array([[0.0, 5.0], [2.0, 5.0]]), np.array([[1.0, 5.0], [3.0, 5.0]]))
    (array([[0.],
           [2.]]), array([[1.],
           [3.]]))
    """
    std = states_a.std(0)
    keep = std > 0
    return states_a[:, keep] / std[keep], states_b[:, keep] / std[keep]


def shares(measured: list[Next]) -> tuple[float, float]:
    """The last action's share of the frame's spread and of the standardized physical state's."""
    frames = np.stack([m[0] for m in measured])  # (N, 2, 84, 84, 3)
    physical = np.stack([m[1] for m in measured])  # (N, 2, D)
    return (
        action_share(frames[:, 0], frames[:, 1]),
        action_share(*standardized(physical[:, 0], physical[:, 1])),
    )


def main(argv: list[str] | None = None) -> int:
    """Print the table; exit status 2 for an unknown task or too few states."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tasks", nargs="*", default=list(DEFAULT_TASKS))
    parser.add_argument("--states", type=int, default=64, help="states per row (default 64)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--upright-spread", type=float, nargs="*", default=[0.3, 0.1], metavar="RAD",
                        help="cartpole-swingup rows near upright (default 0.3 0.1; none: no rows)")  # fmt: skip
    args = parser.parse_args(argv)
    if args.states < 2:
        print("last_action_share.py: --states must be at least 2", file=sys.stderr)
        return 2
    from dm_control import suite

    from pisac_bench.tasks import default_camera_id, get_task

    print("| task | action repeat | states | share of the frame's spread | of the physical state's |")
    print("| --- | --- | --- | --- | --- |")
    for task in args.tasks:
        try:
            spec = get_task(task)
        except (KeyError, ValueError) as error:
            print(f"last_action_share.py: {error}", file=sys.stderr)
            return 2
        domain, name = task.split("-", 1)
        env = suite.load(domain, name, task_kwargs={"random": args.seed})
        rng = np.random.default_rng(args.seed)
        camera_id = default_camera_id(domain)
        repeat = spec.action_repeat
        visited = random_policy_next(env, repeat, camera_id, args.states, rng)
        rows = [("a uniform random policy's", visited)]
        if task == "cartpole-swingup":
            rows += [(f"within {s} of upright", upright_cartpole_next(env, s, repeat, camera_id, args.states, rng))
                     for s in args.upright_spread]  # fmt: skip
        for label, measured in rows:
            frame_share, state_share = shares(measured)
            print(f"| {task} | {spec.action_repeat} | {label} | {frame_share:.3f} | {state_share:.3f} |",
                  flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
