"""How much of the frame at t+4 the action at t+3 decides: what PI-SAC's y1 target cannot predict.

    MUJOCO_GL=egl python scripts/last_action_share.py [TASK ...] [--states N] [--seed S]
        [--upright-spread RAD ...] [--replay RUN_DIR --replay-env-steps N ...]

PI-SAC's forward encoder sees the stack at t and the actions t..t+2; its target y0 is the stack at
t+3, and the forward-smoothing target y1 the stack at t+4, whose last frame also depends on the
action at t+3, which the encoder does not see. For states of a task, this script renders that last
frame twice, after one agent step (the task's action repeat) under two independent uniform random
actions, and prints the share

    share = mean_i |f(s_i, a_i) - f(s_i, a'_i)|^2 / mean_{i != j} |f(s_i, a_i) - f(s_j, a_j)|^2

of the frame's spread across states that the unknown action alone makes (pixels in 0..255, 84x84,
the protocol's camera). For two independent draws ``E|f - f'|^2`` is twice the variance, so the
share is the fraction of the frame's variance the last action accounts for (about 0: y1 as
predictable as y0; 1: y1's last frame is as unknown as another state's). The mean is dominated by
the pairs of states furthest apart; CatGen, though, must tell each target from its nearest
neighbours in the batch, so the script also prints the *confusable* fraction: the states whose
frame under the other action lies further from their own than the nearest other state's frame in
the batch does (:func:`confusable_fraction`; with ``N`` = 256 states, PI-SAC's batch). Both also for
the physical state after the step (``qpos`` and ``qvel``, each dimension in units of its spread
across the states, as the heads' BatchNorm scales each code dimension): what the action changes
that a stack of frames shows as motion (a force moves velocities at once and positions, which the
pixels see, only later).

States: by default those a uniform random policy visits (the protocol's initial collection), N
per task, spread over episodes. ``--upright-spread`` adds, for cartpole-swingup, states near the
balanced pole a trained agent holds: pole angle and cart position uniform within +-RAD radians and
+-RAD metres of upright at the centre, velocities normal with standard deviation RAD.
``--replay RUN_DIR`` adds, for cartpole-swingup, the states a trained agent's replay held: RUN_DIR
is a state-sac run of cartpole-swingup with its checkpoint (``pisac-bench train --agent state-sac
--task cartpole-swingup``), and each ``--replay-env-steps N`` row draws its states uniformly from
the replay's first N env steps, as a batch drawn at N env steps would (the physical state is
rebuilt from each observation, and checked against it).

Raw dm_control (``suite.load``, ``physics.render``), not the package's wrappers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_TASKS = ("cartpole-swingup", "reacher-easy", "ball_in_cup-catch", "cheetah-run", "walker-walk")


def _within_and_pairs(frames_a: np.ndarray, frames_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``|a_i - b_i|^2`` ``(N,)`` and ``|a_i - a_j|^2`` ``(N, N)`` of two ``(N >= 2, ...)`` sets."""
    if frames_a.shape != frames_b.shape or frames_a.shape[0] < 2:
        raise ValueError(f"expected two (N >= 2, ...) sets, got {frames_a.shape} and {frames_b.shape}")
    a = frames_a.reshape(len(frames_a), -1).astype(np.float64)
    b = frames_b.reshape(len(frames_b), -1).astype(np.float64)
    squared = (a**2).sum(1)
    return ((a - b) ** 2).sum(1), squared[:, None] + squared[None, :] - 2 * a @ a.T


def action_share(frames_a: np.ndarray, frames_b: np.ndarray) -> float:
    """The last action's share of the frames' spread (the formula of the module docstring).

    ``frames_a[i]`` and ``frames_b[i]`` are state ``i``'s frame (or any observation) after two
    independent actions, ``(N, ...)``, ``N >= 2``; the spread across states is over ``frames_a``.

    >>> a = np.array([[[[0]]], [[[10]]], [[[20]]]], dtype=np.uint8)   # 3 states, 1 pixel
    >>> b = a + np.uint8(1)                                           # the other action: +1
    >>> round(action_share(a, b), 6)  # 1 / mean of (10^2, 20^2, 10^2, 10^2, 20^2, 10^2)
    0.005
    """
    within, pairs = _within_and_pairs(frames_a, frames_b)
    n = len(pairs)
    across = (pairs.sum() - np.trace(pairs)) / (n * (n - 1))
    return float(within.mean() / across)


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


def confusable_fraction(frames_a: np.ndarray, frames_b: np.ndarray) -> float:
    """The fraction of states whose other action moves them further than their nearest neighbour.

    State ``i`` counts when ``|a_i - b_i| > min over j != i of |a_i - a_j|``: the action at t+3 alone
    moves its next observation further than another state of the same batch lies, so that a
    code resolving the batch's states cannot tell its y1 from a neighbour's. ``(N, ...)`` each,
    ``N >= 2``.

    >>> a = np.array([[0.0], [1.0], [5.0]])
    >>> confusable_fraction(a, a + np.array([[0.5], [2.0], [0.0]]))  # only the second: 2 > 1
    0.3333333333333333
    """
    within, pairs = _within_and_pairs(frames_a, frames_b)
    np.fill_diagonal(pairs, np.inf)
    return float((within > pairs.min(1)).mean())


