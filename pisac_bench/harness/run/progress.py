"""What a run tells its user while it trains, and when it stops for its wall-time limit.

A bar or a line per evaluation, with the training rate and the time left.

Everything here is about this session's wall time, on the monotonic clock (``time.monotonic()``: a
system clock that jumps moves neither the wall-time limit nor the time left), never about results.
"""

from __future__ import annotations

import collections
import sys
import time
from collections.abc import Iterable
from typing import Any

__all__ = [
    "PROGRESS_MODES",
    "ProgressReporter",
    "RunClock",
    "progress_line",
    "progress_mode",
    "thread_change_warning",
    "wall_limit_reached",
]

PROGRESS_MODES = ("auto", "bar", "lines", "off")
"""How a run reports progress: ``bar`` a tqdm bar; ``lines`` one line per evaluation on stderr
(for log files and sweeps); ``off`` nothing; ``auto`` the bar on a terminal, else lines."""


def progress_mode(progress: bool | str | None) -> str:
    """The mode ``bar``, ``lines`` or ``off`` of a run.

    ``progress`` is a :data:`PROGRESS_MODES` name, or True (bar), False (off), None (auto).

    >>> progress_mode(False), progress_mode("lines")
    ('off', 'lines')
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

    A rate under 10 gets two decimals, so that a pixel run on a CPU (0.62) shows its changes:

    >>> progress_line("sac reacher-easy seed 0", 40000, 100000, 558.2, 0.6214, None)
    'sac reacher-easy seed 0: 40,000/100,000 env steps (40%), eval return 558.2, 0.62 training agent steps/s'
    """
    share = 100.0 * env_steps / budget_env_steps if budget_env_steps else 100.0
    line = f"{name}: {env_steps:,}/{budget_env_steps:,} env steps ({share:.0f}%), eval return {mean_return:.1f}"
    if train_agent_steps_per_s:
        decimals = 2 if train_agent_steps_per_s < 10 else 1
        line += f", {train_agent_steps_per_s:.{decimals}f} training agent steps/s"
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


class RunClock:
    """This session's wall time of a run: training agent steps, evaluations, episodes.

    Training agent steps are those after the collection (act, env step, store, updates).

    >>> clock = RunClock(limit_s=None)
    >>> clock.add_train_agent_step(0.5); clock.add_train_agent_step(1.5)
    >>> clock.add_eval(30.0)
    >>> clock.train_agent_steps_per_s()
    1.0
    >>> clock.left_s(left_agent_steps=100, left_evals=2)  # 100 s of steps + 2 evaluations
    160.0
    """

    def __init__(self, limit_s: float | None) -> None:
        self.started = time.monotonic()
        self.limit_s = limit_s
        self.train_agent_steps = 0
        self.train_wall_s = 0.0
        self.eval_wall_s = 0.0
        self.evals = 0
        self._recent_episode_wall_s: collections.deque[float] = collections.deque(maxlen=2)
        self._episode_started = self.started
        self._excluded_s = 0.0

    def elapsed_s(self) -> float:
        """Seconds since the run started in this session."""
        return time.monotonic() - self.started

    def add_train_agent_step(self, wall_s: float) -> None:
        """Count one training agent step that took ``wall_s`` seconds."""
        self.train_agent_steps += 1
        self.train_wall_s += wall_s

    def add_eval(self, wall_s: float) -> None:
        """Count one evaluation that took ``wall_s`` seconds."""
        self.evals += 1
        self.eval_wall_s += wall_s

    def train_agent_steps_per_s(self) -> float | None:
        """The training rate of this session (None before the first training agent step)."""
        return self.train_agent_steps / self.train_wall_s if self.train_wall_s > 0 else None

    def left_s(self, left_agent_steps: int, left_evals: int) -> float | None:
        """The estimated seconds to the budget, from this session's rates (None: no rate yet)."""
        rate = self.train_agent_steps_per_s()
        if not rate:
            return None
        per_eval = self.eval_wall_s / self.evals if self.evals else 0.0
        return left_agent_steps / rate + left_evals * per_eval

    def exclude_from_episode(self, wall_s: float) -> None:
        """Leave ``wall_s`` of this episode out of the estimate of the next episodes.

        For pre-training, which happens once: counted in, it would make the run stop as if every
        episode took that long.
        """
        self._excluded_s += wall_s

    def episode_ended(self) -> bool:
        """Record an episode end; whether the run stops here for its wall-time limit.

        >>> clock = RunClock(limit_s=600.0)
        >>> clock._episode_started -= 3600.0  # an episode that took an hour...
        >>> clock.exclude_from_episode(3590.0)  # ...of which pre-training took 3590 s
        >>> clock.episode_ended()  # the next one is estimated at 10 s: the run goes on
        False
        """
        now = time.monotonic()
        self._recent_episode_wall_s.append(now - self._episode_started - self._excluded_s)
        self._episode_started, self._excluded_s = now, 0.0
        return wall_limit_reached(now - self.started, self._recent_episode_wall_s, self.limit_s)

    def stop_reason(self, env_steps: int, where: str = "at an episode end") -> str:
        """The summary's reason of a run that stopped for its wall-time limit.

        ``where``: ``at an episode end``, or where in the pre-training (a stop between its chunks).
        """
        ahead = "episode" if where == "at an episode end" else "chunk of pre-training steps"
        place = "" if where == "at an episode end" else f" {where}"
        return (
            f"stopped for the wall-time limit of {self.limit_s:g} s{place} at {env_steps} env steps, "
            f"after {self.elapsed_s():.0f} s (the next {ahead} would end past the limit; "
            "checkpointed); run the same command again to continue"
        )

    def summary_fields(self) -> dict[str, Any]:
        """The summary's fields of this session's timing."""
        return {
            "wall_s_this_session": self.elapsed_s(),
            "train_agent_steps_per_s_this_session": self.train_agent_steps_per_s(),
            "eval_wall_s_this_session": self.eval_wall_s,
        }


