"""The train loop: collect, pre-train, train, evaluate on the schedule, checkpoint, record.

Per run (units in the names):
1. evaluate at env step 0;
2. ``initial_collect_agent_steps`` agent steps with uniform random actions (their env steps count
   toward the budget), then the agent's pre-training (PI-SAC: the task's CEB steps; no env steps);
3. then per agent step: act (explore) -> env step -> store -> ``updates_per_agent_step`` updates
   (after every ``updates_every_agent_steps``-th agent step; protocol: every one);
4. after any agent step that reaches an evaluation point: ``eval_episodes`` deterministic episodes
   on separate environments with their own seeds (:mod:`pisac_bench.harness.evaluation.run_evals`);
5. at the first episode end after every ``checkpoint_every_env_steps`` (and at the end): a
   checkpoint, from which a killed run continues exactly (CPU, fixed seed);
6. at the episode end after a first Ctrl-C, or the last one before ``max_wall_s``: a checkpoint,
   and a stop (:mod:`pisac_bench.harness.run.interrupt`); the same between chunks of the
   pre-training where the collection ends with an episode (the protocol's rows all do), which then
   runs at that episode end (:meth:`_Session.pretrain_at_episode_end`).

Beside it in the run wing: ``plan`` (the config resolved first), ``setup`` (built from the plan),
``resume`` (the rule), ``checkpoint``, ``progress``; the records wing writes the run record.
"""

from __future__ import annotations

import contextlib
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from pisac_bench.agents.checks import (
    AgentError,
    checked_act,
    checked_bind,
    checked_state_dict,
    checked_update,
)
from pisac_bench.agents.device import torch_threads, torch_threads_while, tune_cpu_allocator
from pisac_bench.harness.records.run_lock import own_run_dir
from pisac_bench.harness.records.run_record import MetricWriter, RunRecord
from pisac_bench.harness.records.storage import StorageError, check_free_space, storage_error
from pisac_bench.harness.records.store import is_remote, local_path
from pisac_bench.harness.records.types import RunSummary
from pisac_bench.harness.run.checkpoint import (
    CheckpointError,
    checkpoint_bytes_estimate,
    restore_run,
    save_run,
    state_sha256,
)
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.interrupt import RunInterrupted, StopRequest, stop_at_episode_end_on_sigint
from pisac_bench.harness.run.plan import RunPlan, plan_run
from pisac_bench.harness.run.progress import (
    PROGRESS_MODES,
    ProgressReporter,
    RunClock,
    progress_line,
    progress_mode,
    thread_change_warning,
    wall_limit_reached,
)
from pisac_bench.harness.run.remote_run import RunSuperseded, train_remote
from pisac_bench.harness.run.resume import ResumePlan, check_same_device_type, plan_resume
from pisac_bench.harness.run.setup import EnvFactory, Run, build_run, config_record, run_summary
from pisac_bench.harness.run.transfer import load_source_representation
from pisac_bench.numerics import check_run_numerics, run_kernels
from pisac_bench.tasks import WRAPPER_SETTINGS
from pisac_bench.validation import positive_int

__all__ = ["PRETRAIN_CHUNK_UPDATES", "PROGRESS_MODES", "TrainingFailed", "progress_line", "train"]

PRETRAIN_CHUNK_UPDATES = 100
"""Pre-training steps between two chances to stop (a first Ctrl-C, the wall-time limit), where the
collection ends with an episode (every row of the protocol's table): about a minute of CEB steps
on a CPU (0.28-0.63 s a step in bf16; docs/running.md), against the 0.8-1.8 hours of
cheetah-run's or walker-walk's 10000."""


class TrainingFailed(RuntimeError):
    """The run ended as failed; the reason is in the message and in its summary.json."""


