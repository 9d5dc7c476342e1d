"""The ``pisac-bench`` command.

Subcommands:
    tasks        print the protocol table
    env          build a task's environment, step it, and print what it observes
    agents       list the registered agents
    check-agent  drive an agent (a name or module:Class) briefly through the contract
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pisac_bench.errors import AgentError
from pisac_bench.tasks import PROTOCOL_VERSION, TASKS, protocol_hash

__all__ = ["main"]


def _fmt_score(score: tuple[float, float] | None) -> str:
    return "-" if score is None else f"{score[0]:g}±{score[1]:g}"


def format_task_table() -> str:
    """The protocol table as Markdown."""
    header = (
        "| task | action repeat | collect (agent steps) | CEB pre-train (updates) | "
        "updates / agent step | eval every (env steps) | camera | PI-SAC 100k | PI-SAC 500k |"
    )
    lines = [header, "|" + " --- |" * 9]
    for spec in TASKS.values():
        lines.append(
            f"| {spec.name} | {spec.action_repeat} | {spec.initial_collect_agent_steps} | "
            f"{spec.ceb_pretrain_updates} | {spec.updates_per_agent_step} | "
            f"{spec.eval_every_env_steps} | {spec.camera_id} | "
            f"{_fmt_score(spec.paper_pisac_100k)} | {_fmt_score(spec.paper_pisac_500k)} |"
        )
    lines.append("")
    lines.append(f"protocol {PROTOCOL_VERSION}, hash {protocol_hash()}; episodes are 1000 env steps")
    return "\n".join(lines)


def _cmd_tasks(args: argparse.Namespace) -> int:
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
    settings = env.unwrapped.settings  # type: ignore[attr-defined]
    print(f"task {args.task} ({args.obs}), action repeat {settings.action_repeat}")
    print(f"observation space {env.observation_space}; one observation: {obs.shape} {obs.dtype}")
    print(f"action space {env.action_space}")
    print(f"{args.agent_steps} random agent steps = {env_steps} env steps, return {total_reward:.3f}")
    env.close()
    return 0


def _cmd_agents(args: argparse.Namespace) -> int:
    from pisac_bench.agents import agent_names, resolve_agent_class

    for name in agent_names():
        cls = resolve_agent_class(name)
        where = f"{cls.__module__}:{cls.__qualname__}"
        print(f"{name:12s} {where} ({cls.obs_kind}, window {cls.window_agent_steps} agent steps)")
    return 0


def _cmd_check_agent(args: argparse.Namespace) -> int:
    from pisac_bench.agents.smoke import smoke_test_agent

    report = smoke_test_agent(
        args.agent,
        args.task,
        random_agent_steps=args.random_agent_steps,
        agent_steps=args.agent_steps,
        seed=args.seed,
        device=args.device,
        batch_size=args.batch_size,
    )
    print(
        f"agent {report.agent} passed on {report.task}: {report.agent_steps} agent steps, "
        f"{report.updates} updates; last metrics:"
    )
    for key, value in sorted(report.last_metrics.items()):
        print(f"  {key} = {value:.6g}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pisac-bench``."""
    parser = argparse.ArgumentParser(prog="pisac-bench", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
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
    p.add_argument("--batch-size", type=int, default=32, help="windows per update (small for speed)")
    p.add_argument("--random-agent-steps", type=int, default=20)
    p.add_argument("--agent-steps", type=int, default=5, help="agent steps with act + update")
    p.set_defaults(func=_cmd_check_agent)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``pisac-bench``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError) as error:
        print(f"pisac-bench: error: {error}", file=sys.stderr)
        return 2
    except AgentError as error:
        print(f"pisac-bench: agent error: {error}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
