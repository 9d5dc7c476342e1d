"""Your own training loop, the protocol's environments and evaluation, and a normal run record.

For code that trains its agent in a loop of its own (vectorised envs allowed) and wants its
results beside PI-SAC's. :class:`OwnLoopRun` gives:

- the protocol's training envs (:meth:`~OwnLoopRun.make_env`, and :meth:`~OwnLoopRun.env_fns` for
  ``gymnasium.vector.SyncVectorEnv`` / ``AsyncVectorEnv``), seeded from the run seed;
- the evaluation schedule (:attr:`~OwnLoopRun.eval_points_env_steps`, :meth:`~OwnLoopRun.is_due`);
- the protocol-exact evaluator (:meth:`~OwnLoopRun.evaluate`): the harness's own, with separate
  evaluation envs, the same per-episode seeds, ``eval_episodes`` deterministic episodes;
- the record writer: ``config.json``, ``evals.json``, ``metrics.jsonl`` (:meth:`~OwnLoopRun.log_metrics`)
  and ``summary.json`` in ``ROOT/AGENT/TASK/seed_N``, written atomically, as ``train`` writes them.

The record is a normal run record: ``pisac-bench report`` draws it and ``leaderboard build`` makes
entries of it, both marked as trained outside the harness, with the code reference given
(``config.json`` ``origin``; a leaderboard run's ``origin``). What pisac-bench did not run it cannot
vouch for: the training loop's settings (collection, update rate, ...) are the user's statement,
recorded as given; ``verify`` refuses such a record (rerun the user's code instead).

Example (``docs/examples/own_loop.py`` is a whole one)::

    with OwnLoopRun("my-agent", "cartpole-swingup", seed=0, root="runs",
                    code="https://github.com/me/my-agent@1a2b3c4", obs="states") as run:
        env = run.make_env()
        ...  # the user's loop; at each env step count where run.is_due(env_steps):
        run.evaluate(policy, env_steps=env_steps, agent_steps=agent_steps, updates=updates)
    # leaving the block finishes the record (failed, with the reason, on an exception)
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import platform
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench import seeding
from pisac_bench.agents.device import torch_threads
from pisac_bench.doctor import compute_info, package_versions
from pisac_bench.harness.evaluation.run_evals import RunEvaluator
from pisac_bench.harness.records.run_lock import own_run_dir
from pisac_bench.harness.records.run_record import RunRecord, RunRecordError
from pisac_bench.harness.records.types import ConfigRecord, EvalEntry, RunSummary
from pisac_bench.harness.run.checkpoint import METRIC_COUNTERS, LoopState
from pisac_bench.harness.run.config import RunConfig, resolve_run
from pisac_bench.harness.run.plan import env_kwargs
from pisac_bench.harness.run.progress import ProgressReporter, progress_mode
from pisac_bench.harness.run.schedule import EvalSchedule, agent_steps_to_env_steps
from pisac_bench.harness.run.setup import summary_record
from pisac_bench.numerics import numerics_record
from pisac_bench.tasks import DEFAULT_PROTOCOL, TASKS, protocol_record
from pisac_bench.validation import did_you_mean, positive_int

__all__ = ["ORIGIN_OWN_LOOP", "OwnLoopRun", "origin_label"]

#: ``config.json`` ``origin.kind`` of a run trained by the user's own loop.
ORIGIN_OWN_LOOP = "own_loop"


def origin_label(origin: Mapping[str, Any] | None) -> str | None:
    """How reports name a run's origin: None for the harness's own runs.

    >>> origin_label({"kind": "own_loop", "code": "https://example.org/x@1"})
    'own loop: https://example.org/x@1'
    >>> origin_label(None) is None
    True
    """
    if not origin:
        return None
    kind = str(origin.get("kind", "")).replace("_", " ")
    code = origin.get("code")
    return f"{kind}: {code}" if code else kind


class _Policy:
    """A user's policy as the evaluator drives an agent: ``act(obs, explore=False)``."""

    def __init__(self, policy: Any) -> None:
        act = getattr(policy, "act", None)
        self._call: Callable[[np.ndarray], Any]
        if callable(act):
            self._call = functools.partial(act, explore=False)
        elif callable(policy):
            self._call = policy
        else:
            raise TypeError(
                f"a policy is a callable obs -> action or an object with act(obs, explore=...), "
                f"got {type(policy).__name__}"
            )

    def act(self, obs: np.ndarray, *, explore: bool) -> Any:
        return self._call(obs)


