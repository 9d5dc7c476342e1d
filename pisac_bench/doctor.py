"""Where the work runs, and ``pisac-bench doctor``: what a GPU run needs, checked up front.

:func:`compute_info` and :func:`gl_info` describe the machine for run records (``config.json``:
the device's name, torch's CUDA and cuDNN versions, the CPU, the OpenGL renderer MuJoCo renders with).
:func:`doctor_checks` turns them into checks with the fix for each that fails: torch and its CUDA
build against the NVIDIA driver, free GPU memory, the renderer (a GPU machine that renders through
Mesa's llvmpipe renders on the CPU), bf16 hardware for ``bf16=true`` (without it bf16 is emulated
and slow), and a C compiler for ``compile_encoder=true``. It runs on CPU machines too and says what
it found.
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
from dataclasses import asdict, dataclass
from importlib import metadata
from typing import Any

__all__ = [
    "Check",
    "checks_as_dicts",
    "compute_info",
    "cpu_label",
    "cpu_name",
    "doctor_checks",
    "format_checks",
    "gl_info",
    "package_versions",
]

#: OpenGL renderers that are Mesa's CPU rasterizers, not a GPU.
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "lavapipe")


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_label(compute: dict[str, Any]) -> str | None:
    """``"<model name> (<torch's kernels>)"`` of a :func:`compute_info` dict; None if it has no CPU.

    >>> cpu_label({"cpu": "AMD EPYC", "cpu_capability": "AVX2"})
    'AMD EPYC (AVX2)'
    >>> cpu_label({"device": "cpu"}) is None  # a record made before the CPU was recorded
    True
    """
    if not compute.get("cpu"):
        return None
    return f"{compute['cpu']} ({compute.get('cpu_capability')})"


def package_versions() -> dict[str, str]:
    """Versions of the packages that produce the numbers."""
    out = {"python": platform.python_version()}
    for name in ("pisac-bench", "torch", "numpy", "gymnasium", "dm-control", "mujoco"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def compute_info(device: str) -> dict[str, Any]:
    """The device's name, torch's CUDA and cuDNN versions (None where there are none), and the CPU.

    ``cpu`` and ``cpu_capability`` (torch's vector kernels: AVX2, AVX512...) are recorded because a
    seeded run's float rounding, and so its returns, depend on them.
    """
    import torch

    info: dict[str, Any] = {
        "device": device,
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "cudnn": torch.backends.cudnn.version() if torch.backends.cudnn.is_available() else None,
        "name": None,
        "cpu": cpu_name(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }
    if device.startswith("cuda") and torch.cuda.is_available():
        info["name"] = torch.cuda.get_device_name(torch.device(device))
    return info


def gl_info(env: Any) -> dict[str, Any]:
    """``MUJOCO_GL`` and the OpenGL renderer, vendor and version of a pixel env's render context.

    ``env`` is a :class:`~pisac_bench.wrappers.ProtocolEnv` (its ``gl_strings``); an env without
    them (a test's fake) gives the backend alone.
    """
    info: dict[str, Any] = {"mujoco_gl": os.environ.get("MUJOCO_GL"), "renderer": None}
    query = getattr(env, "gl_strings", None)
    if query is None:
        return info
    try:
        info.update(query())
    except Exception as error:  # no context, no PyOpenGL: say so, never fail a run for it
        info["error"] = f"{type(error).__name__}: {error}"
    info["software"] = bool(info["renderer"]) and any(s in info["renderer"] for s in SOFTWARE_RENDERERS)
    return info


@dataclass
class Check:
    """One line of ``doctor``: ``status`` is ok, warn, fail or skip."""

    name: str
    status: str
    found: str
    fix: str = ""


def _nvidia_driver() -> str | None:
    if shutil.which("nvidia-smi") is None:
        return None
    try:
        out = subprocess.run(
            ["nvidia-smi", "--query-gpu=driver_version", "--format=csv,noheader"],
            capture_output=True, text=True, timeout=20, check=True,
        ).stdout  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return out.strip().splitlines()[0] if out.strip() else None


def _torch_checks() -> list[Check]:
    import torch

    driver, build = _nvidia_driver(), torch.version.cuda
    checks = [Check("torch", "ok", f"{torch.__version__} ({'CUDA ' + build if build else 'CPU'} build)")]
    if driver is None:
        checks.append(Check("gpu", "skip", "no NVIDIA driver (nvidia-smi not found): runs use the CPU"))
        return checks
    if not build:
        checks.append(
            Check("gpu", "fail", f"NVIDIA driver {driver}, but torch is a CPU build",
                  "install torch's CUDA build for this driver (https://pytorch.org/get-started/locally/), "
                  "e.g. pip install torch --index-url https://download.pytorch.org/whl/cu126")
        )  # fmt: skip
        return checks
    if not torch.cuda.is_available():
        checks.append(
            Check("gpu", "fail", f"NVIDIA driver {driver}; torch's CUDA {build} build sees no device",
                  f"CUDA {build} needs a newer driver than {driver}: install a torch built for an older "
                  "CUDA (e.g. --index-url https://download.pytorch.org/whl/cu121 or cu118), or update the driver")
        )  # fmt: skip
        return checks
    free, total = torch.cuda.mem_get_info()
    name = torch.cuda.get_device_name(0)
    checks.append(Check("gpu", "ok", f"{name}, driver {driver}, torch CUDA {build}"))
    status = "ok" if free > 4 * 2**30 else "warn"
    checks.append(
        Check("gpu memory", status, f"{free / 2**30:.1f} of {total / 2**30:.1f} GiB free",
              "" if status == "ok" else "another process holds the GPU: a PI-SAC run at batch 256 needs a few GiB")
    )  # fmt: skip
    return checks


def _renderer_check(gpu: bool) -> Check:
    from pisac_bench.wrappers import make_env

    try:
        env = make_env("cartpole-swingup", seed=0)
        env.reset()
        info = gl_info(env)
        env.close()
    except Exception as error:
        return Check("rendering", "fail", f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {type(error).__name__}: {error}",
                     "install Mesa's EGL (apt-get install libegl1 libegl-mesa0) or NVIDIA's, or set MUJOCO_GL=osmesa")  # fmt: skip
    found = f"MUJOCO_GL={info['mujoco_gl']}: {info.get('renderer')} ({info.get('vendor')})"
    if gpu and info.get("software"):
        return Check("rendering", "warn", found + ": on the CPU",
                     "the GPU is not rendering: install NVIDIA's EGL (libnvidia-gl) and set MUJOCO_GL=egl; "
                     "with several GPUs, MUJOCO_EGL_DEVICE_ID picks one")  # fmt: skip
    return Check("rendering", "ok", found)


def _compiler_check() -> Check:
    compiler = (
        os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++") or shutil.which("clang++")
    )
    if compiler:
        return Check("c compiler", "ok", f"{compiler} (compile_encoder=true can build its kernels)")
    return Check("c compiler", "warn", "none found: compile_encoder=true will fail (inductor and Triton build with it)",
                 "install one (apt-get install g++), or leave compile_encoder off")  # fmt: skip


def _bf16_check(gpu: bool) -> Check:
    import torch

    from pisac_bench.agents.device import bf16_emulation

    device = torch.device("cuda" if gpu else "cpu")
    reason = bf16_emulation(device)
    if reason is None:
        where = torch.cuda.get_device_name(device) if gpu else cpu_label(compute_info("cpu"))
        return Check("bf16", "ok", f"{where} has bf16 hardware (bf16=true is the fast setting)")
    return Check("bf16", "warn", reason.split(", so ")[0], "run pixel agents without bf16=true: "
                 "fp32 with compile_encoder=true is the fast setting here (benchmarks/README.md)")  # fmt: skip


def doctor_checks(render: bool = True) -> list[Check]:
    """The checks of ``pisac-bench doctor`` (``render`` False skips building a pixel env)."""
    checks = _torch_checks()
    gpu = any(c.name == "gpu" and c.status == "ok" for c in checks)
    if render:
        checks.append(_renderer_check(gpu))
    checks.append(_bf16_check(gpu))
    checks.append(_compiler_check())
    return checks


def format_checks(checks: list[Check]) -> str:
    """One line per check, with its fix."""
    lines = []
    for check in checks:
        lines.append(f"[{check.status:4s}] {check.name}: {check.found}")
        if check.fix:
            lines.append(f"       fix: {check.fix}")
    return "\n".join(lines)


def checks_as_dicts(checks: list[Check]) -> list[dict[str, str]]:
    """The checks as plain dicts (``doctor --json``)."""
    return [asdict(c) for c in checks]