def random_actions(env: Any, rng: np.random.Generator) -> list[np.ndarray]:
    """Two independent uniform random actions of ``env``'s action spec."""
    spec = env.action_spec()
    return [rng.uniform(spec.minimum, spec.maximum, spec.shape) for _ in range(2)]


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
                actions = random_actions(env, rng)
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
    out = []
    for _ in range(n):
        env.reset()
        state = np.concatenate([rng.uniform(-spread, spread, 2), rng.normal(0.0, spread, 2)])
        out.append(step_from(env, state, random_actions(env, rng), action_repeat, camera_id))
    return out


def cartpole_replay_states(env: Any, run_dir: Path, up_to_env_steps: int, action_repeat: int, n: int,
                           rng: np.random.Generator) -> list[np.ndarray]:  # fmt: skip
    """``n`` physics states ``[qpos, qvel]`` drawn from a cartpole replay up to some env steps.

    Uniformly from the slots of a state-sac cartpole-swingup run's replay (its checkpoint,
    ``RUN_DIR/checkpoint``) whose observation came at most ``up_to_env_steps`` env steps into the
    run. A slot's observation is ``[cart position, cos, sin of the pole angle, cart velocity, pole
    angular velocity]``; each rebuilt state is checked against it (``env``'s task observes it).

    Raises:
        ValueError: no checkpoint, not a cartpole state replay, or no slot that early.
    """
    from pisac_bench.harness.run.checkpoint import CheckpointError, load_checkpoint

    try:
        state, observations = load_checkpoint(run_dir / "checkpoint")
    except CheckpointError as error:
        raise ValueError(str(error)) from error
    if observations.ndim != 2 or observations.shape[1] != 5:
        raise ValueError(
            f"{run_dir} is not a state-sac cartpole-swingup run (observations {observations.shape})"
        )
    has_action = np.asarray(state["replay"]["has_action"])[: len(observations)]
    # A slot's has_action: an action was taken at its observation; the env steps before it:
    env_steps = (np.cumsum(has_action) - has_action) * action_repeat
    slots = np.flatnonzero(env_steps <= up_to_env_steps)
    if len(slots) < n:
        raise ValueError(
            f"{run_dir}'s replay has {len(slots)} slots up to {up_to_env_steps} env steps, not {n}"
        )
    chosen = observations[rng.choice(slots, size=n, replace=False)].astype(np.float64)
    states = []
    for observation in chosen:
        state = np.array([observation[0], np.arctan2(observation[2], observation[1]), *observation[3:]])
        with env.physics.reset_context():
            env.physics.set_state(state)
        seen = np.concatenate([np.ravel(v) for v in env.task.get_observation(env.physics).values()])
        if not np.allclose(seen, observation, atol=1e-5):
            raise ValueError(f"the rebuilt state {state} is observed as {seen}, not {observation}")
        states.append(state)
    return states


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


def shares(measured: list[Next]) -> tuple[float, float, float, float]:
    """The last action's shares and confusable fractions of the frames and the physical states.

    In this order: the share of the frame's spread, of the standardized physical state's
    (:func:`action_share`), and the confusable fractions (:func:`confusable_fraction`) of the frames
    and the standardized states.
    """
    frames = np.stack([m[0] for m in measured])  # (N, 2, 84, 84, 3)
    physical = standardized(*np.stack([m[1] for m in measured]).transpose(1, 0, 2))  # 2 x (N, D)
    return (
        action_share(frames[:, 0], frames[:, 1]),
        action_share(*physical),
        confusable_fraction(frames[:, 0], frames[:, 1]),
        confusable_fraction(*physical),
    )


def main(argv: list[str] | None = None) -> int:
    """Print the table; exit status 2 for an unknown task or too few states."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tasks", nargs="*", default=list(DEFAULT_TASKS))
    parser.add_argument(
        "--states", type=int, default=256, help="states per row (default 256, the batch)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--upright-spread", type=float, nargs="*", default=[0.3, 0.1], metavar="RAD",
                        help="cartpole-swingup rows near upright (default 0.3 0.1; none: no rows)")  # fmt: skip
    parser.add_argument("--replay", type=Path, metavar="RUN_DIR",
                        help="a state-sac cartpole-swingup run with its checkpoint: rows of its replay")  # fmt: skip
    parser.add_argument("--replay-env-steps", type=int, nargs="+", default=[25_000, 50_000, 75_000, 100_000],
                        metavar="N", help="one replay row per N: the replay's first N env steps")  # fmt: skip
    args = parser.parse_args(argv)
    if args.states < 2:
        print("last_action_share.py: --states must be at least 2", file=sys.stderr)
        return 2
    from dm_control import suite

    from pisac_bench.tasks import default_camera_id, get_task

    print("| task | action repeat | states | share of the frame's spread | of the physical state's "
          "| confusable frames | confusable states |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- |")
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
            for up_to in args.replay_env_steps if args.replay else []:
                try:
                    states = cartpole_replay_states(env, args.replay, up_to, repeat, args.states, rng)
                except ValueError as error:
                    print(f"last_action_share.py: {error}", file=sys.stderr)
                    return 2
                measured = [
                    step_from(env, state, random_actions(env, rng), repeat, camera_id)
                    for state in states
                ]
                rows.append((f"its replay's first {up_to:,} env steps", measured))
        for label, measured in rows:
            cells = " | ".join(f"{value:.3f}" for value in shares(measured))
            print(f"| {task} | {spec.action_repeat} | {label} | {cells} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
