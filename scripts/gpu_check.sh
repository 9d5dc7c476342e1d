#!/usr/bin/env bash
# PI-SAC on one CUDA GPU for about 7 minutes (under 10 with the install): install what the driver
# can run, check the machine, train on cartpole-swingup with the fastest encoder setting, and write
# one JSON report.
#
#   scripts/gpu_check.sh [OUT_DIR]        (default OUT_DIR: $OUT, else ./gpu_check)
#   WHEELS=DIR scripts/gpu_check.sh ...   (offline: the machine's torch, the wheels of DIR, made by
#                                          scripts/gpu_wheels.sh, and the package from this folder)
#   GL_DEBS=DIR ...                       (EGL loader packages to unpack when libEGL is missing)
#   CHECK_ONLY=1 scripts/gpu_check.sh     (the install and `pisac-bench doctor` only, no training)
#
# 1. The NVIDIA driver's version (nvidia-smi). None: stop, writing why.
# 2. Online: .venv-gpu, which sees the system's packages (a CUDA torch already installed is used as
#    it is). An install that did not finish (no .venv-gpu/.installed) is removed and done again.
#    torch is installed only when none imports, from the index that matches the driver: PyPI's
#    default build (CUDA 13) needs driver 580 or newer; 525-579 get CUDA 12.6's, older ones CUDA
#    11.8's. Offline (WHEELS): python3's own torch (the script stops with the command to run when it
#    has none), the wheels installed with --no-deps into .gpu-site (again when .gpu-site/.installed
#    is missing), and pisac_bench from this folder on PYTHONPATH.
# 3. `pisac-bench doctor --json`: torch against the driver, free GPU memory, the OpenGL renderer
#    (llvmpipe means rendering on the CPU), a C compiler for compile_encoder. A failing check stops
#    the script with its fix; without a compiler the run goes on without compile_encoder.
# 4. The device audit on the GPU: `check-agent pisac --device cuda` (eager bf16 + channels_last,
#    batch 64) drives a few updates under pisac_bench.agents.device_audit with CUDA's sync debug
#    mode on, and lists each host synchronisation and tensor made on the default device (none
#    expected; the CPU tests check the same calls). Its output is check_agent.txt.
# 5. The run: --max-wall-s 420 stops it at the last episode end before 7 minutes, checkpointed
#    (running the script again continues it). Evaluations every 10k env steps of 5 episodes so that
#    the minutes go to training: the run is off-protocol.
# 6. OUT_DIR/gpu_check.json: driver, doctor's checks, the device audit's lines, device, CUDA and
#    renderer from the record, env steps reached, training agent steps/s, evaluation time, the
#    evaluations; OUT_DIR/run/ is the run record, OUT_DIR/train.log its output.
#
# Follow-ups once this check passes (GPU jobs; each a `pisac-bench sweep`, 5 or more seeds):
# - the main protocol's pixel benchmark: pisac and sac on the nine tasks to 100k and 500k env steps;
# - Representation PI-SAC (docs/agents.md): pisac-rep-actor, -critic, -both, -critic-grads with
#   --protocol representation on the Dreamer tasks (walker-walk, walker-stand, hopper-stand,
#   cheetah-run, ...) to 500k env steps;
# - task transfer across beta: pisac-rep-both sources with --agent-config beta=B on cartpole-balance,
#   walker-stand and walker-walk, then targets with --init-representation SOURCE on cartpole-swingup,
#   walker-walk and walker-stand (the paper's section 5).
set -uo pipefail
cd "$(dirname "$0")/.."
out="${1:-${OUT:-gpu_check}}"
mkdir -p "$out"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
report() {  # report STATUS MESSAGE: the JSON a reader gets when the script stops early
    printf '{"status": "%s", "message": "%s", "driver": "%s"}\n' "$1" "$2" "${driver:-}" | tee "$out/gpu_check.json"
}

driver="$(nvidia-smi --query-gpu=driver_version --format=csv,noheader 2>/dev/null | head -n1)"
if [ -z "$driver" ]; then
    report stopped "no NVIDIA driver: nvidia-smi is missing or sees no GPU"
    exit 1
fi
nvidia-smi --query-gpu=name,memory.total,memory.free,driver_version --format=csv,noheader | tee "$out/gpu.txt"
major="${driver%%.*}"
if [ "$major" -ge 580 ]; then index=""                                   # PyPI: CUDA 13
elif [ "$major" -ge 525 ]; then index="https://download.pytorch.org/whl/cu126"
else index="https://download.pytorch.org/whl/cu118"; fi

