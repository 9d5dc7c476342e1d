#!/usr/bin/env bash
# The full-protocol pixel runs on a 2-core CPU: one agent, seed 0, cartpole-swingup, 100k env steps
# (1000 random agent steps, PI-SAC's 5000 CEB pre-training steps, 2 gradient steps per agent step,
# an evaluation of 10 episodes every 1000 env steps), with the fastest encoder setting of
# benchmarks/README.md (bf16 autocast, channels_last, compiled FRN layers) and 2 torch threads.
#
#   scripts/cpu_pixel_runs.sh AGENT [MAX_WALL_S]     (AGENT: pisac or sac; default limit 3600 s)
#
# Each invocation trains until the last episode end before MAX_WALL_S seconds, checkpoints and
# stops; running it again (same command, same --torch-threads) continues from the checkpoint,
# bit for bit on CPU. A finished run is reported as such and left alone.
set -euo pipefail
cd "$(dirname "$0")/.."
agent="${1:?usage: scripts/cpu_pixel_runs.sh pisac|sac [MAX_WALL_S]}"
limit="${2:-3600}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
"${PISAC_BENCH:-.venv/bin/pisac-bench}" train --agent "$agent" --task cartpole-swingup --seed 0 \
    --env-steps 100k --torch-threads 2 --max-wall-s "$limit" --progress lines \
    --agent-config bf16=true channels_last=true compile_encoder=true --root results/pixels-cpu