class _Session:
    """One invocation of a run: the run's objects, its record, metrics, clock and progress output."""

    def __init__(self, run: Run, record: RunRecord, metrics: MetricWriter, mode: str) -> None:
        self.run, self.record, self.metrics = run, record, metrics
        self.clock = RunClock(run.config.max_wall_s)
        self.reporter = ProgressReporter(
            mode, run.name, run.config.budget_env_steps, run.state.loop.env_steps
        )
        self.saved_at_env_steps = -1
        self.stop = StopRequest()
        self.stepped = False  # whether this invocation has made an agent step (for the limit)

    def summary(self, status: str, reason: str | None = None) -> RunSummary:
        return run_summary(self.run, status, self.clock.summary_fields(), reason)

    def updates(self, count: int, pretrain: bool) -> None:
        """``count`` updates (or pre-training steps), each batch drawn while the previous trains."""
        run = self.run
        run.state.context.set_phase("pretraining" if pretrain else "training")
        for batch in run.prefetcher.batches(count):
            metrics = checked_update(run.built.agent, batch, pretrain=pretrain, read=False)
            run.state.loop.pretrain_updates += int(pretrain)
            run.state.loop.updates += int(not pretrain)
            self.metrics.add(metrics, run.state.loop.counters)

    def evaluate(self) -> None:
        run, started = self.run, time.perf_counter()
        phase = run.state.context.phase
        run.state.context.set_phase("evaluation")
        try:
            entry = run.evaluator.evaluate(run.built.agent, run.env.action_space, run.state.loop)
        finally:
            run.state.context.set_phase(phase)
            self.clock.add_eval(time.perf_counter() - started)
        run.state.evals.append(entry)
        run.state.loop.evals_done += 1
        loop = run.state.loop
        left_s = self.clock.left_s(*run.schedule.remaining(loop.env_steps, loop.agent_steps))
        # The line before the record, so that a line exists for each evaluation saved.
        self.reporter.evaluated(
            loop.env_steps, entry["mean_return"], self.clock.train_agent_steps_per_s(), left_s
        )
        self.record.write_evals(run.state.evals)
        self.metrics.scalar("eval/mean_return", entry["mean_return"], loop.env_steps)

    def checkpoint(self) -> None:
        """The record's files, then the checkpoint, then the summary that says it was taken.

        In this order a refused write (a full disk) loses nothing: files written before a
        checkpoint that failed hold at most what a resume rewinds and recomputes.
        """
        run = self.run
        window = self.metrics.window(run.state.loop.counters())
        self.record.write_evals(run.state.evals)
        self.record.write_metrics(self.metrics.lines)
        save_run(
            self.record.checkpoint_dir,
            run.state.loop,
            run.built.agent,
            run.buffer,
            run.env,
            run.action_rng,
            window,
        )
        if self.record.sink is not None:  # a store's run: upload and commit it (the fence)
            self.record.sink.push_checkpoint(self.record.checkpoint_dir)
        self.saved_at_env_steps = run.state.loop.env_steps
        self.record.write_summary(self.summary("running"))

    def agent_step(self, obs: Any) -> tuple[Any, bool]:
        """Act, step, store, then pre-train (once) or update; evaluate at a schedule point."""
        run, loop = self.run, self.run.state.loop
        collect = run.resolved.initial_collect_agent_steps
        started = time.perf_counter()
        if loop.agent_steps < collect:
            run.state.context.set_phase("collection")
            action = run.random_action()
        else:
            run.state.context.set_phase("training")
            action = checked_act(run.built.agent, obs, explore=True, action_space=run.env.action_space)
        obs, reward, terminated, truncated, info = run.env.step(action)
        run.buffer.add_step(action, float(reward), terminated, obs)
        loop.agent_steps += 1
        loop.env_steps += int(info["env_steps"])
        self.reporter.advance(int(info["env_steps"]))
        self.stepped = True
        if loop.agent_steps == collect:
            if not (terminated or truncated):  # mid-episode: at once, with no stop inside
                self.updates(self.pretraining_left(), pretrain=True)
            # else the episode ends here, and the loop pre-trains at its end (pretrain_at_episode_end)
            self.clock.exclude_from_episode(time.perf_counter() - started)
        elif loop.agent_steps > collect:
            self.updates(run.resolved.updates_after_agent_step(loop.agent_steps), pretrain=False)
            self.clock.add_train_agent_step(time.perf_counter() - started)
        if run.schedule.is_eval_point(loop.env_steps) and not self.pretraining_left():
            self.evaluate()  # (an evaluation due at the collection's end follows its pre-training)
        return obs, terminated or truncated

    def pretraining_left(self) -> int:
        """Pre-training steps still to run at the collection's end (0 before and after it)."""
        run, loop = self.run, self.run.state.loop
        if loop.agent_steps != run.resolved.initial_collect_agent_steps:
            return 0
        return max(0, run.resolved.pretrain_updates - loop.pretrain_updates)

    def pretrain_at_episode_end(self) -> str | None:
        """The pre-training, where the collection ended with an episode: in chunks, with a stop between.

        Before each chunk of :data:`PRETRAIN_CHUNK_UPDATES` steps the run stops, checkpointed, after
        a first Ctrl-C, or for the wall-time limit where the next chunk (timed as the last one)
        would end past it and this invocation has already made progress (an agent step or a chunk).
        The checkpoint is at the episode end, so the rerun continues the pre-training with the
        same batches, in order: its steps, the evaluation due at this env step and the rest of
        the run are those of a run that never stopped. Returns the stop's reason, or None when
        the pre-training is done (and the evaluation due here with it).
        """
        run, loop = self.run, self.run.state.loop
        started, chunk_s = time.perf_counter(), 0.0
        try:
            while (left := self.pretraining_left()) > 0:
                if self.stop.requested or (
                    self.stepped
                    and wall_limit_reached(self.clock.elapsed_s(), [chunk_s], self.clock.limit_s)
                ):
                    return self.stop_checkpointed(
                        f"during the pre-training ({loop.pretrain_updates} of "
                        f"{run.resolved.pretrain_updates} steps done)"
                    )
                chunk_started, chunk = time.perf_counter(), min(left, PRETRAIN_CHUNK_UPDATES)
                self.updates(chunk, pretrain=True)
                chunk_s, self.stepped = time.perf_counter() - chunk_started, True
                self.reporter.pretrained(
                    loop.pretrain_updates, run.resolved.pretrain_updates, chunk_s / chunk
                )
        finally:
            self.clock.exclude_from_episode(time.perf_counter() - started)
        if run.schedule.is_eval_point(loop.env_steps):
            self.evaluate()
        return None

    def stop_checkpointed(self, where: str) -> str:
        """Checkpoint (unless this env step's is saved) and stop: the reason, or RunInterrupted.

        ``where``: ``at an episode end``, or where in the pre-training.
        """
        run, loop = self.run, self.run.state.loop
        if loop.env_steps != self.saved_at_env_steps or self.pretraining_left():
            self.checkpoint()
        if self.stop.requested:
            reason = (
                f"stopped after Ctrl-C {where}, {loop.env_steps} env steps, with a checkpoint; run "
                "the same command again to continue"
            )
            self.record.write_summary(self.summary("running", reason))
            raise RunInterrupted(f"{run.name}: {reason}")
        return self.clock.stop_reason(loop.env_steps, where)

    def loop(self) -> str | None:
        """Train to the budget or the wall-time limit; returns the reason of a stop, or None."""
        run, loop = self.run, self.run.state.loop
        budget = run.config.budget_env_steps
        if loop.evals_done == 0:
            self.evaluate()
        if self.pretraining_left():  # resumed from a stop inside the pre-training
            stopped = self.episode_end(done=True)
            if stopped is not None:
                return stopped
        while loop.env_steps < budget:
            obs, _ = run.env.reset()
            run.buffer.add_reset(obs)
            done = False
            while not done and loop.env_steps < budget:
                obs, done = self.agent_step(obs)
            loop.episodes += int(done)
            stopped = self.episode_end(done)
            if stopped is not None:
                return stopped
        self.metrics.flush(loop.counters())
        return None

    def episode_end(self, done: bool) -> str | None:
        """After an episode (``done``) or the budget: pre-training, checkpoint, stop; a stop's reason."""
        run, loop = self.run, self.run.state.loop
        if done and self.pretraining_left():
            stopped = self.pretrain_at_episode_end()
            if stopped is not None:
                return stopped
        at_end = loop.env_steps >= run.config.budget_env_steps
        if done and (at_end or loop.env_steps >= loop.next_checkpoint_env_steps):
            while loop.next_checkpoint_env_steps <= loop.env_steps:
                loop.next_checkpoint_env_steps += run.config.checkpoint_every_env_steps
            self.checkpoint()
        limit_reached = self.clock.episode_ended()
        if done and not at_end and (limit_reached or self.stop.requested):
            return self.stop_checkpointed("at an episode end")
        return None

    def close(self) -> None:
        self.reporter.close()
        self.metrics.close()

    def fail(self, reason: str) -> TrainingFailed:
        """Record the run as failed, with the traceback being handled, and the error to raise."""
        self.record.write_evals(self.run.state.evals)
        path = self.record.write_traceback(traceback.format_exc())
        self.record.write_summary(self.summary("failed", reason))
        return TrainingFailed(f"{reason} (traceback in {path})")