if [ -n "${GL_DEBS:-}" ] && ! ldconfig -p | grep -q 'libEGL\.so\.1'; then
    # No EGL loader: unpack Debian's (scripts/gpu_wheels.sh fetched them) so MuJoCo finds the
    # NVIDIA driver's EGL.
    for deb in "$GL_DEBS"/*.deb; do dpkg -x "$deb" /; done
    ldconfig
fi
if [ -n "${WHEELS:-}" ]; then
    # Offline: the machine's own python3 keeps its CUDA torch (it may live in a venv, which a new
    # venv would not see); the wheels go to a target folder beside it, the package runs from here.
    site=.gpu-site
    py=python3
    if [ ! -f "$site/.installed" ]; then
        rm -rf "$site"
        "$py" -c "import torch" 2>/dev/null || {
            report stopped "no torch here and no network: install it first (pip install torch${index:+ --index-url $index})"
            exit 1
        }
        "$py" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$site" \
            "$WHEELS"/*.whl || { report stopped "installing the wheels of $WHEELS failed"; exit 1; }
        touch "$site/.installed"
    fi
    export PYTHONPATH="$PWD:$PWD/$site${PYTHONPATH:+:$PYTHONPATH}"
else
    py=.venv-gpu/bin/python
    if [ ! -f .venv-gpu/.installed ]; then
        rm -rf .venv-gpu
        python3 -m venv --system-site-packages .venv-gpu || { report stopped "python3 -m venv failed"; exit 1; }
        if ! "$py" -c "import torch" 2>/dev/null; then
            .venv-gpu/bin/pip install -q torch ${index:+--index-url "$index"} \
                || { report stopped "pip install torch${index:+ --index-url $index} failed"; exit 1; }
        fi
        .venv-gpu/bin/pip install -q -e . || { report stopped "pip install -e . failed"; exit 1; }
        touch .venv-gpu/.installed
    fi
fi
bench() { "$py" -c 'import sys; from pisac_bench.cli import main; sys.exit(main())' "$@"; }

bench doctor --json > "$out/doctor.json"
doctor_status=$?
bench doctor | tee "$out/doctor.txt"
if [ "$doctor_status" -ne 0 ]; then
    report stopped "pisac-bench doctor found a failing check: see doctor.txt for its fix"
    exit 1
fi
[ -n "${CHECK_ONLY:-}" ] && { report checked "install and doctor only (CHECK_ONLY)"; exit 0; }

options=(bf16=true channels_last=true compile_encoder=true)
"$py" -c 'import json, sys
checks = {c["name"]: c["status"] for c in json.load(open(sys.argv[1]))}
sys.exit(checks.get("c compiler") != "ok")' "$out/doctor.json" || options=(bf16=true channels_last=true)
bench check-agent pisac --task cartpole-swingup --device cuda \
    --agent-config bf16=true channels_last=true batch_size=64 > "$out/check_agent.txt" 2>&1 || {
    report stopped "check-agent pisac --device cuda failed: see check_agent.txt"
    exit 1
}
cat "$out/check_agent.txt"
bench train --agent pisac --task cartpole-swingup --seed 0 --env-steps 100k \
    --device cuda --agent-config "${options[@]}" \
    --eval-every-env-steps 10000 --eval-episodes 5 --max-wall-s 420 \
    --run-dir "$out/run" --progress lines 2>&1 | tee "$out/train.log"

"$py" - "$out" "$driver" <<'PY'
import json, sys
from pathlib import Path

out, driver = Path(sys.argv[1]), sys.argv[2]
run = out / "run"
summary = json.loads((run / "summary.json").read_text())
config = json.loads((run / "config.json").read_text())
evals = json.loads((run / "evals.json").read_text())
result = {
    "status": summary["status"],
    "reason": summary.get("reason"),
    "driver": driver,
    "doctor": json.loads((out / "doctor.json").read_text()),
    "device_audit": [
        line.strip()
        for line in (out / "check_agent.txt").read_text().splitlines()
        if line.startswith(("device:", "on a GPU", "  /"))
    ],
    "device": config["device"],
    "compute": config.get("compute"),
    "render": config.get("render"),
    "dtype": config["dtype"],
    "agent_config": config["config"]["agent_config"],
    "versions": config["versions"],
    "env_steps": summary["env_steps"],
    "agent_steps": summary["agent_steps"],
    "updates": summary["updates"],
    "train_agent_steps_per_s": summary["train_agent_steps_per_s_this_session"],
    "eval_wall_s": summary["eval_wall_s_this_session"],
    "wall_s": summary["wall_s_this_session"],
    "evals": [(e["env_steps"], e["mean_return"]) for e in evals],
}
(out / "gpu_check.json").write_text(json.dumps(result, indent=1) + "\n")
print(json.dumps(result, indent=1))
PY
