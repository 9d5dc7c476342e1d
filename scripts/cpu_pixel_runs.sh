#!/usr/bin/env bash
# The full-protocol pixel runs on a 2-core CPU: one agent, seed 0, cartpole-swingup, 100k env steps
# (1000 random agent steps, PI-SAC's 5000 CEB pre-training steps, 2 gradient steps per agent step,
# an evaluation of 10 episodes every 1000 env steps), with the fastest encoder setting of
# benchmarks/README.md (bf16 autocast, channels_last, compiled FRN layers) and 2 torch threads.
#
#   scripts/cpu_pixel_runs.sh AGENT [MAX_WALL_S]     (AGENT: pisac or sac; default limit 3600 s)
#   scripts/cpu_pixel_runs.sh pisac-fp32 [MAX_WALL_S]
#
# pisac-fp32 is the precision check: the same pisac run in fp32 (eager, no option), to 10k env
# steps, in results/pixels-cpu-fp32; then
#   pisac-bench track results/pixels-cpu-fp32/pisac/cartpole-swingup/seed_0 \
#       results/pixels-cpu/pisac/cartpole-swingup/seed_0 --env-steps 10k
# says how closely the bf16 run's losses and CEB terms track it.
#
# Each invocation trains until the last episode end before MAX_WALL_S seconds, checkpoints and
# stops; running it again (same command, same --torch-threads) continues from the checkpoint,
# bit for bit on CPU. A finished run is reported as such and left alone.
set -euo pipefail
cd "$(dirname "$0")/.."
agent="${1:?usage: scripts/cpu_pixel_runs.sh pisac|sac|pisac-fp32 [MAX_WALL_S]}"
limit="${2:-3600}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
common=(--task cartpole-swingup --seed 0 --torch-threads 2 --max-wall-s "$limit" --progress lines)
if [ "$agent" = pisac-fp32 ]; then
    exec "${PISAC_BENCH:-.venv/bin/pisac-bench}" train --agent pisac "${common[@]}" --env-steps 10k \
        --root results/pixels-cpu-fp32
fi
# The pisac and sac runs are bf16: on a CPU without bf16 kernels (AVX2 only) every update is about
# 13x slower than in fp32 (benchmarks/README.md), so refuse unless ALLOW_EMULATED_BF16=1.
if [ "${ALLOW_EMULATED_BF16:-0}" != 1 ]; then
    reason=$("${PYTHON:-.venv/bin/python}" -c 'import torch
from pisac_bench.agents.device import bf16_emulation
print(bf16_emulation(torch.device("cpu")) or "")')
    if [ -n "$reason" ]; then
        echo "scripts/cpu_pixel_runs.sh: the $agent run is bf16 (as its records in results/pixels-cpu are)," >&2
        echo "but $reason." >&2
        echo "Run it on a CPU with AVX-512 or AMX, or set ALLOW_EMULATED_BF16=1 to run it here anyway." >&2
        exit 3
    fi
fi
exec "${PISAC_BENCH:-.venv/bin/pisac-bench}" train --agent "$agent" "${common[@]}" --env-steps 100k \
    --agent-config bf16=true channels_last=true compile_encoder=true --root results/pixels-cpu
