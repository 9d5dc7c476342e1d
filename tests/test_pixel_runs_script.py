"""scripts/cpu_pixel_runs.sh: which setting each AGENT trains with, and a run directory's other setting.

The script's ``pisac-bench`` is replaced by a stub that writes its arguments to a file, so nothing
trains; the run directories are fakes under ``tmp_path`` (``PIXEL_RUNS_ROOT``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pisac_bench.agents.device import bf16_emulation

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "cpu_pixel_runs.sh"
BF16 = {"bf16": True, "channels_last": True, "compile_encoder": True}
FP32 = {"channels_last": True, "compile_encoder": True}


def _run(tmp_path: Path, *args: str, allow_emulated: bool = False) -> subprocess.CompletedProcess:
    stub = tmp_path / "pisac-bench"
    stub.write_text('#!/bin/sh\nprintf "%s\\n" "$@" > "$STUB_ARGS"\n')
    stub.chmod(0o755)
    env = {
        **os.environ,
        "PISAC_BENCH": str(stub),
        "PYTHON": sys.executable,
        "PIXEL_RUNS_ROOT": str(tmp_path / "root"),
        "STUB_ARGS": str(tmp_path / "args.txt"),
        "ALLOW_EMULATED_BF16": "1" if allow_emulated else "0",
    }
    return subprocess.run(
        ["bash", str(SCRIPT), *args], capture_output=True, text=True, env=env, timeout=120
    )


def _stub_args(tmp_path: Path) -> list[str]:
    return (tmp_path / "args.txt").read_text().splitlines()


def _fake_record(tmp_path: Path, agent_config: dict, checkpoint: bool) -> Path:
    run_dir = tmp_path / "root" / "sac" / "cartpole-swingup" / "seed_0"
    run_dir.mkdir(parents=True)
    identity = {"agent": "sac", "task": "cartpole-swingup", "seed": 0, "agent_config": agent_config}
    (run_dir / "config.json").write_text(json.dumps({"identity": identity}))
    (run_dir / "evals.json").write_text("[]")
    if checkpoint:
        (run_dir / "checkpoint").mkdir()
        (run_dir / "checkpoint" / "manifest.json").write_text("{}")
    return run_dir


def _agent_config(args: list[str]) -> list[str]:
    start = args.index("--agent-config") + 1
    end = next((i for i in range(start, len(args)) if args[i].startswith("--")), len(args))
    return args[start:end]


def test_sac_fp32_trains_sac_in_fp32_with_the_encoder_options(tmp_path):
    done = _run(tmp_path, "sac-fp32", "123")
    assert done.returncode == 0, done.stderr
    args = _stub_args(tmp_path)
    assert args[:3] == ["train", "--agent", "sac"]
    assert _agent_config(args) == ["channels_last=true", "compile_encoder=true"]
    assert args[args.index("--max-wall-s") + 1] == "123"
    assert args[args.index("--torch-threads") + 1] == "2"
    assert args[args.index("--root") + 1] == str(tmp_path / "root")
    assert args[args.index("--env-steps") + 1] == "100k"


def test_sac_is_bf16_and_refused_where_bf16_is_emulated(tmp_path):
    done = _run(tmp_path, "sac")
    if bf16_emulation(torch.device("cpu")) is not None:
        assert done.returncode == 3
        assert "sac-fp32" in done.stderr and not (tmp_path / "args.txt").exists()
        done = _run(tmp_path, "sac", allow_emulated=True)
    assert done.returncode == 0, done.stderr
    assert _agent_config(_stub_args(tmp_path)) == [
        "bf16=true",
        "channels_last=true",
        "compile_encoder=true",
    ]


def test_the_other_settings_record_without_a_checkpoint_is_set_aside(tmp_path):
    run_dir = _fake_record(tmp_path, BF16, checkpoint=False)
    done = _run(tmp_path, "sac-fp32")
    assert done.returncode == 0, done.stderr
    (aside,) = run_dir.glob("superseded-*")
    assert json.loads((aside / "config.json").read_text())["identity"]["agent_config"] == BF16
    assert (aside / "evals.json").exists() and not (run_dir / "config.json").exists()
    assert "starts over" in done.stdout


def test_the_other_settings_checkpointed_run_is_refused_and_kept(tmp_path):
    run_dir = _fake_record(tmp_path, FP32, checkpoint=True)
    done = _run(tmp_path, "sac", allow_emulated=True)
    assert done.returncode != 0
    assert "continue it with its own AGENT" in done.stderr and "sac-fp32" in done.stderr
    assert not list(run_dir.glob("superseded-*")) and (run_dir / "config.json").exists()
    assert not (tmp_path / "args.txt").exists()


def test_the_same_settings_record_is_left_to_the_harness(tmp_path):
    run_dir = _fake_record(tmp_path, FP32, checkpoint=False)
    done = _run(tmp_path, "sac-fp32")
    assert done.returncode == 0, done.stderr
    assert not list(run_dir.glob("superseded-*")) and (run_dir / "config.json").exists()


@pytest.mark.parametrize("agent", ["", "sac_fp32"])
def test_an_unknown_agent_is_refused(tmp_path, agent):
    done = _run(tmp_path, *([agent] if agent else []))
    assert done.returncode != 0 and not (tmp_path / "args.txt").exists()
    assert "pisac|sac|sac-fp32|pisac-fp32" in done.stderr or "unknown AGENT" in done.stderr
