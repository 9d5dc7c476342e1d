"""Fake environments for the harness tests: the protocol's interface and counts, no MuJoCo physics
or rendering.

``make_fake_env`` is called as ``make_env`` is (``task, *, obs, seed, **overrides``) and resolves the
same settings (``resolve_env_settings``: action repeat, frame stack, off-protocol reasons), so the
harness sees the protocol's episode length (1000 env steps), agent steps and schedule. The dynamics
are a seeded random walk: ``reset(seed=s)`` reseeds the task's ``RandomState`` as dm_control's does,
a reset without a seed continues it, and its state is what ``task_random_state`` returns. Rewards
depend on the state and the action, so a policy's returns depend on what it learned.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
from gymnasium import spaces

from pisac_bench.harness.run.config import RunConfig
from pisac_bench.replay import ReplayBuffer
from pisac_bench.wrappers import resolve_env_settings

EPISODE_ENV_STEPS = 1000
STATE_DIM = 5


class FakeEnv:
    """One fake task: states ``(5,)`` float32, or pixel stacks ``(3 * stack, H, W)`` uint8."""

    def __init__(self, task: str, *, obs: str = "states", seed: int | None = None, **overrides):
        self.settings = resolve_env_settings(task, obs=obs, **overrides)  # type: ignore[arg-type]
        self._random = np.random.RandomState(seed)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        if obs == "pixels":
            s = self.settings
            shape = (3 * s.frame_stack, s.image_height, s.image_width)
            self.observation_space = spaces.Box(0, 255, shape, np.uint8)
        else:
            self.observation_space = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        self._frames: collections.deque[np.ndarray] = collections.deque(maxlen=self.settings.frame_stack)
        self._state = np.zeros(STATE_DIM)
        self._env_steps = EPISODE_ENV_STEPS
        self.resets = 0
        self.closed = False

    # The harness's typed interface (as ProtocolEnv has it).
    def task_random_state(self) -> list:
        name, keys, *rest = self._random.get_state()
        return [name, np.asarray(keys).tolist(), *rest]

    def set_task_random_state(self, state: list) -> None:
        name, keys, *rest = state
        self._random.set_state((name, np.asarray(keys, dtype=np.uint32), *rest))

    def render_view(self, height: int, width: int) -> np.ndarray:
        """A gradient whose offset moves with the state."""
        offset = int(100 * np.tanh(self._state[0]))
        ramp = (np.arange(width)[None, :] + np.arange(height)[:, None] + offset) % 256
        return np.repeat(ramp[:, :, None], 3, axis=2).astype(np.uint8)

    # Gymnasium's.
    def _observe(self) -> np.ndarray:
        if self.settings.obs == "states":
            return self._state.astype(np.float32)
        frame = self.render_view(self.settings.image_height, self.settings.image_width)
        self._frames.append(np.moveaxis(frame, -1, 0))
        while len(self._frames) < self.settings.frame_stack:
            self._frames.appendleft(self._frames[0])
        return np.concatenate(list(self._frames), axis=0)

    def reset(self, *, seed: int | None = None, options=None):
        if seed is not None:
            self._random.seed(seed)
        self._state = self._random.uniform(-1.0, 1.0, STATE_DIM)
        self._env_steps = 0
        self._frames.clear()
        self.resets += 1
        return self._observe(), {"env_steps": 0}

    def step(self, action):
        if self._env_steps >= EPISODE_ENV_STEPS:
            raise RuntimeError("call reset() before step(): the episode has ended")
        action = np.asarray(action, dtype=np.float64)
        assert action.shape == (1,) and -1.0 <= action[0] <= 1.0, action
        repeat = min(self.settings.action_repeat, EPISODE_ENV_STEPS - self._env_steps)
        reward, push = 0.0, 0.1 * float(action[0])
        x0, x1, x2, x3, x4 = self._state.tolist()  # STATE_DIM, unrolled: this runs per env step
        for n0, n1, n2, n3, n4 in self._random.normal(0.0, 0.05, (repeat, STATE_DIM)).tolist():
            x0 = min(3.0, max(-3.0, 0.95 * x0 + push + n0))
            x1 = min(3.0, max(-3.0, 0.95 * x1 + push + n1))
            x2 = min(3.0, max(-3.0, 0.95 * x2 + push + n2))
            x3 = min(3.0, max(-3.0, 0.95 * x3 + push + n3))
            x4 = min(3.0, max(-3.0, 0.95 * x4 + push + n4))
            reward += math.exp(-(x0 * x0 + x1 * x1 + x2 * x2 + x3 * x3 + x4 * x4))
        self._state = np.asarray([x0, x1, x2, x3, x4])
        self._env_steps += repeat
        truncated = self._env_steps >= EPISODE_ENV_STEPS
        return self._observe(), reward, False, truncated, {"env_steps": repeat}

    def close(self) -> None:
        self.closed = True


def make_fake_env(task: str, *, obs: str = "pixels", seed: int | None = None, **overrides) -> FakeEnv:
    """A :class:`FakeEnv`, built as ``make_env`` builds a real one."""
    return FakeEnv(task, obs=obs, seed=seed, **overrides)


def small_pisac(batch_size: int, **config):
    """A PI-SAC for ``(9, 84, 84)`` uint8 stacks and 2-d actions, seed 0, at ``batch_size``."""
    from pisac_bench.agents import PISAC

    return PISAC(
        spaces.Box(0, 255, (9, 84, 84), np.uint8),
        spaces.Box(-1, 1, (2,), np.float32),
        seed=0,
        batch_size=batch_size,
        **config,
    )


def random_pixel_batch(batch_size: int, window_agent_steps: int, seed: int, steps: int = 60):
    """A :class:`~pisac_bench.replay.Batch` of windows from one episode of random ``(9, 84, 84)``
    stacks and 2-d actions (``steps`` agent steps drawn from ``seed``), for agent updates."""
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer((3, 84, 84), np.uint8, 2, 200, frame_stack=3, seed=0)
    buf.add_reset(rng.integers(0, 256, (9, 84, 84), dtype=np.uint8))
    for _ in range(steps):
        frame = rng.integers(0, 256, (9, 84, 84), dtype=np.uint8)
        buf.add_step(rng.uniform(-1, 1, 2), rng.uniform(), False, frame)
    return buf.sample(batch_size, window_agent_steps)


def short_representation_run(agent: str, task: str, **changes):
    """A 1000-env-step run of a Representation PI-SAC agent under the representation protocol on
    the fake envs: 490 random agent steps, then 10 updates at batch 4 (one per agent step), one
    evaluation episode at 0 and 1000 env steps, sequential, on the CPU with one torch thread."""
    base = RunConfig(
        agent,
        task,
        protocol="representation",
        budget_env_steps=1000,
        initial_collect_agent_steps=490,
        updates_per_agent_step=1,
        eval_every_env_steps=1000,
        eval_episodes=1,
        eval_workers=0,
        agent_config={"batch_size": 4},
        device="cpu",
        torch_threads=1,
    )
    return dataclasses.replace(base, **changes)


def small_run_config(**changes) -> RunConfig:
    """A short state-SAC run for the fake envs: cartpole-swingup, seed 3, 4000 env steps (4 episodes),
    250 random agent steps, one update per agent step at batch 32, two sequential evaluation
    episodes every 1000 env steps, a checkpoint every 1000; ``changes`` replace any field."""
    base = RunConfig(
        agent="state-sac",
        task="cartpole-swingup",
        seed=3,
        budget_env_steps=4000,
        initial_collect_agent_steps=250,
        updates_per_agent_step=1,
        eval_episodes=2,
        eval_workers=0,
        checkpoint_every_env_steps=1000,
        agent_config={"batch_size": 32},
        device="cpu",
    )
    return dataclasses.replace(base, **changes)
