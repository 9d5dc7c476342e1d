#!/usr/bin/env bash
# The full-protocol pixel runs on a 2-core CPU: one agent, seed 0, one task (cartpole-swingup by
# default), 100k env steps (the task's random collection, PI-SAC's CEB pre-training steps, its
# gradient steps per agent step and evaluation schedule, 10 episodes an evaluation), with the
# fastest encoder setting of benchmarks/README.md for the CPU and 2 torch threads (or THREADS),
# into results/pixels-cpu (or $PIXEL_RUNS_ROOT).
#
#   scripts/cpu_pixel_runs.sh AGENT [MAX_WALL_S] [TASK] [THREADS]    (defaults: 3600 s,
#                                                                     cartpole-swingup, 2)
#
#   AGENT       agent   setting                                            for
#   pisac, sac  as is   bf16 autocast, channels_last, compiled FRN layers   CPUs with bf16 kernels
#                                                                           (AVX-512 or AMX)
#   sac-fp32    sac     fp32, channels_last, compiled FRN layers           CPUs without them (AVX2)
#   pisac-fp32  pisac   fp32 eager, to 10k env steps, in results/pixels-cpu-fp32 (the precision check)
#
# THREADS: torch threads of the run. A run repeats bit for bit only with the threads it started
# with, so continue it with the same THREADS (its config.json records them). On 2 cores two
# 1-thread runs at once train more agent steps per second in total than one 2-thread run
# (benchmarks/README.md, "Two runs or one").
#
# pisac-fp32 is the precision check: the pisac run's seed and schedule in fp32; then
#   pisac-bench track results/pixels-cpu-fp32/pisac/cartpole-swingup/seed_0 \
#       results/pixels-cpu/pisac/cartpole-swingup/seed_0 --env-steps 10k
# says how closely the bf16 run's losses and CEB terms track it.
#
# Each invocation trains until the last episode end before MAX_WALL_S seconds, checkpoints and
# stops; running it again (same command, same THREADS) continues from the checkpoint,
# bit for bit on CPU. A finished run is reported as such and left alone. sac and sac-fp32 share
# one run directory: where it holds the other setting's record and no checkpoint to continue it
# (a fresh machine), that record is set aside in superseded-*/ and the run starts over; with a
# checkpoint, the other setting is refused (continue it with its own AGENT).
set -euo pipefail
cd "$(dirname "$0")/.."
agent="${1:?usage: scripts/cpu_pixel_runs.sh pisac|sac|sac-fp32|pisac-fp32 [MAX_WALL_S] [TASK] [THREADS]}"
limit="${2:-3600}"
task="${3:-cartpole-swingup}"
threads="${4:-2}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
python="${PYTHON:-.venv/bin/python}"
root="${PIXEL_RUNS_ROOT:-results/pixels-cpu}"
common=(--task "$task" --seed 0 --torch-threads "$threads" --max-wall-s "$limit" --progress lines)
case "$agent" in
    pisac-fp32)
        exec "${PISAC_BENCH:-.venv/bin/pisac-bench}" train --agent pisac "${common[@]}" \
            --env-steps 10k --root results/pixels-cpu-fp32 ;;
    pisac | sac) name="$agent" options=(bf16=true channels_last=true compile_encoder=true) ;;
    sac-fp32) name=sac options=(channels_last=true compile_encoder=true) ;;
    *) echo "scripts/cpu_pixel_runs.sh: unknown AGENT '$agent' (pisac, sac, sac-fp32 or pisac-fp32)" >&2
       exit 2 ;;
esac
# bf16 on a CPU without bf16 kernels (AVX2 only) is emulated, about 13x slower than fp32
# (benchmarks/README.md): refuse unless ALLOW_EMULATED_BF16=1.
if [[ " ${options[*]} " == *" bf16=true "* ]] && [ "${ALLOW_EMULATED_BF16:-0}" != 1 ]; then
    reason=$("$python" -c 'import torch
from pisac_bench.agents.device import bf16_emulation
print(bf16_emulation(torch.device("cpu")) or "")')
    if [ -n "$reason" ]; then
        echo "scripts/cpu_pixel_runs.sh: the $agent run is bf16 (as its records in results/pixels-cpu are)," >&2
        echo "but $reason." >&2
        hint="Run it on a CPU with AVX-512 or AMX"
        [ "$agent" = sac ] && hint="$hint, or run 'scripts/cpu_pixel_runs.sh sac-fp32' here"
        echo "$hint, or set ALLOW_EMULATED_BF16=1 to run it here anyway." >&2
        exit 3
    fi
fi
"$python" - "$root/$name/$task/seed_0" "$agent" "${options[@]}" <<'PY'
import sys
from pisac_bench.harness.run.checkpoint import has_checkpoint
from pisac_bench.harness.records.run_record import RunRecord

run_dir, agent, options = sys.argv[1], sys.argv[2], sys.argv[3:]
wanted = {k: v == "true" for k, v in (o.split("=") for o in options)}
record = RunRecord(run_dir)
if record.exists():
    saved = record.config().get("identity", {}).get("agent_config", {})
    if saved != wanted:
        if has_checkpoint(record.checkpoint_dir):
            sys.exit(
                f"scripts/cpu_pixel_runs.sh: {run_dir} holds a run with {saved}, checkpointed; "
                f"continue it with its own AGENT (sac for bf16, sac-fp32 for fp32), not {agent}"
            )
        print(f"{run_dir}: its record ({saved}) has no checkpoint here; set aside in "
              f"{record.set_aside()}, and the {agent} run ({wanted}) starts over", flush=True)
PY
exec "${PISAC_BENCH:-.venv/bin/pisac-bench}" train --agent "$name" "${common[@]}" --env-steps 100k \
    --agent-config "${options[@]}" --root "$root"
