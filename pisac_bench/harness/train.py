"""The train loop: collect, pre-train, train, evaluate on the schedule, checkpoint, record.

Per run (units in the names):
1. evaluate at env step 0;
2. ``initial_collect_agent_steps`` agent steps with uniform random actions (their env steps count
   toward the budget), then the agent's pre-training (PI-SAC: the task's CEB steps; no env steps);
3. then per agent step: act (explore) -> env step -> store -> ``updates_per_agent_step`` updates;
4. after any agent step that reaches an evaluation point: ``eval_episodes`` deterministic episodes
   on separate environments with their own seeds (:mod:`pisac_bench.seeding`);
5. at the first episode end after every ``checkpoint_every_env_steps`` (and at the end): a
   checkpoint, from which a killed run continues exactly (CPU, fixed seed).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import platform
import sys
import time
import traceback
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench import seeding
from pisac_bench.agents.checks import AgentError, checked_act, checked_update, metrics_to_floats
from pisac_bench.agents.device import tune_cpu_allocator
from pisac_bench.agents.registry import resolve_agent_class
from pisac_bench.agents.smoke import make_replay_for
from pisac_bench.harness.checkpoint import (
    CheckpointError,
    has_checkpoint,
    load_checkpoint,
    save_checkpoint,
    state_sha256,
)
from pisac_bench.harness.config import ResolvedRun, RunConfig, resolve_run
from pisac_bench.harness.evaluation import EvalWorkerPool, evaluate_sequential
from pisac_bench.harness.records import RunRecord, RunRecordError
from pisac_bench.harness.schedule import EvalSchedule
from pisac_bench.harness.video import record_episode_video, video_path
from pisac_bench.tasks import PROTOCOL_VERSION, protocol_hash

__all__ = ["PROGRESS_MODES", "TrainingFailed", "progress_line", "train"]

PROGRESS_MODES = ("auto", "bar", "lines", "off")
"""How a run reports progress: ``bar`` a tqdm bar; ``lines`` one line per evaluation on stderr
(for log files and sweeps); ``off`` nothing; ``auto`` the bar on a terminal, else lines."""


class TrainingFailed(RuntimeError):
    """The run ended as failed; the reason is in the message and in its summary.json."""


@dataclass
class LoopState:
    """Counters of the loop (all restored from a checkpoint)."""

    agent_steps: int = 0
    env_steps: int = 0
    updates: int = 0
    pretrain_updates: int = 0
    episodes: int = 0
    evals_done: int = 0
    next_checkpoint_env_steps: int = 0


def package_versions() -> dict[str, str]:
    """Versions of the packages that produce the numbers."""
    out = {"python": platform.python_version()}
    for name in ("pisac-bench", "torch", "numpy", "gymnasium", "dm-control", "mujoco"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def progress_mode(progress: bool | str | None) -> str:
    """The mode ``bar``, ``lines`` or ``off`` of a run.

    ``progress`` is a :data:`PROGRESS_MODES` name, or True (bar), False (off), None (auto).
    """
    if progress is None or progress == "auto":
        return "bar" if sys.stderr.isatty() else "lines"
    if progress is True or progress is False:
        return "bar" if progress else "off"
    if progress not in PROGRESS_MODES:
        raise ValueError(f"progress must be one of {PROGRESS_MODES} (or a bool), got {progress!r}")
    return str(progress)


def progress_line(
    name: str,
    env_steps: int,
    budget_env_steps: int,
    mean_return: float,
    train_agent_steps_per_s: float | None,
    left_s: float | None,
) -> str:
    """One progress line of a run, written after each evaluation.

    >>> progress_line("sac cartpole-swingup seed 0", 20000, 100000, 412.34, 31.25, 2600.0)
    'sac cartpole-swingup seed 0: 20,000/100,000 env steps (20%), eval return 412.3, 31.2 training agent steps/s, about 43 min left'
    """
    share = 100.0 * env_steps / budget_env_steps if budget_env_steps else 100.0
    line = f"{name}: {env_steps:,}/{budget_env_steps:,} env steps ({share:.0f}%), eval return {mean_return:.1f}"
    if train_agent_steps_per_s:
        line += f", {train_agent_steps_per_s:.1f} training agent steps/s"
    if left_s is not None:
        line += f", about {left_s / 60.0:.0f} min left"
    return line


def wall_limit_reached(
    elapsed_s: float, recent_episode_wall_s: Iterable[float], limit_s: float | None
) -> bool:
    """Whether a run at an episode end stops for its wall-time limit.

    It stops when the next episode, estimated as the longest of the recent ones (an evaluation
    or a checkpoint falls in some episodes only), would end past the limit, so the run ends
    within it instead of up to one episode after it. At least one episode runs per invocation.

    >>> wall_limit_reached(3000.0, [500.0, 700.0], 3600.0)  # 3000 + 700 > 3600
    True
    >>> wall_limit_reached(2800.0, [500.0, 700.0], 3600.0)
    False
    >>> wall_limit_reached(10.0, [], None)
    False
    """
    if limit_s is None:
        return False
    return elapsed_s + max(recent_episode_wall_s, default=0.0) > limit_s


def _torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def _diff(saved: dict[str, Any], wanted: dict[str, Any]) -> list[str]:
    keys = sorted(set(saved) | set(wanted))
    return [
        f"{k}: directory has {saved.get(k)!r}, asked {wanted.get(k)!r}"
        for k in keys
        if saved.get(k) != wanted.get(k)
    ]


def _check_video_points(points: Any, schedule: EvalSchedule) -> frozenset[int]:
    """The env steps of the videos, each one an evaluation point of the schedule."""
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


class _Run:
    """One run's objects and the loop over them."""

    def __init__(self, config: RunConfig, run_dir: Path, progress: str) -> None:
        from pisac_bench.wrappers import make_env

        self.config, self.record, self.progress = config, RunRecord(run_dir), progress
        self.agent_cls = resolve_agent_class(config.agent)
        obs_kind: Any = getattr(self.agent_cls, "obs_kind", "pixels")
        self.env = make_env(
            config.task, obs=obs_kind, seed=seeding.train_env_seed(config.seed), **config.env_overrides
        )
        settings = self.env.unwrapped.settings  # type: ignore[attr-defined]
        self.run = resolve_run(config, obs_kind, settings.off_protocol_reasons, settings.action_repeat)
        self.task_random: Any = self.env.unwrapped.dm_env.task.random  # type: ignore[attr-defined]
        self.schedule = EvalSchedule(
            self.run.eval_every_env_steps, config.budget_env_steps, settings.action_repeat
        )
        self.eval_env_spec = (config.task, obs_kind, dict(config.env_overrides))
        self.video_env_steps = _check_video_points(config.video_env_steps, self.schedule)
        try:
            self.agent = self.agent_cls(  # type: ignore[call-arg]
                self.env.observation_space,
                self.env.action_space,
                seed=seeding.agent_seed(config.seed),
                device=config.device,
                **config.agent_config,
            )
        except (TypeError, ValueError):
            raise
        except Exception as error:
            raise AgentError(
                f"constructing agent {config.agent!r} raised {type(error).__name__}: {error}"
            ) from error
        self.window = int(getattr(self.agent, "window_agent_steps", 2))
        self.batch_size = int(getattr(self.agent, "batch_size", 256))
        asked = int(self.agent.pretrain_updates(self.run.spec))
        if config.pretrain_updates is not None:
            if config.pretrain_updates != asked:
                self.run = dataclasses.replace(
                    self.run,
                    off_protocol_reasons=self.run.off_protocol_reasons
                    + (f"pretrain_updates {config.pretrain_updates} != agent's {asked}",),
                )
        self.buffer = make_replay_for(
            self.env, config.replay_capacity, seed=seeding.agent_seed(config.seed) + 1
        )
        self.action_rng = np.random.default_rng(seeding.train_env_seed(config.seed) + 1)
        self.state = LoopState(next_checkpoint_env_steps=config.checkpoint_every_env_steps)
        self.evals: list[dict[str, Any]] = []
        self.metric_lines: list[dict[str, Any]] = []
        self.pending_metrics: list[Any] = []
        self.pool: EvalWorkerPool | None = None
        self.eval_env: Any = None
        self.writer: Any = None
        self.last_eval_return = math.nan
        self.started = time.time()
        self.stopped_reason: str | None = None
        self.last_saved_env_steps = -1
        # This session's wall time of the training agent steps (act, env step, store, updates;
        # after the collection) and of the evaluations.
        self.timing = {"train_agent_steps": 0, "train_wall_s": 0.0, "eval_wall_s": 0.0, "evals": 0}

    # ---------------------------------------------------------------- record
    def config_record(self) -> dict[str, Any]:
        run: ResolvedRun = self.run
        return {
            "identity": self.config.identity(),
            "config": dataclasses.asdict(self.config),
            "resolved": {
                "obs_kind": run.obs_kind,
                "action_repeat": run.action_repeat,
                "initial_collect_agent_steps": run.initial_collect_agent_steps,
                "updates_per_agent_step": run.updates_per_agent_step,
                "eval_every_env_steps": run.eval_every_env_steps,
                "eval_episodes": self.config.eval_episodes,
                "eval_workers": run.eval_workers,
                "pretrain_updates": self.pretrain_total(),
                "batch_size": self.batch_size,
                "window_agent_steps": self.window,
                "milestones_env_steps": list(self.schedule.milestones_env_steps()),
            },
            "agent_class": f"{self.agent_cls.__module__}:{self.agent_cls.__qualname__}",
            "protocol": {"version": PROTOCOL_VERSION, "hash": protocol_hash()},
            "off_protocol_reasons": list(run.off_protocol_reasons),
            "versions": package_versions(),
            "device": str(getattr(self.agent, "device", self.config.device or "cpu")),
            "dtype": "bf16" if self.config.agent_config.get("bf16") else "fp32",
            "torch_threads": _torch_threads(),
            "machine": {"platform": platform.platform(), "processor": platform.processor()},
        }

    def summary(self, status: str, reason: str | None = None) -> dict[str, Any]:
        milestones = {str(e["env_steps"]): e["mean_return"] for e in self.evals if e["milestone"]}
        return {
            "status": status,
            "reason": reason,
            "agent": self.config.agent,
            "task": self.config.task,
            "seed": self.config.seed,
            "budget_env_steps": self.config.budget_env_steps,
            "env_steps": self.state.env_steps,
            "agent_steps": self.state.agent_steps,
            "updates": self.state.updates,
            "evals": len(self.evals),
            "last_eval_mean_return": self.evals[-1]["mean_return"] if self.evals else None,
            "milestones": milestones,
            "off_protocol": bool(self.run.off_protocol_reasons),
            "wall_s_this_session": time.time() - self.started,
            "train_agent_steps_per_s_this_session": (
                self.timing["train_agent_steps"] / self.timing["train_wall_s"]
                if self.timing["train_wall_s"] > 0
                else None
            ),
            "eval_wall_s_this_session": self.timing["eval_wall_s"],
        }

    # ------------------------------------------------------------ checkpoints
    def save(self) -> None:
        self.flush_metrics()
        self.last_saved_env_steps = self.state.env_steps
        task_random = self.task_random.get_state()
        state = {
            "loop": dataclasses.asdict(self.state),
            "agent": self.agent.state_dict(),
            "replay": self.buffer.state_arrays(),
            "task_random": [task_random[0], task_random[1].tolist(), *task_random[2:]],
            "action_rng": self.action_rng.bit_generator.state,
        }
        save_checkpoint(self.record.checkpoint_dir, state, self.buffer.stored_frames)
        self.record.write_evals(self.evals)
        self.record.write_metrics(self.metric_lines)
        self.record.write_summary(self.summary("running"))

    def restore(self) -> None:
        state, frames = load_checkpoint(self.record.checkpoint_dir)
        self.state = LoopState(**state["loop"])
        try:
            self.agent.load_state_dict(state["agent"])
        except Exception as error:
            raise CheckpointError(
                f"the agent cannot load the checkpoint's state ({type(error).__name__}: {error})"
            ) from error
        replay = {k: (v.numpy() if hasattr(v, "numpy") else v) for k, v in state["replay"].items()}
        self.buffer.load_state(replay, frames)
        name, keys, *rest = state["task_random"]
        self.task_random.set_state((name, np.asarray(keys, dtype=np.uint32), *rest))
        self.action_rng.bit_generator.state = state["action_rng"]
        self.evals = [e for e in self.record.evals() if e["env_steps"] <= self.state.env_steps]
        self.metric_lines = [m for m in self.record.metrics() if m["updates"] <= self.state.updates]
        if self.evals:
            self.last_eval_return = self.evals[-1]["mean_return"]

    # ------------------------------------------------------------- pieces
    def pretrain_total(self) -> int:
        """Pre-training steps of this run: the config's override, else what the agent asks."""
        if self.config.pretrain_updates is not None:
            return int(self.config.pretrain_updates)
        return int(self.agent.pretrain_updates(self.run.spec))

    def flush_metrics(self) -> None:
        if not self.pending_metrics:
            return
        keys = sorted({k for m in self.pending_metrics for k in m})
        rows = [metrics_to_floats(m) for m in self.pending_metrics]
        means = {k: float(np.mean([r[k] for r in rows if k in r])) for k in keys}
        bad = {k: v for k, v in means.items() if not math.isfinite(v)}
        if bad:
            raise AgentError(
                f"{self.config.agent} gave non-finite training metrics {bad} "
                f"by update {self.state.updates}"
            )
        line = {
            "updates": self.state.updates,
            "pretrain_updates": self.state.pretrain_updates,
            "agent_steps": self.state.agent_steps,
            "env_steps": self.state.env_steps,
            **means,
        }
        self.metric_lines.append(line)
        self.pending_metrics = []
        if self.writer is not None:
            for key, value in means.items():
                self.writer.add_scalar(key, value, self.state.env_steps)

    def update(self, pretrain: bool) -> None:
        batch = self.buffer.sample(
            self.batch_size, self.window, device=getattr(self.agent, "device", "cpu")
        )
        metrics = checked_update(self.agent, batch, pretrain=pretrain, read=False)
        if pretrain:
            self.state.pretrain_updates += 1
        else:
            self.state.updates += 1
        self.pending_metrics.append(metrics)
        if len(self.pending_metrics) >= self.config.metrics_every_updates:
            self.flush_metrics()

    def main_eval_env(self) -> Any:
        """The evaluation env in this process (sequential evaluation, videos)."""
        if self.eval_env is None:
            from pisac_bench.wrappers import make_env

            task, obs_kind, overrides = self.eval_env_spec
            self.eval_env = make_env(task, obs=obs_kind, **overrides)  # type: ignore[arg-type]
        return self.eval_env

    def evaluate(self) -> None:
        started = time.perf_counter()
        try:
            self._evaluate()
        finally:
            self.timing["eval_wall_s"] += time.perf_counter() - started
            self.timing["evals"] += 1
        if self.progress == "lines":  # before the record, so a line exists for each evaluation saved
            print(self.progress_line(), file=sys.stderr, flush=True)
        self.record.write_evals(self.evals)
        if self.writer is not None:
            self.writer.add_scalar("eval/mean_return", self.last_eval_return, self.state.env_steps)

    def progress_line(self) -> str:
        """:func:`progress_line` of the run now.

        The time left is estimated from this session's training rate and evaluation time.
        """
        budget, env_steps = self.config.budget_env_steps, self.state.env_steps
        timing = self.timing
        rate = timing["train_agent_steps"] / timing["train_wall_s"] if timing["train_wall_s"] else None
        left_s = None
        if rate:
            left_agent_steps = self.schedule.agent_steps_at(budget) - self.state.agent_steps
            left_evals = sum(1 for e in self.schedule.env_steps() if e > env_steps)
            left_s = left_agent_steps / rate + left_evals * timing["eval_wall_s"] / timing["evals"]
        name = f"{self.config.agent} {self.config.task} seed {self.config.seed}"
        return progress_line(name, env_steps, budget, self.last_eval_return, rate, left_s)

    def _evaluate(self) -> None:
        seeds = [
            seeding.eval_episode_seed(self.config.seed, self.state.evals_done, k)
            for k in range(self.config.eval_episodes)
        ]
        space: Any = self.env.action_space

        def policy(obs: np.ndarray) -> np.ndarray:
            return checked_act(self.agent, obs, explore=False, action_space=space)

        if self.run.eval_workers > 0:
            if self.pool is None:
                self.pool = EvalWorkerPool(self.eval_env_spec, self.run.eval_workers)
            returns = self.pool.evaluate(policy, seeds)
        else:
            returns = evaluate_sequential(self.main_eval_env(), policy, seeds)
        env_steps = self.state.env_steps
        entry: dict[str, Any] = {
            "env_steps": env_steps,
            "agent_steps": self.state.agent_steps,
            "updates": self.state.updates,
            "returns": returns,
            "mean_return": float(np.mean(returns)),
            "milestone": env_steps in self.schedule.milestones_env_steps(),
        }
        if env_steps in self.video_env_steps:
            path = video_path(self.record.dir, env_steps)
            video_return, _ = record_episode_video(self.main_eval_env(), policy, seeds[0], path)
            entry["video"] = str(path.relative_to(self.record.dir))
            entry["video_return"] = video_return
        self.evals.append(entry)
        self.state.evals_done += 1
        self.last_eval_return = entry["mean_return"]

    def random_action(self) -> np.ndarray:
        space: Any = self.env.action_space
        return np.asarray(self.action_rng.uniform(space.low, space.high), dtype=np.float32)

    # ------------------------------------------------------------- loop
    def loop(self) -> None:
        from tqdm import tqdm

        budget, collect = self.config.budget_env_steps, self.run.initial_collect_agent_steps
        updates_per_step = self.run.updates_per_agent_step
        bar = tqdm(
            total=budget,
            initial=self.state.env_steps,
            unit="env step",
            unit_scale=True,
            disable=self.progress != "bar",
            desc=f"{self.config.agent} {self.config.task} seed {self.config.seed}",
            dynamic_ncols=True,
        )
        steps_at_start, time_at_start = self.state.agent_steps, time.time()
        action_space: Any = self.env.action_space
        if self.state.evals_done == 0:
            self.evaluate()
        recent_episode_wall_s: collections.deque[float] = collections.deque(maxlen=2)
        episode_started = time.time()
        try:
            while self.state.env_steps < budget:
                obs, _ = self.env.reset()
                self.buffer.add_reset(obs)
                done = False
                while not done and self.state.env_steps < budget:
                    step_started = time.perf_counter()
                    if self.state.agent_steps < collect:
                        action = self.random_action()
                    else:
                        action = checked_act(self.agent, obs, explore=True, action_space=action_space)
                    obs, reward, terminated, truncated, info = self.env.step(action)
                    self.buffer.add_step(action, float(reward), terminated, obs)
                    done = terminated or truncated
                    self.state.agent_steps += 1
                    self.state.env_steps += int(info["env_steps"])
                    bar.update(int(info["env_steps"]))
                    if self.state.agent_steps == collect:
                        for _ in range(self.pretrain_total() - self.state.pretrain_updates):
                            self.update(pretrain=True)
                    elif self.state.agent_steps > collect:
                        for _ in range(updates_per_step):
                            self.update(pretrain=False)
                        self.timing["train_agent_steps"] += 1
                        self.timing["train_wall_s"] += time.perf_counter() - step_started
                    if self.schedule.is_eval_point(self.state.env_steps):
                        self.evaluate()
                        rate = (self.state.agent_steps - steps_at_start) / max(
                            time.time() - time_at_start, 1e-9
                        )
                        bar.set_postfix(
                            {
                                "agent steps/s": f"{rate:.1f}",
                                "eval return": f"{self.last_eval_return:.1f}",
                            }
                        )
                self.state.episodes += int(done)
                at_end = self.state.env_steps >= budget
                if done and (at_end or self.state.env_steps >= self.state.next_checkpoint_env_steps):
                    while self.state.next_checkpoint_env_steps <= self.state.env_steps:
                        self.state.next_checkpoint_env_steps += self.config.checkpoint_every_env_steps
                    self.save()
                limit = self.config.max_wall_s
                now = time.time()
                recent_episode_wall_s.append(now - episode_started)
                episode_started, elapsed_s = now, now - self.started
                if done and not at_end and wall_limit_reached(elapsed_s, recent_episode_wall_s, limit):
                    if self.state.env_steps != self.last_saved_env_steps:
                        self.save()
                    self.stopped_reason = (
                        f"stopped for the wall-time limit of {limit:g} s at {self.state.env_steps} "
                        f"env steps, after {elapsed_s:.0f} s (the next episode would end past the "
                        "limit; checkpointed); run the same command again to continue"
                    )
                    break
        finally:
            bar.close()
        self.flush_metrics()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
        if self.eval_env is not None:
            self.eval_env.close()
        if self.writer is not None:
            self.writer.close()
        self.env.close()


