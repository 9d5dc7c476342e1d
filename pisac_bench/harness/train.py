"""The train loop: collect, pre-train, train, evaluate on the schedule, checkpoint, record.

Per run (units in the names):
1. evaluate at env step 0;
2. ``initial_collect_agent_steps`` agent steps with uniform random actions (their env steps count
   toward the budget), then the agent's pre-training (PI-SAC: the task's CEB steps; no env steps);
3. then per agent step: act (explore) -> env step -> store -> ``updates_per_agent_step`` updates;
4. after any agent step that reaches an evaluation point: ``eval_episodes`` deterministic episodes
   on separate environments with their own seeds (:mod:`pisac_bench.harness.run_evals`);
5. at the first episode end after every ``checkpoint_every_env_steps`` (and at the end): a
   checkpoint, from which a killed run continues exactly (CPU, fixed seed).

The pieces live beside this module: the resume rule in ``resume``, the wiring in ``run_setup``,
checkpoints in ``checkpoint``, metrics and files in ``records``, progress and the wall-time limit in
``progress``.
"""

from __future__ import annotations

import sys
import time
import traceback
from pathlib import Path
from typing import Any

from pisac_bench.agents.checks import AgentError, checked_act, checked_update
from pisac_bench.agents.device import tune_cpu_allocator
from pisac_bench.harness.checkpoint import (
    CheckpointError,
    restore_run,
    save_run,
    state_sha256,
)
from pisac_bench.harness.config import RunConfig
from pisac_bench.harness.progress import (
    PROGRESS_MODES,
    ProgressReporter,
    RunClock,
    progress_line,
    progress_mode,
    thread_change_warning,
)
from pisac_bench.harness.records import MetricWriter, RunRecord
from pisac_bench.harness.resume import plan_resume
from pisac_bench.harness.run_setup import EnvFactory, Run, build_run, config_record, run_summary

__all__ = ["PROGRESS_MODES", "TrainingFailed", "progress_line", "train"]


class TrainingFailed(RuntimeError):
    """The run ended as failed; the reason is in the message and in its summary.json."""


class _Session:
    """One invocation of a run: the run's objects, its record, metrics, clock and progress output."""

    def __init__(self, run: Run, record: RunRecord, metrics: MetricWriter, mode: str) -> None:
        self.run, self.record, self.metrics = run, record, metrics
        self.clock = RunClock(run.config.max_wall_s)
        self.reporter = ProgressReporter(mode, run.name, run.config.budget_env_steps, run.loop.env_steps)
        self.saved_at_env_steps = -1

    def counters(self) -> dict[str, int]:
        loop = self.run.loop
        return {
            "updates": loop.updates,
            "pretrain_updates": loop.pretrain_updates,
            "agent_steps": loop.agent_steps,
            "env_steps": loop.env_steps,
        }

    def summary(self, status: str, reason: str | None = None) -> dict[str, Any]:
        return run_summary(self.run, status, self.clock.summary_fields(), reason)

    def update(self, pretrain: bool) -> None:
        run = self.run
        built = run.built
        batch = run.buffer.sample(built.batch_size, built.window_agent_steps, device=built.device)
        metrics = checked_update(built.agent, batch, pretrain=pretrain, read=False)
        if pretrain:
            run.loop.pretrain_updates += 1
        else:
            run.loop.updates += 1
        self.metrics.add(metrics, self.counters())

    def evaluate(self) -> None:
        run, started = self.run, time.perf_counter()
        try:
            entry = run.evaluator.evaluate(run.built.agent, run.env.action_space, run.loop)
        finally:
            self.clock.add_eval(time.perf_counter() - started)
        run.evals.append(entry)
        run.loop.evals_done += 1
        schedule, loop = run.schedule, run.loop
        left_agent_steps = schedule.agent_steps_at(run.config.budget_env_steps) - loop.agent_steps
        left_evals = sum(1 for e in schedule.env_steps() if e > loop.env_steps)
        left_s = self.clock.left_s(left_agent_steps, left_evals)
        # The line before the record, so that a line exists for each evaluation saved.
        self.reporter.evaluated(loop.env_steps, entry["mean_return"], self.clock, left_s)
        self.record.write_evals(run.evals)
        self.metrics.scalar("eval/mean_return", entry["mean_return"], loop.env_steps)

    def checkpoint(self) -> None:
        run = self.run
        self.metrics.flush(self.counters())
        self.saved_at_env_steps = run.loop.env_steps
        save_run(
            self.record.checkpoint_dir, run.loop, run.built.agent, run.buffer, run.env, run.action_rng
        )
        self.record.write_evals(run.evals)
        self.record.write_metrics(self.metrics.lines)
        self.record.write_summary(self.summary("running"))

    def agent_step(self, obs: Any) -> tuple[Any, bool]:
        """Act, step, store, then pre-train (once) or update; evaluate at a schedule point."""
        run, loop = self.run, self.run.loop
        collect = run.resolved.initial_collect_agent_steps
        started = time.perf_counter()
        if loop.agent_steps < collect:
            action = run.random_action()
        else:
            action = checked_act(run.built.agent, obs, explore=True, action_space=run.env.action_space)
        obs, reward, terminated, truncated, info = run.env.step(action)
        run.buffer.add_step(action, float(reward), terminated, obs)
        loop.agent_steps += 1
        loop.env_steps += int(info["env_steps"])
        self.reporter.advance(int(info["env_steps"]))
        if loop.agent_steps == collect:
            for _ in range(run.resolved.pretrain_updates - loop.pretrain_updates):
                self.update(pretrain=True)
        elif loop.agent_steps > collect:
            for _ in range(run.resolved.updates_per_agent_step):
                self.update(pretrain=False)
            self.clock.add_train_agent_step(time.perf_counter() - started)
        if run.schedule.is_eval_point(loop.env_steps):
            self.evaluate()
        return obs, terminated or truncated

    def loop(self) -> str | None:
        """Train to the budget or the wall-time limit; returns the reason of a stop, or None."""
        run, loop = self.run, self.run.loop
        budget = run.config.budget_env_steps
        if loop.evals_done == 0:
            self.evaluate()
        while loop.env_steps < budget:
            obs, _ = run.env.reset()
            run.buffer.add_reset(obs)
            done = False
            while not done and loop.env_steps < budget:
                obs, done = self.agent_step(obs)
            loop.episodes += int(done)
            at_end = loop.env_steps >= budget
            if done and (at_end or loop.env_steps >= loop.next_checkpoint_env_steps):
                while loop.next_checkpoint_env_steps <= loop.env_steps:
                    loop.next_checkpoint_env_steps += run.config.checkpoint_every_env_steps
                self.checkpoint()
            if self.clock.episode_ended() and done and not at_end:
                if loop.env_steps != self.saved_at_env_steps:
                    self.checkpoint()
                return self.clock.stop_reason(loop.env_steps)
        self.metrics.flush(self.counters())
        return None

    def fail(self, reason: str) -> TrainingFailed:
        """Record the run as failed, with the traceback being handled, and the error to raise."""
        self.record.write_evals(self.run.evals)
        path = self.record.write_traceback(traceback.format_exc())
        self.record.write_summary(self.summary("failed", reason))
        return TrainingFailed(f"{reason} (traceback in {path})")