def _open(run: Run, record: RunRecord, resume: ResumePlan, mode: str) -> _Session:
    """Resume from the checkpoint (or set an earlier try aside), then write the config.

    A fresh run with a source representation loads it first (refused before any file is written);
    a resumed one keeps its own checkpoint's weights and its record of the source.
    """
    lines: list[dict[str, Any]] = []
    window: list[dict[str, float]] = []
    if run.config.init_representation is not None:
        if resume.action in ("resume", "extend"):
            run.state.transfer = record.config().get("init_representation")
        else:
            run.state.transfer = load_source_representation(run.config, run.built.agent)
    if resume.action in ("resume", "extend"):
        check_same_device_type(record, run.built.device)
        run.state.loop, window = restore_run(
            record.checkpoint_dir, run.built.agent, run.buffer, run.env, run.action_rng
        )
        # The evaluations the checkpoint had made: not one that a later, killed invocation made
        # at its own env step (after a stop inside the pre-training, whose evaluation comes later).
        done_by_then = [e for e in record.evals() if e["env_steps"] <= run.state.loop.env_steps]
        run.state.evals = done_by_then[: run.state.loop.evals_done]
        run.state.context.follow(run.state.loop)
        lines = record.metrics_through(
            run.state.loop.updates, run.state.loop.pretrain_updates, len(window)
        )
        recorded = record.config().get("torch_threads") if record.exists() else None
        threads = thread_change_warning(recorded, torch_threads())
        if threads is not None:
            print(f"warning: {record.dir}: {threads}", file=sys.stderr)
    _check_space_for_next_checkpoint(run, record.dir)
    run.state.context.set_phase(_phase_at(run))
    checked_bind(run.built.agent, run.state.context)
    tensorboard = record.dir / "tensorboard" if run.config.tensorboard else None
    metrics = MetricWriter(
        run.config.agent, run.config.metrics_every_updates, lines, tensorboard, window
    )
    if resume.warning is not None:
        kept = record.set_aside()
        print(
            f"warning: {resume.warning}, and the earlier try's record is kept in {kept}", file=sys.stderr
        )
    session = _Session(run, record, metrics, mode)
    record.dir.mkdir(parents=True, exist_ok=True)
    record.write_config(config_record(run))
    record.write_summary(session.summary("running"))
    return session


