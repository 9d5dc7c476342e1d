"""What portable numerics costs: a gradient step of each reference agent, portable against fast.

Run (a few minutes on a 2-core machine; give it a quiet core)::

    .venv/bin/python benchmarks/numerics_cost.py [--rounds 5] [--batch 256]

Each case is a fresh process with one torch thread (a mode's settings must be in force before torch
loads): the agent is built as ``pisac-bench train`` builds it, its replay is filled with seeded
random cartpole-shaped observations (pixels ``(9, 84, 84)``, states 5-d, 1 action), one warm-up
update runs (PI-SAC: also one CEB pre-training step), then ``--rounds`` updates are timed one by one
and the median is printed. The cases:

- ``state-sac``: fast and portable (fp32 both; the agent has no encoder options);
- ``sac`` and ``pisac``: fast fp32 eager (the agents' defaults), fast with the fastest encoder
  setting for this CPU (bf16 + channels_last + compiled FRN where the CPU has bf16 kernels, else
  fp32 + channels_last + compiled FRN; ``pisac_bench.agents.device.bf16_emulation`` decides), and
  portable (fp32 eager: bf16 and the compiled kernels are refused there).

Prints one Markdown table for benchmarks/README.md: medians in seconds and the ratio of each to
the fastest fast setting of its agent.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from pisac_bench.numerics import settings_for

_CASE = r"""
import json, statistics, sys, time
import numpy as np, torch
from gymnasium import spaces
from pisac_bench.agents import make_agent, metrics_to_floats
from pisac_bench.numerics import check_in_force, run_kernels
from pisac_bench.replay import ReplayBuffer

agent_name, mode, options, batch, rounds = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
check_in_force(mode)
torch.set_num_threads(1)
rng = np.random.default_rng(0)
actions = spaces.Box(-1, 1, (1,), np.float32)
if agent_name == "state-sac":
    space, frame, stack, dtype = spaces.Box(-np.inf, np.inf, (5,), np.float32), (5,), 1, np.float32
    draw = lambda: rng.normal(size=(5,)).astype(np.float32)
else:
    space, frame, stack, dtype = spaces.Box(0, 255, (9, 84, 84), np.uint8), (3, 84, 84), 3, np.uint8
    draw = lambda: rng.integers(0, 256, (9, 84, 84), dtype=np.uint8)
buf = ReplayBuffer(frame, dtype, 1, 2000, frame_stack=stack, seed=0)
buf.add_reset(draw())
for _ in range(600):
    buf.add_step(rng.uniform(-1, 1, 1), float(rng.uniform()), False, draw())
with run_kernels(mode):
    agent = make_agent(agent_name, space, actions, seed=0, device="cpu", batch_size=batch, **options)
    if agent_name == "pisac":
        metrics_to_floats(agent.pretrain_update(buf.sample(batch, agent.window_agent_steps)))
    metrics_to_floats(agent.update(buf.sample(batch, agent.window_agent_steps)))  # warm-up
    times = []
    for _ in range(rounds):
        sample = buf.sample(batch, agent.window_agent_steps)
        start = time.perf_counter()
        metrics_to_floats(agent.update(sample))
        times.append(time.perf_counter() - start)
print(json.dumps({"median_s": statistics.median(times), "cpu_capability": torch.backends.cpu.get_cpu_capability()}))
"""


def _fastest_pixel_options() -> dict[str, bool]:
    import torch

    from pisac_bench.agents.device import bf16_emulation

    native_bf16 = bf16_emulation(torch.device("cpu")) is None
    return {"bf16": native_bf16, "channels_last": True, "compile_encoder": True}


def _time(agent: str, mode: str, options: dict, batch: int, rounds: int) -> float:
    env = {k: v for k, v in os.environ.items() if k not in settings_for("portable")}
    env.update(settings_for(mode), OMP_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, "-c", _CASE, agent, mode, json.dumps(options), str(batch), str(rounds)],
        env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    if done.returncode != 0:
        sys.exit(f"{agent} {mode} {options}: failed\n{done.stderr[-3000:]}")
    return float(json.loads(done.stdout.strip().splitlines()[-1])["median_s"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--batch", type=int, default=256)
    args = parser.parse_args()
    fastest = _fastest_pixel_options()
    cases = [("state-sac", "fast", {}), ("state-sac", "portable", {})]
    for agent in ("sac", "pisac"):
        cases += [(agent, "fast", {}), (agent, "fast", fastest), (agent, "portable", {})]
    medians = {}
    for agent, mode, options in cases:
        medians[(agent, mode, json.dumps(options))] = _time(
            agent, mode, options, args.batch, args.rounds
        )
        print(
            f"{agent} {mode} {options}: {medians[(agent, mode, json.dumps(options))]:.3f} s",
            file=sys.stderr,
        )
    print(f"| agent | numerics | options | update (median of {args.rounds}, s) | × the fastest fast |")
    print("| --- | --- | --- | --- | --- |")
    for agent in ("state-sac", "sac", "pisac"):
        best = min(v for (a, m, _), v in medians.items() if a == agent and m == "fast")
        for (a, mode, options), seconds in medians.items():
            if a == agent:
                shown = (
                    ", ".join(f"{k}={v}" for k, v in json.loads(options).items()) or "defaults (fp32)"
                )
                print(f"| {agent} | {mode} | {shown} | {seconds:.3f} | {seconds / best:.2f} |")


if __name__ == "__main__":
    main()