def _check_existing(record: RunRecord, config: RunConfig) -> dict[str, Any] | None:
    """The finished summary if there is nothing to do; raises if the directory is another run's."""
    if not record.exists():
        return None
    saved = record.config()
    differences = _diff(saved.get("identity", {}), config.identity())
    if differences:
        raise RunRecordError(
            f"run directory {record.dir} holds another run ({'; '.join(differences)}); "
            "choose another --run-dir, or delete that directory to replace it"
        )
    summary = record.summary()
    if summary.get("status") == "finished":
        done_budget = int(saved.get("config", {}).get("budget_env_steps", 0))
        if config.budget_env_steps <= done_budget:
            return summary
    return None


def thread_change_warning(recorded_threads: Any, threads_now: int) -> str | None:
    """Why a resumed run will not continue bit-exactly (its torch thread count changed), or None.

    ``recorded_threads`` is the count in the run's config.json (None in records that predate it).

    >>> thread_change_warning(1, 1) is None
    True
    >>> thread_change_warning(None, 2) is None
    True
    >>> print(thread_change_warning(1, 2))  # doctest: +ELLIPSIS
    this run trained with 1 torch thread(s) and continues with 2; ...--torch-threads 1...
    """
    if recorded_threads is None or int(recorded_threads) == threads_now:
        return None
    return (
        f"this run trained with {int(recorded_threads)} torch thread(s) and continues with "
        f"{threads_now}; CPU results depend on the thread count, so the rest of the run will not "
        "repeat an uninterrupted run's results exactly (pass --torch-threads "
        f"{int(recorded_threads)} to continue it exactly; nothing is changed or refused)"
    )


