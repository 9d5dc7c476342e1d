#!/usr/bin/env bash
# Pixel agents on a 2-core CPU: sac and pisac on cartpole-swingup, seeds 0 and 1, each run stopped
# (checkpointed) within MAX_WALL_S seconds of training (default 3600), then the report with
# learning curves.
#
#   scripts/cpu_pixel_runs.sh [ROOT]          (default ROOT: results/pixels-cpu)
#
# Off-protocol, to fit the CPU: evaluations every 2000 env steps with 5 episodes, and PI-SAC's CEB
# pre-training cut from 5000 to 200 gradient steps (each takes seconds here). The agents run with
# bf16 autocast, channels_last and the compiled FRN layers for the conv encoder (the fastest
# setting in benchmarks/README.md). A checkpoint every 2000 env steps; running the script again continues the
# runs from their checkpoints.
set -euo pipefail
cd "$(dirname "$0")/.."
root="${1:-results/pixels-cpu}"
limit="${MAX_WALL_S:-3600}"
bench=.venv/bin/pisac-bench
common=(--tasks cartpole-swingup --seeds 0 1 --env-steps 100k --workers 2 --torch-threads 1
        --max-wall-s "$limit" --agent-config bf16=true channels_last=true compile_encoder=true
        --eval-every-env-steps 2000 --eval-episodes 5 --eval-workers 0 --checkpoint-every-env-steps 2000
        --root "$root" --no-report)
"$bench" sweep --agents sac "${common[@]}"
"$bench" sweep --agents pisac "${common[@]}" --pretrain-updates 200
"$bench" report "$root" --out "$root/report"
