"""The evaluations of one run, at each point of its schedule.

``eval_episodes`` deterministic episodes, each reset with its own seed (:mod:`pisac_bench.seeding`),
in worker processes or in this one, and an MP4 of the first episode at the points asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench import seeding
from pisac_bench.agents.checks import checked_act
from pisac_bench.agents.device import torch_threads_while
from pisac_bench.harness.evaluation.episodes import (
    EnvSpec,
    EvalWorkerPool,
    evaluate_sequential,
    make_eval_env,
)
from pisac_bench.harness.evaluation.video import record_episode_video, video_path
from pisac_bench.harness.records.types import EvalEntry
from pisac_bench.harness.run.checkpoint import LoopState
from pisac_bench.harness.run.schedule import EvalSchedule

__all__ = ["EVAL_ACT_TORCH_THREADS", "RunEvaluator", "check_video_points"]

#: torch threads the policy acts with during evaluations (restored after). An action is a batch of
#: one, which gains nothing from more threads, and torch threads that share the cores with rendering
#: workers stall each other (measured in benchmarks/README.md, "Harness": the evaluation). It also makes an evaluation of given weights independent of ``torch_threads`` (a pixel action's
#: last bits depend on the thread count; the trained weights still do).
EVAL_ACT_TORCH_THREADS = 1


def check_video_points(points: Any, schedule: EvalSchedule) -> frozenset[int]:
    """The env steps of the videos, each one an evaluation point of the schedule.

    Raises:
        ValueError: a point is not an evaluation point, or OpenCV is missing.
    """
    points = tuple(int(p) for p in points)
    wrong = [p for p in points if not schedule.is_eval_point(p)]
    if wrong:
        raise ValueError(
            f"video_env_steps {wrong} are not evaluation points of this run "
            f"(every {schedule.eval_every_env_steps} env steps up to {schedule.budget_env_steps})"
        )
    if points:
        try:
            import cv2  # noqa: F401
        except ImportError as error:
            raise ValueError(
                "video_env_steps needs OpenCV: pip install opencv-python-headless (or the [video] extra)"
            ) from error
    return frozenset(points)


class RunEvaluator:
    """Evaluates a run's agent at its schedule's points.

    ``env_spec`` and ``env_factory`` build the evaluation envs (in ``workers`` processes, or one
    here when ``workers`` is 0); ``run_seed`` derives the episodes' seeds; videos go under
    ``run_dir``.
    """

    def __init__(
        self,
        env_spec: EnvSpec,
        env_factory: Callable[..., Any] | None,
        *,
        workers: int,
        episodes: int,
        run_seed: int,
        schedule: EvalSchedule,
        video_env_steps: frozenset[int],
        run_dir: Path,
    ) -> None:
        self.env_spec, self.env_factory = env_spec, env_factory
        self.workers, self.episodes, self.run_seed = workers, episodes, run_seed
        self.schedule, self.video_env_steps, self.run_dir = schedule, video_env_steps, run_dir
        self._pool: EvalWorkerPool | None = None
        self._env: Any = None

    def _local_env(self) -> Any:
        if self._env is None:
            self._env = make_eval_env(self.env_spec, self.env_factory)
        return self._env

    def evaluate(self, agent: Any, action_space: Any, loop: LoopState) -> EvalEntry:
        """One evaluation at ``loop``'s counters; returns its evals.json entry.

        Raises:
            AgentError: the agent's ``act`` broke the contract.
        """
        seeds = [
            seeding.eval_episode_seed(self.run_seed, loop.evals_done, k) for k in range(self.episodes)
        ]

        def policy(obs: np.ndarray) -> np.ndarray:
            return checked_act(agent, obs, explore=False, action_space=action_space)

        with torch_threads_while(EVAL_ACT_TORCH_THREADS):
            if self.workers > 0:
                if self._pool is None:
                    self._pool = EvalWorkerPool(self.env_spec, self.workers, self.env_factory)
                returns = self._pool.evaluate(policy, seeds)
            else:
                returns = evaluate_sequential(self._local_env(), policy, seeds)
            video = self._video(policy, seeds[0], loop.env_steps)
        env_steps = loop.env_steps
        entry: EvalEntry = {
            "env_steps": env_steps,
            "agent_steps": loop.agent_steps,
            "updates": loop.updates,
            "returns": returns,
            "mean_return": float(np.mean(returns)),
            "milestone": env_steps in self.schedule.milestones_env_steps(),
        }
        if video is not None:
            entry["video"], entry["video_return"] = video
        return entry

    def _video(self, policy: Any, seed: int, env_steps: int) -> tuple[str, float] | None:
        """At a video point: the MP4 of an episode from ``seed``; its path (in the run) and return."""
        if env_steps not in self.video_env_steps:
            return None
        path = video_path(self.run_dir, env_steps)
        video_return, _ = record_episode_video(self._local_env(), policy, seed, path)
        return str(path.relative_to(self.run_dir)), video_return

    def close(self) -> None:
        """Stop the workers and close the local env."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        if self._env is not None:
            self._env.close()
            self._env = None