def pretraining_line(name: str, done_updates: int, total_updates: int, s_per_update: float) -> str:
    """A progress line during a long pre-training, which makes no env steps and no evaluation.

    >>> pretraining_line("pisac cheetah-run seed 0", 3000, 10000, 0.62)
    'pisac cheetah-run seed 0: pre-training 3,000/10,000 steps (30%), 0.62 s a step, about 72 min left'
    """
    share = 100.0 * done_updates / total_updates if total_updates else 100.0
    left_min = (total_updates - done_updates) * s_per_update / 60.0
    return (
        f"{name}: pre-training {done_updates:,}/{total_updates:,} steps ({share:.0f}%), "
        f"{s_per_update:.2f} s a step, about {left_min:.0f} min left"
    )


class ProgressReporter:
    """A tqdm bar (mode ``bar``), a line per evaluation on stderr (``lines``), or nothing (``off``)."""

    def __init__(self, mode: str, name: str, budget_env_steps: int, env_steps: int) -> None:
        from tqdm import tqdm

        self.mode, self.name, self.budget_env_steps = mode, name, budget_env_steps
        self.env_steps = env_steps
        """Env steps the bar has reached."""
        self._bar = tqdm(
            total=budget_env_steps,
            initial=env_steps,
            unit="env step",
            unit_scale=True,
            disable=mode != "bar",
            desc=name,
            dynamic_ncols=True,
        )

    def advance(self, env_steps: int) -> None:
        """The run took ``env_steps`` more env steps."""
        self.env_steps += env_steps
        self._bar.update(env_steps)

    def evaluated(
        self,
        env_steps: int,
        mean_return: float,
        train_agent_steps_per_s: float | None,
        left_s: float | None,
    ) -> None:
        """An evaluation at ``env_steps`` gave ``mean_return`` (a rate of None: none to show).

        A bar behind ``env_steps`` (a loop that reports only its evaluations) moves up to it.
        """
        if env_steps > self.env_steps:
            self.advance(env_steps - self.env_steps)
        if self.mode == "lines":
            line = progress_line(
                self.name, env_steps, self.budget_env_steps, mean_return, train_agent_steps_per_s, left_s
            )
            print(line, file=sys.stderr, flush=True)
        self._bar.set_postfix(
            {
                "agent steps/s": f"{train_agent_steps_per_s or 0.0:.1f}",
                "eval return": f"{mean_return:.1f}",
            }
        )

    def pretrained(self, done_updates: int, total_updates: int, s_per_update: float) -> None:
        """A chunk of the pre-training is done: a line every 1000 steps (and at its end)."""
        self._bar.set_postfix({"pre-training": f"{done_updates}/{total_updates}"})
        if self.mode == "lines" and (done_updates % 1000 == 0 or done_updates == total_updates):
            line = pretraining_line(self.name, done_updates, total_updates, s_per_update)
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        """Close the bar."""
        self._bar.close()
