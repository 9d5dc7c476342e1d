"""Sweeps: agents x tasks x seeds, in a local process pool (the default) or as Ray tasks.

Each run has its own directory ``ROOT/<agent>/<task>/seed_<N>``; a finished run is skipped, an
interrupted one resumes from its checkpoint, so re-running a sweep completes it.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import os
import re
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pisac_bench.errors import AgentError
from pisac_bench.harness.evaluation.episodes import worker_context
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.records.store import is_remote, join_root
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.ray_preflight import check_root_is_shared
from pisac_bench.harness.run.resume import plan_resume
from pisac_bench.numerics import settings_for

__all__ = ["SweepResult", "check_sweep_plan", "default_run_dir", "plan_sweep", "run_sweep"]


def agent_slug(agent: str) -> str:
    """A directory-safe name for an agent (``pkg.mod:Class`` -> ``pkg.mod_Class``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", agent)


def default_run_dir(root: str | Path, agent: str, task: str, seed: int) -> Any:
    """``ROOT/<agent>/<task>/seed_<N>``: a path, or a URI under a store's root URI."""
    return join_root(root, agent_slug(agent), task, f"seed_{seed}")


def _finished_before(run_dir: str, config: RunConfig) -> bool:
    """Whether the run is finished with at least ``config``'s budget (its record read where it is)."""
    from pisac_bench.harness.run.remote_run import local_view

    if is_remote(run_dir):
        from pisac_bench.harness.records.store import RemoteStore

        if RemoteStore(run_dir).read_bytes("config.json") is None:
            return False
    with local_view(run_dir) as local:
        return plan_resume(RunRecord(local), config).action == "finished"


@dataclass
class SweepResult:
    """What happened to one run of a sweep.

    ``outcome`` is finished, skipped (already finished), stopped (at its wall-time limit,
    checkpointed: re-run the sweep to continue it), failed, or superseded (an attempt that lost
    its run to a retry elsewhere: that retry's result is the run's).
    """

    agent: str
    task: str
    seed: int
    run_dir: str
    outcome: str
    detail: str = ""


def plan_sweep(
    agents: Sequence[str],
    tasks: Sequence[str],
    seeds: Sequence[int],
    template: RunConfig,
    root: str | Path,
) -> list[tuple[RunConfig, Path]]:
    """The runs of the grid, each with its directory, every one checked before any starts.

    Raises:
        ValueError: a run of the grid that cannot start (:func:`check_sweep_plan`).
    """
    plan = []
    for agent in agents:
        for task in tasks:
            for seed in seeds:
                config = dataclasses.replace(template, agent=agent, task=task, seed=seed)
                plan.append((config, default_run_dir(root, agent, task, seed)))
    check_sweep_plan(plan)
    return plan


def check_sweep_plan(plan: Sequence[tuple[RunConfig, Any]]) -> None:
    """Refuse a grid in which a run cannot start, before any run of it starts.

    Each run is resolved as ``train`` resolves it (:func:`~pisac_bench.harness.run.plan.plan_run`,
    which builds and writes nothing): an unknown agent or task, a bad seed, count or option. Two
    runs with one directory are refused too (a seed given twice). Without this a typo in the last
    agent of a grid would fail only after the runs before it had trained, hours later. What fails at
    run time (a broken agent, a NaN, a full disk) is still one failed run while the others go on.

    Raises:
        ValueError: naming each run that cannot start and why, runs with the same reason together
            (an agent whose module raises on import among them).
    """
    from pisac_bench.harness.run.plan import plan_run

    reasons: dict[str, list[str]] = {}
    seen: dict[str, str] = {}
    for config, run_dir in plan:
        name = f"{config.agent} {config.task} seed {config.seed}"
        if str(run_dir) in seen:
            other = seen[str(run_dir)]
            twice = "given twice" if other == name else f"the same run directory as {other}"
            reasons.setdefault(f"{twice} ({run_dir})", []).append(name)
            continue
        seen[str(run_dir)] = name
        try:
            plan_run(config)
        except (ValueError, TypeError, AgentError) as error:
            reasons.setdefault(str(error), []).append(name)
    if reasons:
        bad = sum(len(names) for names in reasons.values())
        lines = [f"  {', '.join(names)}: {reason}" for reason, names in reasons.items()]
        raise ValueError(
            f"the sweep was not started: {bad} of its {len(plan)} runs cannot start\n"
            + "\n".join(lines)
            + "\nfix the agents, tasks, seeds or options named above and run the sweep again"
        )


def run_memory_bytes(config: RunConfig) -> int:
    """The memory one run asks Ray for: its replay buffer at capacity, plus 2 GB for the rest.

    Pixel runs store one 3x84x84 frame per slot (21,168 bytes: 2.1 GB at the protocol's 100k
    slots); state runs a few hundred bytes. Ray then places no more runs on a node than fit.

    >>> round(run_memory_bytes(RunConfig(agent="sac", task="cartpole-swingup")) / 1e9, 2)
    4.12
    >>> round(run_memory_bytes(RunConfig(agent="state-sac", task="cartpole-swingup")) / 1e9, 2)
    2.0
    """
    from pisac_bench.agents import resolve_agent_class
    from pisac_bench.harness.run.config import REPLAY_CAPACITY

    capacity = int(config.replay_capacity or REPLAY_CAPACITY)
    pixels = getattr(resolve_agent_class(config.agent), "obs_kind", "pixels") == "pixels"
    per_slot = 3 * 84 * 84 + 40 if pixels else 0
    return 2 * 10**9 + capacity * per_slot


def ray_resources(config: RunConfig, cluster_gpus: float) -> dict[str, int]:
    """The Ray resources one run asks for: its torch threads as CPUs, and a GPU when it uses one.

    A run uses a GPU with ``--device cuda...``, or with the automatic device on a cluster that has
    GPUs. Ray hides the GPUs from a task that asks for none (``CUDA_VISIBLE_DEVICES=""``), so a run that
    should train on a GPU must ask for it.

    Example:
        >>> from pisac_bench.harness.run.config import RunConfig
        >>> ray_resources(RunConfig(agent="pisac", task="cartpole-swingup"), cluster_gpus=4)
        {'num_cpus': 1, 'num_gpus': 1}
        >>> ray_resources(RunConfig(agent="pisac", task="cartpole-swingup", device="cpu"), 4)
        {'num_cpus': 1, 'num_gpus': 0}
    """
    device = (config.device or "auto").lower()
    wants_gpu = device.startswith("cuda") or (device == "auto" and cluster_gpus > 0)
    return {"num_cpus": int(config.torch_threads or 1), "num_gpus": 1 if wants_gpu else 0}


def _run_one(
    config: RunConfig, run_dir: str, progress: str, env_factory: Callable[..., Any] | None = None
) -> SweepResult:
    from pisac_bench.harness.run.remote_run import RunSuperseded
    from pisac_bench.harness.run.train import TrainingFailed, train

    base = (config.agent, config.task, config.seed, run_dir)
    try:
        # Finished with at least this budget: skipped. With a smaller one: extended (or run again).
        finished_before = _finished_before(run_dir, config)
        summary = train(config, run_dir, progress=progress, env_factory=env_factory)
    except TrainingFailed as error:
        return SweepResult(*base, "failed", str(error))
    except RunSuperseded as error:  # a zombie attempt: the retry that won goes on
        return SweepResult(*base, "superseded", str(error))
    except (ValueError, RuntimeError) as error:  # RunDirBusy too: another process owns run_dir
        return SweepResult(*base, "failed", f"{type(error).__name__}: {error}")
    except OSError as error:  # a StorageError names the path and what to do
        return SweepResult(*base, "failed", f"storage: {error}")
    except Exception as error:  # never an aborted sweep: the other runs go on
        return SweepResult(*base, "failed", f"unexpected {type(error).__name__}: {error}")
    if finished_before:
        return SweepResult(*base, "skipped", "already finished")
    if summary.get("status") != "finished":
        return SweepResult(*base, "stopped", str(summary.get("reason")))
    milestones = ", ".join(f"{k}: {v:.1f}" for k, v in summary.get("milestones", {}).items())
    return SweepResult(*base, "finished", milestones)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into ``KeyboardInterrupt`` in the main thread (elsewhere: no change)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run_pool(
    plan: list[tuple[RunConfig, Path]],
    workers: int,
    done: Callable[[SweepResult], None],
    progress: str,
    env_factory: Callable[..., Any] | None,
) -> None:
    """The runs in a pool of ``workers`` processes.

    If the sweep is interrupted (Ctrl-C, ``kill``), the worker processes are terminated with it,
    not left training as orphans; their runs continue from their last checkpoints when the sweep
    is run again.
    """
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=worker_context())
    try:
        with _sigterm_as_interrupt():
            futures = [
                pool.submit(_run_one, config, str(run_dir), progress, env_factory)
                for config, run_dir in plan
            ]
            for future in concurrent.futures.as_completed(futures):
                done(future.result())
    except BaseException:
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _run_ray(
    plan: list[tuple[RunConfig, Path]],
    done: Callable[[SweepResult], None],
    progress: str,
    address: str | None,
    env_factory: Callable[..., Any] | None,
    max_retries: int = 3,
) -> None:
    """The runs as Ray tasks, each asking for its CPUs, GPU and memory.

    The resources are :func:`ray_resources` and :func:`run_memory_bytes`; a task whose worker or
    node dies is retried ``max_retries`` times, and resumes from its run's last checkpoint.
    """
    try:
        import ray
    except ImportError:
        raise ValueError("the ray backend needs ray: pip install 'pisac-bench[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as error:  # RayError is an Exception
            raise ValueError(
                f"cannot start or reach the Ray cluster {address or '(local)'}: {error}"
            ) from None
        except Exception as error:
            if type(error).__module__.startswith("ray"):
                raise ValueError(
                    f"cannot start or reach the Ray cluster {address or '(local)'}: {error}"
                ) from None
            raise
    try:
        if plan:  # ROOT/AGENT/TASK/seed_N: the root is three levels up from a run
            run_dir = str(plan[0][1])
            root = run_dir.rstrip("/").rsplit("/", 3)[0]
            check_root_is_shared(ray, root, address)
        cluster_gpus = float(ray.cluster_resources().get("GPU", 0.0))
        pending = []
        which = {}
        for config, run_path in plan:
            resources = ray_resources(config, cluster_gpus)
            remote = ray.remote(
                num_cpus=resources["num_cpus"],
                num_gpus=resources["num_gpus"],
                memory=run_memory_bytes(config),
                max_retries=max_retries,  # a lost node: the retry resumes from the last commit
                retry_exceptions=False,
                # A worker process starts with its node's environment: a mode's settings go with
                # the task so that they are in force before the worker's torch loads.
                **_runtime_env(config),
            )(_run_one)
            ref = remote.remote(config, str(run_path), progress, env_factory)
            which[ref] = (config, str(run_path))
            pending.append(ref)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                done(ray.get(ready[0]))
            except Exception as error:  # a RayError, the last retry's node loss: that run failed
                config, run_dir = which[ready[0]]
                base = (config.agent, config.task, config.seed, run_dir)
                done(SweepResult(*base, "failed", f"{type(error).__name__}: {error}"))
    finally:
        if started_here:
            ray.shutdown()


def _runtime_env(config: RunConfig) -> dict[str, Any]:
    """The Ray task options that carry ``config``'s numerics settings to its worker (none: {}).

    >>> _runtime_env(RunConfig("state-sac", "cartpole-swingup", numerics="portable"))["runtime_env"]["env_vars"]["MKL_CBWR"]
    'COMPATIBLE'
    """
    settings = settings_for(config.numerics)
    return {"runtime_env": {"env_vars": settings}} if settings else {}


def run_sweep(
    plan: list[tuple[RunConfig, Path]],
    *,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    on_result: Any = None,
    progress: str = "lines",
    env_factory: Callable[..., Any] | None = None,
    max_retries: int = 3,
) -> list[SweepResult]:
    """Run every planned run; ``on_result(result)`` is called as each ends.

    ``env_factory`` builds the envs as ``make_env`` does (the default); with process workers or
    Ray it must be picklable (a module-level function).

    ``progress``: ``lines`` (each run writes a line per evaluation to stderr, prefixed with its
    agent, task and seed; with Ray, to the workers' logs) or ``off``.
    """
    if progress not in ("lines", "off"):
        raise ValueError(f"a sweep's progress must be 'lines' or 'off', got {progress!r}")
    results: list[SweepResult] = []

    def done(result: SweepResult) -> None:
        results.append(result)
        if on_result is not None:
            on_result(result)

    if backend == "local":
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if workers > 1:  # share the cores: oversubscribed torch threads spin and stall each other
            share = max(1, (os.cpu_count() or 1) // workers)
            plan = [
                (c if c.torch_threads else dataclasses.replace(c, torch_threads=share), d)
                for c, d in plan
            ]
        if workers == 1:
            for config, run_dir in plan:
                done(_run_one(config, str(run_dir), progress, env_factory))
            return results
        _run_pool(plan, workers, done, progress, env_factory)
        return results
    if backend == "ray":
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        _run_ray(plan, done, progress, address, env_factory, max_retries)
        return results
    raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