def _phase_at(run: Run) -> str:
    """The phase a run (fresh or resumed) is in before its next agent step."""
    collect, loop = run.resolved.initial_collect_agent_steps, run.state.loop
    if loop.agent_steps < collect:
        return "collection"
    if loop.agent_steps == collect and loop.pretrain_updates < run.resolved.pretrain_updates:
        return "pretraining"  # stopped inside it
    return "training"


def _train_to_end(session: _Session) -> str | None:
    """The loop, with a failure recorded as such; returns the reason of a stop, or None."""
    try:
        return session.loop()
    except AgentError as error:
        raise session.fail(f"agent error: {error}") from error
    except (KeyboardInterrupt, CheckpointError, RunSuperseded):
        raise
    except StorageError:
        # Not the run's failure: its record stays as the last write left it (resumable), with the
        # traceback beside it if the storage takes that.
        with contextlib.suppress(OSError):
            session.record.write_traceback(traceback.format_exc())
        raise
    except OSError as error:
        converted = storage_error(error, session.record.dir, "writing in")
        if converted is error:
            raise session.fail(f"error during training: {_where(error)}") from error
        with contextlib.suppress(OSError):
            session.record.write_traceback(traceback.format_exc())
        raise converted from error
    except Exception as error:
        raise session.fail(f"error during training: {_where(error)}") from error
    finally:
        session.close()


def _where(error: BaseException) -> str:
    """``TypeName: message (at file.py:line)`` of an error and the line that raised it."""
    where = traceback.extract_tb(error.__traceback__)[-1]
    return f"{type(error).__name__}: {error} (at {Path(where.filename).name}:{where.lineno})"


