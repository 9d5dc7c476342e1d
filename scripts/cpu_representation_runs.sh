#!/usr/bin/env bash
# Short CPU runs of the Representation PI-SAC variants and a cartpole balance -> swingup transfer,
# under the representation protocol (action repeat 2, 1000 initial collection agent steps, no CEB
# pre-training): evidence that they train and that their records, reports and leaderboard entries
# are right, not scores (the full-budget experiments are GPU jobs, see scripts/gpu_check.sh).
#
#   scripts/cpu_representation_runs.sh [ROOT]        (default ROOT: results/representation-cpu)
#
# Each run: seed 0, 4000 env steps (1000 random agent steps, then 1000 agent steps of 2 updates at
# batch 32), evaluations of 2 episodes every 1000 env steps (off-protocol: short, not comparable),
# one torch thread, sequential evaluation. The transfer target starts from the source's frozen
# representation (its checkpoint, which stays on this machine). Runs already finished are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
root="${1:-results/representation-cpu}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
bench="${PISAC_BENCH:-.venv/bin/pisac-bench}"
short=(--seed 0 --env-steps 4000 --protocol representation --eval-episodes 2 --eval-workers 0
       --torch-threads 1 --progress lines --agent-config batch_size=32)
for agent in pisac-rep-actor pisac-rep-critic pisac-rep-both pisac-rep-critic-grads; do
    "$bench" train --agent "$agent" --task cartpole-swingup "${short[@]}" --root "$root"
done
# Transfer: the source on cartpole-balance (outside the table: its updates and evaluation interval
# are given as cartpole-swingup's), then pisac-rep-both on cartpole-swingup on its representation.
"$bench" train --agent pisac-rep-both --task cartpole-balance "${short[@]}" \
    --updates-per-agent-step 2 --eval-every-env-steps 1000 --root "$root/transfer-source"
"$bench" train --agent pisac-rep-both --task cartpole-swingup "${short[@]}" \
    --init-representation "$root/transfer-source/pisac-rep-both/cartpole-balance/seed_0" \
    --root "$root/transfer"
"$bench" report "$root" --out "$root/report"
