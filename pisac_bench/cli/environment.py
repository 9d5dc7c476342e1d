"""``pisac-bench tasks | env | agents | check-agent``: the protocol table, an env, the agents."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_parsers"]


def _cmd_tasks(args: argparse.Namespace) -> int:
    from pisac_bench.tasks import format_task_table

    print(format_task_table())
    return 0


def _cmd_env(args: argparse.Namespace) -> int:
    from pisac_bench.wrappers import make_env

    env = make_env(args.task, obs=args.obs, seed=args.seed)
    obs, _ = env.reset()
    total_reward, env_steps = 0.0, 0
    env.action_space.seed(args.seed)
    for _ in range(args.agent_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total_reward += float(reward)
        env_steps += info["env_steps"]
        if terminated or truncated:
            obs, _ = env.reset()
    print(f"task {args.task} ({args.obs}), action repeat {env.settings.action_repeat}")
    print(f"observation space {env.observation_space}; one observation: {obs.shape} {obs.dtype}")
    print(f"action space {env.action_space}")
    print(f"{args.agent_steps} random agent steps = {env_steps} env steps, return {total_reward:.3f}")
    env.close()
    return 0


def _cmd_agents(args: argparse.Namespace) -> int:
    from pisac_bench.agents import agent_names, resolve_agent_class
    from pisac_bench.agents.checks import class_path

    names = agent_names()
    width = max(len(name) for name in names)
    for name in names:
        cls = resolve_agent_class(name)
        where = class_path(cls)
        print(f"{name:{width}s} {where} ({cls.obs_kind}, window {cls.window_agent_steps} agent steps)")
    return 0


def _cmd_check_agent(args: argparse.Namespace) -> int:
    from pisac_bench.agents.device import torch_threads
    from pisac_bench.harness.run.check_agent import check_agent
    from pisac_bench.harness.run.options import key_values
    from pisac_bench.validation import positive_int

    if args.torch_threads is not None:
        torch_threads(positive_int(args.torch_threads, "--torch-threads"))
    report = check_agent(
        args.agent,
        args.task,
        random_agent_steps=args.random_agent_steps,
        agent_steps=args.agent_steps,
        seed=args.seed,
        device=args.device,
        agent_config=key_values(args.agent_config, "--agent-config"),
    )
    print(
        f"agent {report.agent} passed on {report.task} ({report.device}): {report.agent_steps} "
        f"agent steps, {report.updates} updates; last metrics:"
    )
    for key, value in sorted(report.last_metrics.items()):
        print(f"  {key} = {value:.6g}")
    print(
        "run context: bound (bind_run_context)"
        if report.binds_run_context
        else "run context: not taken (no bind_run_context; see docs/agents.md)"
    )
    if report.device_findings:
        print(
            "on a GPU, these calls in update would wait for the device or make tensors on the "
            "default device (pass device= to factories; keep values as tensors):"
        )
        for finding in report.device_findings:
            print(f"  {finding}")
    else:
        print("device: update reads nothing back to the host and makes no tensor on the default device")
    return 0


def add_parsers(sub: Any) -> None:
    """The subcommands tasks, env, agents and check-agent."""
    p = sub.add_parser("tasks", help="print the protocol table")
    p.set_defaults(func=_cmd_tasks)
    p = sub.add_parser("env", help="build a task's env, take random steps, print observations")
    p.add_argument("task", help="a benchmark task, e.g. cheetah-run")
    p.add_argument("--obs", choices=["pixels", "states"], default="pixels")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--agent-steps", type=int, default=10, help="random agent steps to take")
    p.set_defaults(func=_cmd_env)
    p = sub.add_parser("agents", help="list the registered agents")
    p.set_defaults(func=_cmd_agents)
    p = sub.add_parser("check-agent", help="drive an agent briefly through the contract")
    p.add_argument("agent", help="a registered name (pisac, sac, state-sac) or package.module:Class")
    p.add_argument("--task", default="cartpole-swingup")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="cpu, cuda, cuda:N (default: CUDA when present)")
    p.add_argument(
        "--agent-config",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="agent options, as train takes them (e.g. batch_size=32 for a quicker check)",
    )
    p.add_argument("--random-agent-steps", type=int, default=20)
    p.add_argument("--agent-steps", type=int, default=5, help="agent steps with act + update")
    p.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch intra-op threads of the check, as train takes them (default: torch's, one per core)",
    )
    p.set_defaults(func=_cmd_check_agent)