class OwnLoopRun:
    """One run of a user's training loop under the protocol (see the module docstring).

    Args:
        agent: the agent's name in reports and leaderboards (``my-agent``; not a registered one).
        task: a benchmark task (``cheetah-run``).
        seed: the run seed (training env seeds and evaluation episode seeds derive from it).
        root: runs go to ``root/agent/task/seed_N``.
        code: where the training code is, as precisely as you can: a URL with a commit.
        obs: ``"pixels"`` (``(9, 84, 84)`` uint8 stacks) or ``"states"``.
        budget_env_steps: env steps the loop trains for (the milestones it can reach: 100k, 500k).
        eval_episodes: episodes per evaluation (protocol: 10).
        eval_workers: evaluation worker processes (default: one per core for pixels, none for states).
        agent_config: the agent's options, recorded (one leaderboard row per set of options).
        settings: the loop's own settings, recorded as the user states them (e.g.
            ``{"initial_collect_agent_steps": 1000, "updates_every_agent_steps": 2}``).
        off_protocol_reasons: how the loop departs from the protocol, in the user's words; any
            makes the run off-protocol (kept out of leaderboards, marked in reports).
        protocol: ``pisac`` (the paper's) or a variant of :data:`pisac_bench.tasks.PROTOCOLS`.
        device: what the loop trained on, as the user states it (``"cuda"``, ``"NVIDIA A100"``);
            the record's ``compute`` is the machine that evaluated.
        env_factory: builds the envs as :func:`pisac_bench.wrappers.make_env` does (the default;
            tests pass fakes).
        progress: after each evaluation, a tqdm bar (``"bar"``), a line on stderr (``"lines"``) or
            nothing (``"off"``); default: the bar on a terminal, else lines, as ``train`` reports.

    Raises:
        ValueError: an unknown task or obs kind, a bad count, no code reference.
        RunRecordError: the run directory already holds a record (own loops are not resumed).
    """

    def __init__(
        self,
        agent: str,
        task: str,
        *,
        seed: int = 0,
        root: str | Path = "runs",
        code: str,
        obs: str = "pixels",
        budget_env_steps: int = 100_000,
        eval_episodes: int = 10,
        eval_workers: int | None = None,
        agent_config: Mapping[str, Any] | None = None,
        settings: Mapping[str, Any] | None = None,
        off_protocol_reasons: Sequence[str] = (),
        protocol: str = DEFAULT_PROTOCOL,
        device: str = "not stated",
        env_factory: Callable[..., Any] | None = None,
        progress: bool | str | None = None,
    ) -> None:
        from pisac_bench.wrappers import make_env

        if not isinstance(code, str) or not code.strip():
            raise ValueError(
                "give code=: where the training code is (a URL with its commit), so that the "
                "record says what trained the agent"
            )
        if obs not in ("pixels", "states"):
            raise ValueError(f"obs must be 'pixels' or 'states', got {obs!r}")
        if task not in TASKS:
            raise ValueError(
                f"unknown task {task!r}{did_you_mean(task, TASKS)}. "
                f"Own loops run the benchmark tasks: {', '.join(TASKS)}"
            )
        self.config = RunConfig(
            agent=agent,
            task=task,
            seed=seed,
            budget_env_steps=budget_env_steps,
            eval_episodes=eval_episodes,
            eval_workers=eval_workers,
            agent_config=dict(agent_config or {}),
            protocol=protocol,
        )
        self.obs, self.device = obs, str(device)
        self._make_env: Callable[..., Any] = env_factory or make_env
        self._env_factory = env_factory
        probe = self._env_fn(0)()
        try:
            env_settings, self.action_space = probe.settings, probe.action_space
        finally:
            probe.close()
        self.resolved = resolve_run(
            self.config, obs, env_settings.off_protocol_reasons, env_settings.action_repeat
        )
        self.off_protocol_reasons = [
            *self.resolved.off_protocol_reasons,
            *(f"stated: {reason}" for reason in off_protocol_reasons),
        ]
        self.origin = {
            "kind": ORIGIN_OWN_LOOP,
            "code": code.strip(),
            "settings": dict(settings or {}),
            "stated_off_protocol_reasons": list(off_protocol_reasons),
        }
        self.schedule = EvalSchedule(
            self.resolved.eval_every_env_steps, budget_env_steps, env_settings.action_repeat
        )
        self.run_dir = Path(root) / agent / task / f"seed_{seed}"
        self.record = RunRecord(self.run_dir)
        self._evals: list[EvalEntry] = []
        self._metrics: list[dict[str, Any]] = []
        self._counters = LoopState()
        self._started = time.monotonic()
        self._eval_s = 0.0
        self._closed = False
        self._evaluator: RunEvaluator | None = None
        self._progress_mode = progress_mode(progress)
        self._progress: ProgressReporter | None = None
        self._stack = contextlib.ExitStack()
        if self.record.exists():
            raise RunRecordError(
                f"{self.run_dir} already holds a run record (status {self.record.status()!r}); an "
                "own loop is not resumed by pisac-bench: give another root, or move that record aside"
            )
        self._stack.enter_context(own_run_dir(self.run_dir))
        try:
            self.record.write_config(self._config_record())
            self._write_summary("running")
        except BaseException:
            self._stack.close()
            raise

    @property
    def action_repeat(self) -> int:
        """Env steps per agent step of the task's env."""
        return self.schedule.action_repeat

    # Environments.
    def make_env(self, index: int = 0) -> Any:
        """Training env ``index`` (0, 1, ... for a vector of envs), seeded from the run seed."""
        return self._env_fn(index)()

    def _env_fn(self, index: int) -> Callable[[], Any]:
        return functools.partial(
            self._make_env,
            self.config.task,
            obs=self.obs,
            seed=seeding.train_env_seed(self.config.seed, index),
            protocol=self.config.protocol,
        )

    def env_fns(self, count: int) -> list[Callable[[], Any]]:
        """``count`` picklable env constructors for ``gymnasium.vector.SyncVectorEnv``/``AsyncVectorEnv``.

        With ``count`` envs each vector step is ``count`` agent steps: pick a ``count`` that
        divides the agent steps between evaluation points (:attr:`agent_steps_per_eval`), so that
        the loop lands on every point exactly.
        """
        return [self._env_fn(index) for index in range(positive_int(count, "count"))]

    # The schedule.
    @property
    def eval_points_env_steps(self) -> tuple[int, ...]:
        """Every evaluation point: 0, then every ``eval_every_env_steps`` up to the budget."""
        return tuple(self.schedule.env_steps())

    @property
    def agent_steps_per_eval(self) -> int:
        """Agent steps between two evaluation points (a vector of envs should divide it)."""
        return self.schedule.agent_steps_at(self.schedule.eval_every_env_steps)

    def is_due(self, env_steps: int) -> bool:
        """Whether ``env_steps`` is an evaluation point not evaluated yet."""
        done = {e["env_steps"] for e in self._evals}
        return self.schedule.is_eval_point(env_steps) and env_steps not in done

    # Evaluation and metrics.
    def evaluate(self, policy: Any, *, env_steps: int, agent_steps: int, updates: int) -> float:
        """Evaluate ``policy`` at evaluation point ``env_steps``; returns the mean return.

        ``policy`` is a callable ``obs -> action`` (deterministic) or an object with
        ``act(obs, explore=False)``. The episodes are the harness's: separate envs, the point's
        episode seeds, ``eval_episodes`` of them; the entry goes to ``evals.json`` at once.

        Raises:
            ValueError: ``env_steps`` is not the next evaluation point, or the counters disagree
                with the action repeat.
            AgentError: the policy's action is malformed (shape, NaN, bounds).
        """
        self._check_open()
        expected = self.eval_points_env_steps[len(self._evals)] if self._due_left() else None
        if env_steps != expected:
            raise ValueError(
                f"evaluate at {env_steps} env steps, but the next evaluation point is {expected} "
                f"(every {self.schedule.eval_every_env_steps} env steps from 0 to "
                f"{self.config.budget_env_steps}); with a vector of N envs, N must divide "
                f"{self.agent_steps_per_eval} agent steps"
            )
        if agent_steps_to_env_steps(agent_steps, self.action_repeat) != env_steps:
            raise ValueError(
                f"agent_steps {agent_steps} x action repeat {self.action_repeat} is not env_steps "
                f"{env_steps}: count env steps as agent steps x action repeat"
            )
        if self._evaluator is None:
            self._evaluator = RunEvaluator(
                (self.config.task, self.obs, env_kwargs(self.config)),
                self._env_factory,
                workers=self.resolved.eval_workers,
                episodes=self.config.eval_episodes,
                run_seed=self.config.seed,
                schedule=self.schedule,
                video_env_steps=frozenset(),
                run_dir=self.run_dir,
            )
        self._count(env_steps=env_steps, agent_steps=agent_steps, updates=updates)
        self._counters.evals_done = len(self._evals)
        started = time.perf_counter()
        entry = self._evaluator.evaluate(_Policy(policy), self.action_space, self._counters)
        self._eval_s += time.perf_counter() - started
        self._evals.append(entry)
        self.record.write_evals(self._evals)
        self._write_summary("running")
        self._report(env_steps, entry["mean_return"])
        return entry["mean_return"]

    def log_metrics(
        self, metrics: Mapping[str, float], *, env_steps: int, agent_steps: int, updates: int
    ) -> None:
        """One line of training metrics (names to finite floats) at these counters, to ``metrics.jsonl``."""
        self._check_open()
        line: dict[str, Any] = {}
        for name, value in metrics.items():
            number = float(value)
            if not math.isfinite(number):
                raise ValueError(f"metric {name} is {number} at {updates} updates: not finite")
            line[str(name)] = number
        self._count(env_steps=env_steps, agent_steps=agent_steps, updates=updates)
        self._metrics.append({**line, **{k: getattr(self._counters, k) for k in METRIC_COUNTERS}})
        self.record.write_metrics(self._metrics)

    # The end.
    def finish(self) -> RunSummary:
        """Mark the record finished; refused while an evaluation point up to the budget is missing."""
        self._check_open()
        if self._due_left():
            missing = self.eval_points_env_steps[len(self._evals)]
            raise ValueError(
                f"the run has evaluations up to {self._evals[-1]['env_steps'] if self._evals else None} "
                f"env steps; the next point, {missing}, and the rest up to the budget "
                f"{self.config.budget_env_steps} are missing: evaluate them, or end the run with "
                "fail(reason)"
            )
        summary = self._write_summary("finished")
        self.close()
        return summary

    def fail(self, reason: str) -> RunSummary:
        """Mark the record failed, with ``reason``."""
        self._check_open()
        summary = self._write_summary("failed", reason)
        self.close()
        return summary

    def close(self) -> None:
        """Stop the evaluation workers and release the run directory (the record stays as written)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._progress is not None:
                self._progress.close()
            if self._evaluator is not None:
                self._evaluator.close()
        finally:
            self._stack.close()

    def __enter__(self) -> OwnLoopRun:
        return self

    def __exit__(self, kind: Any, error: Any, tb: Any) -> None:
        if self._closed:
            return
        if error is None:
            self.finish()
            return
        with contextlib.suppress(OSError):
            self.record.write_traceback("".join(traceback.format_exception(error)))
        self.fail(f"the loop raised {type(error).__name__}: {error}")

    # Internals.
    def _report(self, env_steps: int, mean_return: float) -> None:
        if self._progress is None:
            name = f"{self.config.agent} {self.config.task} seed {self.config.seed}"
            budget = self.config.budget_env_steps
            self._progress = ProgressReporter(self._progress_mode, name, budget, 0)
        self._progress.evaluated(env_steps, mean_return, None, None)

    def _due_left(self) -> bool:
        return len(self._evals) < len(self.eval_points_env_steps)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"the run {self.run_dir} is closed (finished or failed)")

    def _count(self, *, env_steps: int, agent_steps: int, updates: int) -> None:
        for name, value in (
            ("env_steps", env_steps),
            ("agent_steps", agent_steps),
            ("updates", updates),
        ):
            value = positive_int(value, name, minimum=0)
            if value < getattr(self._counters, name):
                raise ValueError(
                    f"{name} went back from {getattr(self._counters, name)} to {value}: counters only grow"
                )
            setattr(self._counters, name, value)

    def _config_record(self) -> ConfigRecord:
        config, resolved = self.config, self.resolved
        identity = {
            **config.identity(),
            "origin": {"kind": ORIGIN_OWN_LOOP, "code": self.origin["code"]},
        }
        return {
            "identity": identity,
            "config": dataclasses.asdict(config),
            "resolved": {
                "obs_kind": self.obs,
                "action_repeat": resolved.action_repeat,
                "eval_every_env_steps": resolved.eval_every_env_steps,
                "eval_episodes": config.eval_episodes,
                "eval_workers": resolved.eval_workers,
                "milestones_env_steps": list(self.schedule.milestones_env_steps()),
            },
            "origin": self.origin,
            "agent_class": str(self.origin["code"]),
            "protocol": protocol_record(config.protocol),
            "off_protocol_reasons": self.off_protocol_reasons,
            "versions": package_versions(),
            "device": self.device,
            "compute": compute_info("cpu"),
            "torch_threads": torch_threads(),
            "numerics": numerics_record("fast"),
            "machine": {"platform": platform.platform(), "processor": platform.processor()},
        }

    def _write_summary(self, status: str, reason: str | None = None) -> RunSummary:
        timing = {
            "wall_s_this_session": time.monotonic() - self._started,
            "train_agent_steps_per_s_this_session": None,  # the loop's own
            "eval_wall_s_this_session": self._eval_s,
        }
        off_protocol = bool(self.off_protocol_reasons)
        summary = summary_record(
            self.config, self._counters, self._evals, off_protocol, timing, status, reason
        )
        self.record.write_summary(summary)
        return summary
