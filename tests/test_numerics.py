"""Numerics modes (:mod:`pisac_bench.numerics`): what portable mode pins, what it refuses, what a
record says of it, and a real portable run through the command (which restarts itself with the
settings) verified bit for bit from its record.

That a portable record repeats on *other* CPUs is checked against emulated Intel and AMD CPUs in
tests/repro/test_cross_cpu.py (marker ``slow``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from pisac_bench.cli import main
from pisac_bench.harness.run.train import train
from pisac_bench.numerics import (
    PORTABLE_SETTINGS,
    NumericsError,
    check_in_force,
    missing_settings,
    numerics_differences,
    portable_conflicts,
    run_kernels,
    settings_for,
    shell_assignments,
)
from tests.fakes import small_run_config

IN_FORCE_HERE = not missing_settings("portable")


def test_portable_settings_pin_each_library():
    settings = settings_for("portable")
    assert settings["MKL_CBWR"] == "COMPATIBLE"  # MKL's one branch documented for non-Intel CPUs too
    assert settings["MKL_ENABLE_INSTRUCTIONS"] == "AVX2"  # MKL's vector math: no AVX-512 code
    assert settings["ATEN_CPU_CAPABILITY"] == "avx2"
    assert settings["GALLIUM_OVERRIDE_CPU_CAPS"] == "sse4.1"
    assert "X86_V4" in settings["NPY_DISABLE_CPU_FEATURES"].split()
    assert settings_for("fast") == {}
    with pytest.raises(NumericsError, match="fast, portable"):
        settings_for("exact")


def test_shell_assignments_can_be_sourced():
    script = shell_assignments("portable") + '\nprintf "%s|" "$MKL_CBWR" "$NPY_DISABLE_CPU_FEATURES"'
    out = subprocess.run(["bash", "-c", script], capture_output=True, text=True, check=True).stdout
    assert out == f"COMPATIBLE|{PORTABLE_SETTINGS['NPY_DISABLE_CPU_FEATURES']}|"


def test_the_numerics_command_prints_the_exports_and_what_is_in_force(capsys):
    assert main(["numerics"]) == 0
    assert capsys.readouterr().out.strip() == shell_assignments("portable")
    assert main(["numerics", "--here", "--mode", "fast"]) == 0
    here = json.loads(capsys.readouterr().out)
    assert (
        here["mode"] == "fast"
        and here["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    )
    assert set(here["settings"]) >= set(PORTABLE_SETTINGS)


def test_conflicts_name_bf16_compiled_kernels_and_cuda():
    assert portable_conflicts({"channels_last": True, "batch_size": 8}, "cpu") == []
    problems = portable_conflicts({"bf16": True, "compile_encoder": True}, "cuda:0")
    assert len(problems) == 3
    assert "bf16" in problems[0] and "compile_encoder" in problems[1] and "cuda:0" in problems[2]


def test_differences_name_each_setting_and_flag():
    recorded = {"mode": "portable", "cpu_flags": ["avx2", "fma"], "settings": {"MKL_CBWR": "COMPATIBLE"}}
    here = {"mode": "portable", "cpu_flags": ["avx2", "fma", "amx_tile"], "settings": {"MKL_CBWR": None}}
    lines = numerics_differences(recorded, here)
    assert lines == [
        "cpu_flags: record ['avx2', 'fma'], ['avx2', 'fma', 'amx_tile'] here",
        "MKL_CBWR: record 'COMPATIBLE', None here",
    ]
    assert numerics_differences(recorded, recorded) == []


def test_run_kernels_turns_onednn_and_nnpack_off_for_the_run_only():
    before = (torch.backends.mkldnn.enabled, torch._C._get_nnpack_enabled())
    with run_kernels("portable"):
        assert torch.backends.mkldnn.enabled is False
        assert torch._C._get_nnpack_enabled() is False
    assert (torch.backends.mkldnn.enabled, torch._C._get_nnpack_enabled()) == before
    with run_kernels("fast"):
        assert (torch.backends.mkldnn.enabled, torch._C._get_nnpack_enabled()) == before


@pytest.mark.skipif(IN_FORCE_HERE, reason="this process already has the portable settings")
def test_a_portable_run_without_its_settings_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(NumericsError, match="MKL_CBWR") as caught:
        check_in_force("portable")
    assert "export ATEN_CPU_CAPABILITY=avx2" in str(caught.value)
    with pytest.raises(NumericsError, match="set before torch loads"):
        train(small_run_config(numerics="portable"), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_the_command_refuses_bf16_in_portable_mode_and_writes_nothing(tmp_path, capsys):
    run_dir = tmp_path / "run"
    args = ["train", "--agent", "pisac", "--task", "cartpole-swingup", "--numerics", "portable"]
    code = main([*args, "--agent-config", "bf16=true", "--run-dir", str(run_dir)])
    err = capsys.readouterr().err
    assert code == 2
    assert "numerics portable cannot hold for this run: bf16=true" in err
    assert "Traceback" not in err
    assert not run_dir.exists()


def test_an_unknown_mode_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--agent", "state-sac", "--task", "cartpole-swingup", "--numerics", "exact"])
    assert stopped.value.code == 2
    assert "invalid choice: 'exact'" in capsys.readouterr().err


def _command(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in PORTABLE_SETTINGS}
    env.setdefault("MUJOCO_GL", "egl")
    code = "import sys; from pisac_bench.cli import main; sys.exit(main())"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=600
    )


@pytest.mark.slow  # two short state-SAC runs in fresh processes (about a minute)
def test_a_portable_state_run_restarts_with_its_settings_and_verifies(tmp_path):
    """The real command: it restarts once with the settings (saying so), records them, and
    ``verify`` (which restarts too, from the record's mode) repeats the run bit for bit."""
    run_dir = tmp_path / "run"
    trained = _command(
        "train", "--agent", "state-sac", "--task", "cartpole-swingup", "--seed", "2",
        "--env-steps", "1000", "--initial-collect-agent-steps", "50", "--eval-every-env-steps",
        "500", "--eval-episodes", "1", "--eval-workers", "0", "--torch-threads", "1",
        "--agent-config", "batch_size=16", "--numerics", "portable", "--run-dir", str(run_dir),
        "--progress", "off",
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr
    assert trained.stderr.count("numerics portable: restarting with MKL_CBWR=COMPATIBLE") == 1
    config = json.loads((run_dir / "config.json").read_text())
    numerics = config["numerics"]
    assert config["identity"]["numerics"] == "portable"
    assert numerics["mode"] == "portable"
    assert numerics["torch_cpu_capability"] == "AVX2"
    assert numerics["mkldnn_enabled"] is False and numerics["nnpack_enabled"] is False
    assert numerics["numpy_simd"] and not {"X86_V4", "AVX512_ICL"} & set(numerics["numpy_simd"])
    assert {k: numerics["settings"][k] for k in PORTABLE_SETTINGS} == PORTABLE_SETTINGS
    verified = _command("verify", str(run_dir), "--env-steps", "1000")
    assert verified.returncode == 0, verified.stdout + verified.stderr
    assert "numerics: portable" in verified.stdout
    assert "identical: all 3 evaluations equal bit for bit" in verified.stdout
