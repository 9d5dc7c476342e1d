"""Whether ``bf16=true`` meets bf16 hardware, and what an agent, ``doctor`` and the user are told.

On a CPU without bf16 kernels (AVX2 only, e.g. AMD Zen 3) torch runs bf16 autocast emulated, many
times slower than float32 (benchmarks/README.md); the oracle for the CPU answer is the CPU's own
feature flags in ``/proc/cpuinfo``, read independently of torch.
"""

import platform
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces

from pisac_bench import doctor
from pisac_bench.agents import PixelSAC
from pisac_bench.agents import device as device_module
from pisac_bench.agents.device import bf16_emulation

PIXELS = spaces.Box(0, 255, (9, 84, 84), np.uint8)
ACTIONS = spaces.Box(-1, 1, (1,), np.float32)


def _cpu_flags() -> set[str]:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


@pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64") or not Path("/proc/cpuinfo").exists(),
    reason="the oracle reads x86 feature flags from /proc/cpuinfo",
)
def test_the_cpu_answer_follows_the_cpus_feature_flags():
    flags = _cpu_flags()
    has_bf16_kernels = {"avx512bw", "avx512vl", "avx512dq"} <= flags or "avx_ne_convert" in flags
    reason = bf16_emulation(torch.device("cpu"))
    assert (reason is None) == has_bf16_kernels, (sorted(f for f in flags if "avx" in f), reason)
    if reason is not None:
        assert "drop bf16=true" in reason and "compile_encoder=true" in reason


def test_a_gpu_before_ampere_is_named_with_its_compute_capability(monkeypatch):
    monkeypatch.setattr(torch.version, "hip", None)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda device=None: "Tesla V100-SXM2-16GB")
    monkeypatch.setattr(torch.cuda, "get_device_capability", lambda device=None: (7, 0))
    reason = bf16_emulation(torch.device("cuda:0"))
    assert reason is not None
    assert "Tesla V100-SXM2-16GB (compute capability 7.0)" in reason and "drop bf16=true" in reason
    monkeypatch.setattr(torch.cuda, "get_device_capability", lambda device=None: (8, 0))
    assert bf16_emulation(torch.device("cuda:0")) is None


def test_a_bf16_pixel_agent_warns_where_bf16_is_emulated(monkeypatch):
    monkeypatch.setattr("pisac_bench.agents.sac.bf16_emulation", lambda device: "no bf16 here")
    with pytest.warns(RuntimeWarning, match="bf16=true on cpu: no bf16 here"):
        PixelSAC(PIXELS, ACTIONS, seed=0, bf16=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PixelSAC(PIXELS, ACTIONS, seed=0)  # float32 asks nothing of the hardware
        monkeypatch.setattr("pisac_bench.agents.sac.bf16_emulation", lambda device: None)
        PixelSAC(PIXELS, ACTIONS, seed=0, bf16=True)


def test_doctor_warns_without_bf16_hardware_and_still_passes(monkeypatch, capsys):
    from pisac_bench.cli import main

    monkeypatch.setattr(device_module, "bf16_emulation", lambda device: "no kernels, so slow")
    check = {c.name: c for c in doctor.doctor_checks(render=False)}["bf16"]
    assert check.status == "warn" and check.found == "no kernels"
    assert "without bf16=true" in check.fix and "compile_encoder=true" in check.fix
    assert main(["doctor", "--no-render"]) == 0
    assert "[warn] bf16: no kernels" in capsys.readouterr().out
    monkeypatch.setattr(device_module, "bf16_emulation", lambda device: None)
    assert {c.name: c for c in doctor.doctor_checks(render=False)}["bf16"].status == "ok"