def _check_space_for_next_checkpoint(run: Run, run_dir: Path) -> None:
    """Refuse to start where the next checkpoint (estimated from the run's sizes) cannot fit."""
    config, loop = run.config, run.state.loop
    episode_env_steps = int(WRAPPER_SETTINGS["episode_env_steps"])
    target_env_steps = min(max(loop.next_checkpoint_env_steps, loop.env_steps), config.budget_env_steps)
    action_repeat = run.resolved.action_repeat
    episodes = -(-target_env_steps // episode_env_steps)  # checkpoints are taken at episode ends
    slots = episodes * (episode_env_steps // action_repeat + 1)
    needed = checkpoint_bytes_estimate(run.built.agent, run.buffer, slots)
    check_free_space(
        run_dir, needed, f"its next checkpoint at about {episodes * episode_env_steps} env steps"
    )


def train(
    config: RunConfig,
    run_dir: str | Path,
    *,
    progress: bool | str | None = None,
    env_factory: EnvFactory | None = None,
    sink: Any = None,
    collection_only: bool = False,
) -> RunSummary:
    """Train and evaluate one run into ``run_dir``; resume it if it has a checkpoint.

    ``run_dir`` may be a store's URI (``s3://bucket/runs/AGENT/TASK/seed_N``): the run then trains
    in a node-local staging directory and pushes its record and checkpoints to the store
    (:mod:`pisac_bench.harness.run.remote_run`, which passes ``sink``).

    ``progress`` is one of :data:`PROGRESS_MODES`, or True (bar), False (off), None (auto).
    ``env_factory`` builds the envs as ``make_env`` does (the default; tests pass fakes).
    ``collection_only`` allows a budget that ends inside the initial random collection (no gradient
    step; :func:`~pisac_bench.harness.run.config.check_budget_trains` refuses it otherwise): a
    verification of a record's first evaluations.

    Returns the summary. What a run directory asks for (nothing, resume, extend, start over) is
    :func:`~pisac_bench.harness.run.resume.decide_resume`'s rule. Nothing is written before the config,
    the agent and the checkpoint have been accepted.

    Raises:
        TrainingFailed: the agent or the environment failed; the record says why, and its
            ``traceback.txt`` where.
        RunRecordError: ``run_dir`` holds another run or a damaged record.
        CheckpointError: the checkpoint is damaged (the record is left as it was).
        ValueError: invalid config (unknown task or agent, bad setting).
    """
    check_run_numerics(config.numerics, config.agent_config, config.device)
    plan = plan_run(config, collection_only=collection_only)  # resolves and checks; builds nothing
    if is_remote(run_dir) and sink is None:
        return train_remote(config, str(run_dir), progress=progress, env_factory=env_factory)
    mode = progress_mode(progress)
    record = RunRecord(local_path(run_dir), sink=sink)
    if plan_resume(record, config).action == "finished":  # read-only: no lock, no write
        return record.summary()
    with own_run_dir(record.dir):
        resume = plan_resume(record, config)  # again, as the directory's owner
        if resume.action == "finished":
            return record.summary()
        return _train_owned(plan, record, resume, mode, env_factory)


def _train_owned(
    plan: RunPlan,
    record: RunRecord,
    resume: ResumePlan,
    mode: str,
    env_factory: EnvFactory | None,
) -> RunSummary:
    """:func:`train` once the run directory is this process's."""
    config = plan.config
    tune_cpu_allocator()
    # The run's thread count holds for the run only: a caller's own torch work (a notebook, the
    # next test) gets its count back, as it gets its kernels back from run_kernels.
    threads = (
        torch_threads_while(positive_int(config.torch_threads, "torch_threads"))
        if config.torch_threads is not None
        else contextlib.nullcontext()
    )
    with threads, run_kernels(config.numerics):
        run = build_run(plan, record.dir, env_factory)
        try:
            session = _open(run, record, resume, mode)
            with stop_at_episode_end_on_sigint(session.stop, run.name):
                stopped = _train_to_end(session)
            record.write_evals(run.state.evals)
            record.write_metrics(session.metrics.lines)
            summary = session.summary("running" if stopped else "finished", stopped)
            if stopped is None:
                summary["agent_state_sha256"] = state_sha256(checked_state_dict(run.built.agent))
            record.write_summary(summary)
            return summary
        finally:
            run.close()