def _start_over_warning(record: RunRecord, config: RunConfig) -> str | None:
    """Why the run in ``record`` must start over (it has evaluations but no checkpoint), or None."""
    if not (record.exists() and record.evals()) or has_checkpoint(record.checkpoint_dir):
        return None
    if record.status() == "finished":
        done_budget = int(record.config().get("config", {}).get("budget_env_steps", 0))
        return (
            f"run {record.dir} finished at {done_budget} env steps without a final checkpoint to "
            f"extend it from; it starts over for {config.budget_env_steps} env steps (a seeded CPU "
            "run with the same torch threads repeats the earlier evaluations)"
        )
    return f"run {record.dir} has evaluations but no checkpoint to continue from; it starts over"


def train(
    config: RunConfig, run_dir: str | Path, *, progress: bool | str | None = None
) -> dict[str, Any]:
    """Train and evaluate one run into ``run_dir``; resume it if it has a checkpoint.

    ``progress`` is one of :data:`PROGRESS_MODES`, or True (bar), False (off), None (auto).

    Returns the summary. A finished run with at least this budget is left as it is; a larger
    budget extends it from its final checkpoint. A run with evaluations but no checkpoint (a
    fresh machine, a deleted folder) starts over, its earlier record moved to ``superseded-*/``.

    Raises:
        TrainingFailed: the agent or the environment failed; the record says why.
        RunRecordError: ``run_dir`` holds another run or a damaged record.
        CheckpointError: the checkpoint is missing a file, truncated or corrupt.
        ValueError: invalid config (unknown task or agent, bad setting).
    """
    mode = progress_mode(progress)
    record = RunRecord(run_dir)
    finished = _check_existing(record, config)
    if finished is not None:
        return finished
    start_over = _start_over_warning(record, config)
    tune_cpu_allocator()
    if config.torch_threads is not None:
        import torch

        torch.set_num_threads(int(config.torch_threads))
    run = _Run(config, Path(run_dir), mode)
    try:
        if start_over is not None:  # after _Run has accepted the config
            kept = record.set_aside()
            print(
                f"warning: {start_over}, and the earlier try's record is kept in {kept}",
                file=sys.stderr,
            )
        if has_checkpoint(record.checkpoint_dir):
            try:
                run.restore()
            except CheckpointError as error:
                record.mark_failed(f"checkpoint unusable: {error}")
                raise
            recorded = record.config().get("torch_threads") if record.exists() else None
            threads = thread_change_warning(recorded, _torch_threads())
            if threads is not None:
                print(f"warning: {record.dir}: {threads}", file=sys.stderr)
        record.dir.mkdir(parents=True, exist_ok=True)
        record.write_config(run.config_record())
        if config.tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as error:
                raise ValueError(
                    "tensorboard=True needs the tensorboard package: pip install tensorboard"
                ) from error
            run.writer = SummaryWriter(str(record.dir / "tensorboard"))
        record.write_summary(run.summary("running"))
        try:
            run.loop()
        except AgentError as error:
            reason = f"agent error: {error}"
            record.write_evals(run.evals)
            record.write_summary(run.summary("failed", reason))
            raise TrainingFailed(reason) from error
        except (KeyboardInterrupt, CheckpointError):
            raise
        except Exception as error:
            where = traceback.extract_tb(error.__traceback__)[-1]
            reason = f"{type(error).__name__}: {error} (at {Path(where.filename).name}:{where.lineno})"
            record.write_evals(run.evals)
            record.write_summary(run.summary("failed", f"error during training: {reason}"))
            raise TrainingFailed(reason) from error
        record.write_evals(run.evals)
        record.write_metrics(run.metric_lines)
        if run.stopped_reason is not None:
            summary = run.summary("running", run.stopped_reason)
        else:
            summary = run.summary("finished")
            summary["agent_state_sha256"] = state_sha256(run.agent.state_dict())
        record.write_summary(summary)
        return summary
    finally:
        run.close()
