"""How to spend 2 cores on long pixel runs: one 2-thread run, or two 1-thread runs at once?

And does a 1-thread evaluation worker rendering beside a training run cost the run its rate?

Run (about 10 minutes on a 2-core machine, nothing else running)::

    MUJOCO_GL=egl .venv/bin/python benchmarks/run_concurrency.py [--task reacher-easy] \
        [--agent pisac] [--agent-steps 60]

Every case is a separate process that trains a real run as the harness does: a short random
collection (240 agent steps), no pre-training, 10 warm-up agent steps (kernel compilation, the
allocator's heap), then an extension of the same run by ``--agent-steps`` timed training agent
steps; the figure is the summary's ``train_agent_steps_per_s_this_session`` (evaluations excluded).
The cases, each started only after the last has ended:

- ``one 2-thread run``: one process, 2 torch threads;
- ``two 1-thread runs``: two processes at once (seeds 0 and 1), 1 torch thread each; the total is
  the sum of the two rates (their timed windows overlap: each starts its timed part only after both
  have warmed up);
- ``1-thread run alone`` and ``1-thread run + eval worker``: one process with 1 torch thread, alone,
  then beside a process that renders deterministic evaluation episodes of an untrained agent with
  one thread (``LP_NUM_THREADS=1``, 1 torch thread, as the harness's evaluation workers do) for as
  long as the run trains.

The agent setting is the fastest one for the CPU (``pisac_bench.agents.device.bf16_emulation``
decides: bf16 + channels_last + compiled FRN where the CPU has bf16 kernels, else fp32 +
channels_last + compiled FRN). Prints one Markdown table for benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Collection + warm-up end at an episode end (250 agent steps at action repeat 4), where the
#: warm-up's final checkpoint is taken for the timed extension to continue from.
COLLECT_AGENT_STEPS = 240
WARMUP_AGENT_STEPS = 10


def _fastest_options() -> dict[str, bool]:
    import torch

    from pisac_bench.agents.device import bf16_emulation

    bf16 = bf16_emulation(torch.device("cpu")) is None
    return {"bf16": bf16, "channels_last": True, "compile_encoder": True}


def _run_config(args: argparse.Namespace, seed: int, threads: int, agent_steps: int):
    from pisac_bench.harness.run.config import RunConfig

    return RunConfig(
        agent=args.agent,
        task=args.task,
        seed=seed,
        budget_env_steps=(COLLECT_AGENT_STEPS + agent_steps) * _action_repeat(args.task),
        device="cpu",
        agent_config=_fastest_options(),
        initial_collect_agent_steps=COLLECT_AGENT_STEPS,
        pretrain_updates=0,
        eval_every_env_steps=100_000,  # only the evaluation at 0 env steps
        eval_episodes=1,
        eval_workers=0,
        checkpoint_every_env_steps=10**9,
        torch_threads=threads,
    )


def _action_repeat(task: str) -> int:
    from pisac_bench.tasks import TASKS

    return TASKS[task].action_repeat


def _train_worker(args: argparse.Namespace) -> None:
    """One run: warm up, wait for ``--go`` to exist, time the extension, write its rate."""
    from pisac_bench.harness.run.train import train

    run_dir = Path(args.run_dir)
    train(_run_config(args, args.seed, args.threads, WARMUP_AGENT_STEPS), run_dir, progress=False)
    Path(args.ready).touch()
    while not Path(args.go).exists():
        time.sleep(0.05)
    extended = _run_config(args, args.seed, args.threads, WARMUP_AGENT_STEPS + args.agent_steps)
    summary = train(extended, run_dir, progress=False)
    Path(args.out).write_text(json.dumps({"rate": summary["train_agent_steps_per_s_this_session"]}))


def _eval_worker(args: argparse.Namespace) -> None:
    """Render deterministic episodes of an untrained agent with one thread until ``--stop`` exists."""
    import torch

    from pisac_bench.agents import make_agent
    from pisac_bench.agents.checks import checked_act
    from pisac_bench.wrappers import make_env

    torch.set_num_threads(1)
    env = make_env(args.task, obs="pixels")
    agent = make_agent(
        args.agent,
        env.observation_space,
        env.action_space,
        seed=0,
        device="cpu",
        **_fastest_options(),
    )
    agent_steps = 0
    obs, _ = env.reset(seed=123)
    while not Path(args.stop).exists():
        obs, _, terminated, truncated, _ = env.step(
            checked_act(agent, obs, explore=False, action_space=env.action_space)
        )
        agent_steps += 1
        if terminated or truncated:
            obs, _ = env.reset()
    Path(args.out).write_text(json.dumps({"eval_agent_steps": agent_steps}))


def _spawn(args: argparse.Namespace, role: str, work: Path, name: str, **extra: object):
    argv = [
        sys.executable,
        __file__,
        "--role",
        role,
        "--task",
        args.task,
        "--agent",
        args.agent,
        "--agent-steps",
        str(args.agent_steps),
    ]
    for key, value in extra.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    env = dict(os.environ)
    if role == "eval":
        env.update(LP_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return subprocess.Popen(argv + ["--out", str(work / f"{name}.json")], env=env)


def _case(args: argparse.Namespace, work: Path, runs: list[tuple[int, int]], with_eval: bool):
    """``runs``: (seed, threads) per training process; returns their rates (and eval steps/s)."""
    go, stop = work / "go", work / "stop"
    for flag in (go, stop):
        flag.unlink(missing_ok=True)
    procs = []
    for i, (seed, threads) in enumerate(runs):
        procs.append(
            _spawn(
                args,
                "train",
                work,
                f"train{i}",
                seed=seed,
                threads=threads,
                run_dir=work / f"run{i}-{time.time_ns()}",
                ready=work / f"ready{i}",
                go=go,
            )
        )
    while not all((work / f"ready{i}").exists() for i in range(len(runs))):
        if any(p.poll() not in (None, 0) for p in procs):
            raise SystemExit("a training process failed")
        time.sleep(0.1)
    evaluator = _spawn(args, "eval", work, "eval", stop=stop) if with_eval else None
    started = time.perf_counter()
    go.touch()
    for proc in procs:
        if proc.wait() != 0:
            raise SystemExit("a training process failed")
    elapsed = time.perf_counter() - started
    stop.touch()
    eval_rate = None
    if evaluator is not None:
        evaluator.wait()
        eval_rate = json.loads((work / "eval.json").read_text())["eval_agent_steps"] / elapsed
    for i in range(len(runs)):
        (work / f"ready{i}").unlink()
    rates = [json.loads((work / f"train{i}.json").read_text())["rate"] for i in range(len(runs))]
    return rates, eval_rate


def _measure(args: argparse.Namespace) -> None:
    from pisac_bench.doctor import compute_info, cpu_label

    with tempfile.TemporaryDirectory(prefix="run-concurrency-") as tmp:
        work = Path(tmp)
        one2, _ = _case(args, work, [(0, 2)], with_eval=False)
        two1, _ = _case(args, work, [(0, 1), (1, 1)], with_eval=False)
        alone1, _ = _case(args, work, [(0, 1)], with_eval=False)
        beside, eval_rate = _case(args, work, [(0, 1)], with_eval=True)
    options = ", ".join(k for k, v in _fastest_options().items() if v)
    print(
        f"\n{args.agent} on {args.task} ({options}), {args.agent_steps} timed training agent "
        f"steps per process; CPU: {cpu_label(compute_info('cpu'))}\n"
    )
    print("| case | training agent steps/s | total |\n| --- | --- | --- |")
    print(f"| one 2-thread run | {one2[0]:.3f} | {one2[0]:.3f} |")
    print(
        f"| two 1-thread runs at once | {two1[0]:.3f} + {two1[1]:.3f} | {sum(two1):.3f} "
        f"({sum(two1) / one2[0]:.2f}x the 2-thread run) |"
    )
    print(f"| one 1-thread run alone | {alone1[0]:.3f} | {alone1[0]:.3f} |")
    print(
        f"| one 1-thread run + a 1-thread eval worker | {beside[0]:.3f} | {beside[0]:.3f} "
        f"({beside[0] / alone1[0]:.2f}x alone; the worker acted and rendered "
        f"{eval_rate:.1f} agent steps/s) |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--role", choices=["measure", "train", "eval"], default="measure")
    parser.add_argument("--task", default="reacher-easy")
    parser.add_argument("--agent", default="pisac")
    parser.add_argument("--agent-steps", type=int, default=60)
    for name in ("seed", "threads"):
        parser.add_argument(f"--{name}", type=int, default=0)
    for name in ("run-dir", "ready", "go", "stop", "out"):
        parser.add_argument(f"--{name}")
    args = parser.parse_args()
    {"measure": _measure, "train": _train_worker, "eval": _eval_worker}[args.role](args)


if __name__ == "__main__":
    main()