def _resume(run: Run, record: RunRecord) -> list[dict[str, Any]]:
    """Load the checkpoint into ``run``; returns the metric lines up to it. Writes nothing."""
    run.loop = restore_run(record.checkpoint_dir, run.built.agent, run.buffer, run.env, run.action_rng)
    run.evals = [e for e in record.evals() if e["env_steps"] <= run.loop.env_steps]
    recorded = record.config().get("torch_threads") if record.exists() else None
    threads = thread_change_warning(recorded, _torch_threads())
    if threads is not None:
        print(f"warning: {record.dir}: {threads}", file=sys.stderr)
    return [m for m in record.metrics() if m["updates"] <= run.loop.updates]


def _torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def train(
    config: RunConfig,
    run_dir: str | Path,
    *,
    progress: bool | str | None = None,
    env_factory: EnvFactory | None = None,
) -> dict[str, Any]:
    """Train and evaluate one run into ``run_dir``; resume it if it has a checkpoint.

    ``progress`` is one of :data:`PROGRESS_MODES`, or True (bar), False (off), None (auto).
    ``env_factory`` builds the envs as ``make_env`` does (the default; tests pass fakes).

    Returns the summary. A finished run with at least this budget is left as it is; a larger
    budget extends it from its final checkpoint. A run with evaluations but no checkpoint (a
    fresh machine, a deleted folder) starts over, its earlier record moved to ``superseded-*/``.
    Nothing is written before the config, agent and checkpoint have been accepted.

    Raises:
        TrainingFailed: the agent or the environment failed; the record says why, and its
            ``traceback.txt`` where.
        RunRecordError: ``run_dir`` holds another run or a damaged record.
        CheckpointError: the checkpoint is missing a file, truncated or corrupt (the record is
            left as it was).
        ValueError: invalid config (unknown task or agent, bad setting).
    """
    mode = progress_mode(progress)
    record = RunRecord(run_dir)
    plan = plan_resume(record, config)
    if plan.action == "finished":
        return record.summary()
    tune_cpu_allocator()
    if config.torch_threads is not None:
        import torch

        torch.set_num_threads(int(config.torch_threads))
    run = build_run(config, Path(run_dir), env_factory)
    try:
        metric_lines = _resume(run, record) if plan.action in ("resume", "extend") else []
        tensorboard = record.dir / "tensorboard" if config.tensorboard else None
        metrics = MetricWriter(config.agent, config.metrics_every_updates, metric_lines, tensorboard)
        if plan.warning is not None:
            kept = record.set_aside()
            print(
                f"warning: {plan.warning}, and the earlier try's record is kept in {kept}",
                file=sys.stderr,
            )
        session = _Session(run, record, metrics, mode)
        try:
            record.dir.mkdir(parents=True, exist_ok=True)
            record.write_config(config_record(run))
            record.write_summary(session.summary("running"))
            try:
                stopped = session.loop()
            except AgentError as error:
                raise session.fail(f"agent error: {error}") from error
            except (KeyboardInterrupt, CheckpointError):
                raise
            except Exception as error:
                where = traceback.extract_tb(error.__traceback__)[-1]
                reason = (
                    f"{type(error).__name__}: {error} (at {Path(where.filename).name}:{where.lineno})"
                )
                raise session.fail(f"error during training: {reason}") from error
        finally:
            session.reporter.close()
            metrics.close()
        record.write_evals(run.evals)
        record.write_metrics(metrics.lines)
        if stopped is not None:
            summary = session.summary("running", stopped)
        else:
            summary = session.summary("finished")
            summary["agent_state_sha256"] = state_sha256(run.built.agent.state_dict())
        record.write_summary(summary)
        return summary
    finally:
        run.close()
