"""Running a seeded run in portable numerics in a fresh process, natively or on an emulated CPU.

Portable mode's settings must be in force before torch loads, so these runs never share the test
process: :func:`train_portable` starts ``python`` with the settings of
:func:`pisac_bench.numerics.settings_for` and trains one :class:`RunConfig` there. ``emulate``
runs that process under QEMU's user-mode emulator (``qemu-x86_64 -cpu MODEL``), which presents
another CPU's CPUID (vendor, model, vector units) to every library, so each picks the code path it
would pick on that CPU.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from pisac_bench.harness.run.config import RunConfig
from pisac_bench.numerics import settings_for

QEMU = shutil.which("qemu-x86_64")
#: Emulated CPUs of the two kinds this project's machines come in, at AVX2 (QEMU's emulator has no
#: AVX-512): an Intel Haswell (GenuineIntel: MKL's own dispatch) and an AMD Zen 3 (AuthenticAMD).
EMULATED_CPUS = ("Haswell", "EPYC-Milan")

_TRAIN = (
    "import json, sys\n"
    "from pisac_bench.harness.run.config import RunConfig\n"
    "from pisac_bench.harness.run.train import train\n"
    "train(RunConfig(**json.loads(sys.argv[1])), sys.argv[2], progress=False)\n"
)


def portable_environ() -> dict[str, str]:
    """This process's environment with portable mode's settings and headless rendering."""
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), **settings_for("portable")}


def python_command(emulate: str | None = None) -> list[str]:
    """This Python, under ``qemu-x86_64 -cpu EMULATE`` when ``emulate`` names a CPU model."""
    prefix = [QEMU or "qemu-x86_64", "-cpu", emulate] if emulate else []
    return [*prefix, sys.executable]


def train_portable(
    config: RunConfig, run_dir: Path, *, emulate: str | None = None, timeout_s: float = 3600
) -> None:
    """Train ``config`` (its ``numerics`` made ``portable``) into ``run_dir`` in a fresh process."""
    config = dataclasses.replace(config, numerics="portable")
    done = subprocess.run(
        [*python_command(emulate), "-c", _TRAIN, json.dumps(dataclasses.asdict(config)), str(run_dir)],
        env=portable_environ(),
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    if done.returncode != 0:
        where = f" on an emulated {emulate}" if emulate else ""
        raise AssertionError(
            f"the portable run{where} failed ({done.returncode}):\n{done.stderr[-4000:]}"
        )
