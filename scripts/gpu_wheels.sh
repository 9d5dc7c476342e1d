#!/usr/bin/env bash
# What an offline GPU machine needs beside its own CUDA torch to run scripts/gpu_check.sh, made on
# a machine with the package registries:
#
#   scripts/gpu_wheels.sh [WHEEL_DIR] [GL_DIR]      (defaults: .whl and .gl, both git-ignored)
#   then, there: GL_DEBS=.gl WHEELS=.whl scripts/gpu_check.sh
#
# - WHEEL_DIR: for CPython 3.12 on x86-64 Linux, at the versions of requirements/cpu-lock.txt, the
#   packages `pisac-bench train` and `doctor` import that a machine with torch, numpy, scipy, tqdm,
#   absl-py, lxml, protobuf, pyparsing, cloudpickle and typing-extensions lacks: mujoco,
#   mujoco-core, PyOpenGL, glfw, dm-control, dm-env, dm-tree, gymnasium, Farama-Notifications.
#   dm-control's wheel (56 MB) is repacked without what the suite's domains never load: the
#   locomotion walkers and soccer assets, the dog domain's assets and the test assets. The dog
#   domain and dm_control.locomotion then cannot be built there; no benchmark task uses them.
# - GL_DIR: Debian's EGL/OpenGL loader packages (libegl1, libglvnd0, libopengl0, libgl1, libglx0,
#   libgles2), which gpu_check.sh unpacks when the machine has no libEGL, so that MuJoCo renders on
#   the GPU through the NVIDIA driver's EGL.
set -euo pipefail
cd "$(dirname "$0")/.."
wheels="${1:-.whl}"
gl="${2:-.gl}"
python="${PYTHON:-python3}"
lock=requirements/cpu-lock.txt
mkdir -p "$wheels"
pins=()
for name in mujoco mujoco-core PyOpenGL glfw dm-control dm-env dm-tree gymnasium Farama-Notifications; do
    pin="$(grep -iE "^${name//-/[-_]}==" "$lock")" || { echo "$name is not in $lock" >&2; exit 1; }
    pins+=("$pin")
done
"$python" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64 \
    --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d "$wheels" "${pins[@]}"

"$python" - "$wheels" <<'PY'
"""Repack dm-control's wheel without the asset folders the suite never loads (RECORD rewritten)."""
import sys
import zipfile
from pathlib import Path

DROP = (
    "dm_control/locomotion/walkers/assets/",
    "dm_control/locomotion/soccer/assets/",
    "dm_control/suite/dog_assets/",
    "dm_control/mujoco/testing/assets/",
    "dm_control/mjcf/test_assets/",
)
(wheel,) = Path(sys.argv[1]).glob("dm_control-*.whl")
slim = wheel.with_suffix(".slim")
with zipfile.ZipFile(wheel) as source, zipfile.ZipFile(slim, "w", zipfile.ZIP_DEFLATED) as target:
    for item in source.infolist():
        if item.filename.startswith(DROP):
            continue
        data = source.read(item)
        if item.filename.endswith(".dist-info/RECORD"):
            lines = data.decode().splitlines()
            data = ("\n".join(l for l in lines if not l.startswith(DROP)) + "\n").encode()
        target.writestr(item, data)
before, after = wheel.stat().st_size, slim.stat().st_size
slim.replace(wheel)
print(f"{wheel.name}: {before / 2**20:.1f} MiB -> {after / 2**20:.1f} MiB")
PY

mkdir -p "$gl" /tmp/amd64/partial
apt=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64)
if apt-get "${apt[@]}" update -qq; then
    (cd "$gl" && apt-get "${apt[@]}" download libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2)
else
    echo "apt-get update failed: $gl stays empty (the machine's own EGL loader must do)" >&2
fi
du -sh "$wheels" "$gl"
