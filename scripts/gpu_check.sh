#!/usr/bin/env bash
# PI-SAC on one CUDA GPU for about 8 minutes: install, train on cartpole-swingup, report the speed.
#
#   scripts/gpu_check.sh [OUT_DIR]        (default OUT_DIR: $OUT, else ./gpu_check)
#   WHEELS=DIR scripts/gpu_check.sh ...   (offline: install the package's dependencies from DIR)
#
# The virtual environment (.venv-gpu) sees the system's packages, so a CUDA build of torch that is
# already installed is used as it is; torch is installed only when none imports.
# Writes OUT_DIR/run/ (the run record: config, evaluations, summary with training agent steps/s),
# OUT_DIR/gpu_check.json (device, env steps reached, agent steps/s, last evaluation) and
# OUT_DIR/train.log. The evaluation schedule is sparser than the protocol's (every 10k env steps,
# 5 episodes) so that the 8 minutes go to training; the run is therefore marked off-protocol.
# --max-wall-s stops it at the last episode end before 480 s, checkpointed: running the script
# again continues the same run.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-${OUT:-gpu_check}}"
mkdir -p "$out"
export MUJOCO_GL="${MUJOCO_GL:-egl}"

nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
if [ ! -x .venv-gpu/bin/python ]; then
    python3 -m venv --system-site-packages .venv-gpu
    offline=()
    [ -n "${WHEELS:-}" ] && offline=(--no-index --find-links "$WHEELS" --no-build-isolation)
    if ! .venv-gpu/bin/python -c "import torch" 2>/dev/null; then
        .venv-gpu/bin/pip install -q "${offline[@]}" torch    # the CUDA build PyPI serves here
    fi
    .venv-gpu/bin/pip install -q "${offline[@]}" -e .
fi
.venv-gpu/bin/python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device visible to torch'; print('torch', torch.__version__, torch.cuda.get_device_name(0))" | tee -a "$out/gpu.txt"

.venv-gpu/bin/pisac-bench train --agent pisac --task cartpole-swingup --seed 0 --env-steps 100k \
    --device cuda --agent-config bf16=true \
    --eval-every-env-steps 10000 --eval-episodes 5 --max-wall-s 480 \
    --run-dir "$out/run" --progress off 2>&1 | tee "$out/train.log"

.venv-gpu/bin/python - "$out" <<'PY'
import json, sys
from pathlib import Path

out = Path(sys.argv[1])
summary = json.loads((out / "run" / "summary.json").read_text())
config = json.loads((out / "run" / "config.json").read_text())
evals = json.loads((out / "run" / "evals.json").read_text())
result = {
    "device": config["device"],
    "dtype": config["dtype"],
    "versions": config["versions"],
    "status": summary["status"],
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
