"""How far bf16 autocast moves a pixel agent's features and Q values, with the weights held fixed.

    python scripts/bf16_forward_gap.py RUN_DIR [--batches 4] [--batch-size 256]

Loads the checkpoint of the pixel run in ``RUN_DIR`` (its agent weights and its replay buffer) into
two copies of the run's agent, one with ``bf16=false`` and one with ``bf16=true``, draws batches
of observation-action pairs from the replay buffer and prints, per batch, the mean |feature| and the
mean and mean-absolute bf16 - fp32 difference of the conv features and of the critic's Q1. With
the same weights, this is the rounding of the bf16 forward alone; differences between a bf16 run
and an fp32 run of the same seed beyond it come from their training paths drifting apart.
One torch thread; a fixed numpy seed for the batches (``--seed``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from pisac_bench.agents.sac import PixelSAC
from pisac_bench.harness.run.agent_setup import build_agent
from pisac_bench.harness.run.checkpoint import CheckpointError, load_checkpoint
from pisac_bench.replay import replay_for_spaces
from pisac_bench.wrappers import make_env


def main(argv: list[str] | None = None) -> int:
    """Print the gaps per batch; exit status 0, or 2 for a run without a pixel checkpoint."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    try:
        config = json.loads((args.run_dir / "config.json").read_text())
        state, frames = load_checkpoint(args.run_dir / "checkpoint")
    except (OSError, json.JSONDecodeError, CheckpointError) as error:
        print(f"error: {args.run_dir} is not a run with a checkpoint: {error}", file=sys.stderr)
        return 2
    run = config["config"]
    if config["resolved"]["obs_kind"] != "pixels":
        print(f"error: {args.run_dir} is a state run; bf16 covers pixel encoders", file=sys.stderr)
        return 2
    env = make_env(run["task"], obs="pixels", seed=0)
    options = {k: v for k, v in run.get("agent_config", {}).items() if k != "compile_encoder"}
    agents: dict[bool, PixelSAC] = {}
    for bf16 in (False, True):
        agent = build_agent(
            run["agent"],
            env.observation_space,
            env.action_space,
            seed=0,
            device="cpu",
            agent_config={**options, "bf16": bf16},
        ).agent
        if not isinstance(agent, PixelSAC):
            print(f"error: {run['agent']} is not a pixel SAC agent (sac, pisac)", file=sys.stderr)
            return 2
        agent.load_state_dict(state["agent"])
        agents[bf16] = agent
    buffer = replay_for_spaces(
        env.observation_space,
        env.action_space,
        int(run["replay_capacity"]),
        frame_stack=env.settings.frame_stack,
        seed=args.seed,
    )
    replay = {k: (v.numpy() if hasattr(v, "numpy") else v) for k, v in state["replay"].items()}
    buffer.load_state(replay, frames)
    with torch.no_grad():
        for index in range(args.batches):
            batch = buffer.sample(args.batch_size, 2)
            outputs = {}
            for bf16, agent in agents.items():
                features = agent.encode(agent.encoder, batch.obs[:, 0])
                q1, _ = agent.sac.critic(agent.critic_input(features), batch.actions[:, 0])
                outputs[bf16] = features, q1
            d_features = outputs[True][0] - outputs[False][0]
            d_q1 = outputs[True][1] - outputs[False][1]
            print(
                f"batch {index}: |features| {outputs[False][0].abs().mean():.4f}, "
                f"bf16 - fp32 mean {d_features.mean():.2e}, mean abs {d_features.abs().mean():.2e}; "
                f"Q1 fp32 {outputs[False][1].mean():.4f}, bf16 {outputs[True][1].mean():.4f}, "
                f"bf16 - fp32 mean {d_q1.mean():.2e}, mean abs {d_q1.abs().mean():.2e}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
