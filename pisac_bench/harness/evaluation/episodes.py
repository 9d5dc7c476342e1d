"""Evaluation: N episodes of the deterministic policy, each reset with its own seed.

Episodes run sequentially in this process, or in parallel in worker processes that each hold one
environment (started with ``forkserver`` or ``spawn``, never ``fork``: dm_control rendering under EGL
or OSMesa hangs in forked children). The agent stays in this process (and acts with one torch
thread, :data:`~pisac_bench.harness.evaluation.run_evals.EVAL_ACT_TORCH_THREADS`); workers only step and render,
so several frames render at once. Each episode's seed fixes its initial state and the
policy is deterministic, so parallel and sequential evaluation give the same returns.

Each worker renders with one thread (Mesa llvmpipe's ``LP_NUM_THREADS=1``, and one OpenMP/MKL thread
for any library that would start a pool), unless the user set those variables: workers that each
started a pool of one thread per core got in each other's way (2 workers on 2 cores were 1.09x
faster than sequential; with one render thread each, pipelining and the policy acting with one torch
thread, 1.3-1.55x, against a bound of 1.64x set by the renderer: see benchmarks/README.md).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import wait
from typing import Any

import numpy as np

__all__ = [
    "WORKER_THREAD_ENV",
    "EnvSpec",
    "EvalWorkerPool",
    "evaluate_sequential",
    "make_eval_env",
    "worker_context",
]

#: ``(task, obs_kind, overrides)``: what ``make_env`` needs to build an evaluation env.
EnvSpec = tuple[str, str, dict[str, Any]]
Policy = Callable[[np.ndarray], np.ndarray]


def make_eval_env(spec: EnvSpec, env_factory: Callable[..., Any] | None = None) -> Any:
    """The env of ``spec``, built by ``env_factory`` (default ``make_env``) with no seed of its own.

    ``env_factory`` is called as ``make_env`` is; a worker process gets it by pickling (a module-level
    function).
    """
    task, obs_kind, overrides = spec
    if obs_kind not in ("pixels", "states"):
        raise ValueError(f"obs kind must be 'pixels' or 'states', got {obs_kind!r}")
    if env_factory is None:
        from pisac_bench.wrappers import make_env

        env_factory = make_env
    return env_factory(task, obs=obs_kind, **overrides)  # type: ignore[arg-type]


def run_episode(env: Any, policy: Policy, seed: int) -> float:
    """The return of one episode from ``reset(seed=seed)``."""
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        done = terminated or truncated
    return total


def evaluate_sequential(env: Any, policy: Policy, seeds: Sequence[int]) -> list[float]:
    """Returns of one episode per seed, in order, in this process."""
    return [run_episode(env, policy, seed) for seed in seeds]


def worker_context() -> Any:
    """``forkserver`` where available (Linux), else ``spawn``; never ``fork``."""
    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


#: Thread counts of an evaluation worker, set before its renderer starts (the user's settings win).
WORKER_THREAD_ENV = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _worker(conn: Any, spec: EnvSpec, env_factory: Callable[..., Any] | None) -> None:
    # The pool's owner stops its workers; a Ctrl-C at the terminal (sent to the whole process
    # group) must not kill them under a run that stops at its episode end.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name, value in WORKER_THREAD_ENV.items():
        os.environ.setdefault(name, value)
    try:
        env = make_eval_env(spec, env_factory)
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ready", None))
    while True:
        try:
            command, payload = conn.recv()
        except (EOFError, OSError):  # the owner is gone (killed): nothing to report to
            return
        try:
            if command == "reset":
                obs, _ = env.reset(seed=payload)
                conn.send(("ok", obs))
            elif command == "step":
                obs, reward, terminated, truncated, _ = env.step(payload)
                conn.send(("ok", (obs, float(reward), bool(terminated or truncated))))
            elif command == "close":
                env.close()
                conn.send(("ok", None))
                return
        except Exception:
            conn.send(("error", traceback.format_exc()))


class EvalWorkerPool:
    """Worker processes that each hold one evaluation env; episodes run in lock step.

    Example:
        >>> pool = EvalWorkerPool(("cartpole-swingup", "states", {}), workers=2)
        >>> returns = pool.evaluate(lambda obs: np.zeros(1, np.float32), seeds=[1, 2])
        >>> pool.close()
        >>> len(returns)
        2
    """

    def __init__(
        self, spec: EnvSpec, workers: int, env_factory: Callable[..., Any] | None = None
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        ctx = worker_context()
        self._conns, self._procs = [], []
        for _ in range(workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, spec, env_factory), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for conn in self._conns:
            self._receive(conn)

    @staticmethod
    def _receive(conn: Any) -> Any:
        try:
            status, payload = conn.recv()
        except EOFError:
            raise RuntimeError("an evaluation worker died (see its output above)") from None
        if status == "error":
            raise RuntimeError(f"evaluation environment error in a worker:\n{payload}")
        return payload

    @property
    def workers(self) -> int:
        """Number of worker processes."""
        return len(self._conns)

    def evaluate(self, policy: Policy, seeds: Sequence[int]) -> list[float]:
        """Returns of one episode per seed (in the order of ``seeds``).

        Pipelined: each worker's next action is sent as soon as its observation arrives (whichever
        worker is ready first), so the others keep stepping and rendering while the policy acts; a
        worker whose episode ends starts the next seed at once.
        """
        returns: list[float] = [0.0] * len(seeds)
        pending = iter(range(len(seeds)))
        episode: dict[Any, int] = {}  # worker connection -> index of the seed it runs
        starting: set[Any] = set()  # connections whose next message is a reset's observation
        for conn, index in zip(self._conns, pending, strict=False):
            conn.send(("reset", int(seeds[index])))
            episode[conn] = index
            starting.add(conn)
        while episode:
            ready: list[Any] = wait(list(episode))
            for conn in ready:
                if conn in starting:
                    starting.discard(conn)
                    obs = self._receive(conn)
                else:
                    obs, reward, done = self._receive(conn)
                    returns[episode[conn]] += reward
                    if done:
                        following = next(pending, None)
                        if following is None:
                            del episode[conn]
                        else:
                            conn.send(("reset", int(seeds[following])))
                            episode[conn] = following
                            starting.add(conn)
                        continue
                conn.send(("step", policy(obs)))
        return returns

    def close(self) -> None:
        """Stop the workers."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
                conn.recv()
            except (OSError, EOFError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
        self._conns, self._procs = [], []

    def __enter__(self) -> EvalWorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
