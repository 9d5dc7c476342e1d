"""Portable numerics across CPUs (markers ``repro`` and ``slow``): the same seeded runs, made in
portable mode here and on emulated CPUs of both kinds this project's machines come in, are
identical bit for bit (every evaluation return and the final agent-state digest).

The oracle is QEMU's user-mode emulator (``qemu-x86_64 -cpu Haswell`` / ``-cpu EPYC-Milan``,
Debian's ``qemu-user``): it presents an Intel or an AMD CPU's CPUID to MKL, ATen, oneDNN, numpy
and llvmpipe, so each library dispatches as it would on that CPU. What it cannot show is a
vendor's own rounding of an approximate instruction (``rcpps``/``rsqrtps``, which QEMU computes
exactly); portable mode's MKL branch is the one without them. The control: without the pins,
llvmpipe renders the same frames differently on the two emulated CPUs, so the emulator does
expose the differences that the pins remove.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

from pisac_bench.harness.config import RunConfig
from pisac_bench.harness.records import RunRecord
from tests.repro.portable import EMULATED_CPUS, QEMU, portable_environ, train_portable

pytestmark = [
    pytest.mark.repro,
    pytest.mark.slow,
    pytest.mark.skipif(QEMU is None, reason="needs qemu-x86_64 (apt-get install qemu-user)"),
]

#: Short enough for an emulated CPU (a few minutes each): a state run with 400 gradient steps and
#: three evaluations, and a pixel run whose conv encoder takes gradient steps and renders two
#: evaluation episodes.
RUNS = {
    "state-sac": RunConfig(
        agent="state-sac", task="cartpole-swingup", seed=2, budget_env_steps=1000, device="cpu",
        agent_config={"batch_size": 16}, initial_collect_agent_steps=50, eval_every_env_steps=500,
        eval_episodes=1, eval_workers=0, torch_threads=1,
    ),
    "sac": RunConfig(
        agent="sac", task="cartpole-swingup", seed=3, budget_env_steps=200, device="cpu",
        agent_config={"batch_size": 4}, initial_collect_agent_steps=20, eval_every_env_steps=200,
        eval_episodes=1, eval_workers=0, torch_threads=1,
    ),
}  # fmt: skip


def _outcome(run_dir: Path) -> tuple[list[list[float]], str]:
    record = RunRecord(run_dir)
    return [e["returns"] for e in record.evals()], record.summary()["agent_state_sha256"]


@pytest.mark.parametrize("name", list(RUNS))
def test_a_portable_run_is_identical_on_emulated_intel_and_amd_cpus(name, tmp_path):
    train_portable(RUNS[name], tmp_path / "here")
    here = _outcome(tmp_path / "here")
    assert RunRecord(tmp_path / "here").summary()["updates"] > 0
    for cpu in EMULATED_CPUS:
        train_portable(RUNS[name], tmp_path / cpu, emulate=cpu)
        config = RunRecord(tmp_path / cpu).config()["numerics"]
        assert config["torch_cpu_capability"] == "AVX2"
        assert not {"avx512f", "amx_tile"} & set(config["cpu_flags"]), config["cpu_flags"]
        assert _outcome(tmp_path / cpu) == here, f"{name} on an emulated {cpu} differs from here"


_FRAMES = (
    "import hashlib, numpy as np\n"
    "from pisac_bench.wrappers.factory import make_env\n"
    "digest = hashlib.sha256()\n"
    "for task in ('cartpole-swingup', 'cheetah-run', 'ball_in_cup-catch'):\n"
    "    env = make_env(task, obs='pixels')\n"
    "    obs, _ = env.reset(seed=1)\n"
    "    rng = np.random.default_rng(0)\n"
    "    for _ in range(3):\n"
    "        digest.update(np.asarray(obs).tobytes())\n"
    "        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))\n"
    "    env.close()\n"
    "print(digest.hexdigest())\n"
)


def _frames_digest(cpu: str, pinned: bool) -> str:
    env = portable_environ()
    if not pinned:
        env = {
            k: v
            for k, v in env.items()
            if k not in ("GALLIUM_OVERRIDE_CPU_CAPS", "LP_NATIVE_VECTOR_WIDTH")
        }
    done = subprocess.run(
        [str(QEMU), "-cpu", cpu, sys.executable, "-c", _FRAMES],
        env=env, capture_output=True, text=True, timeout=1800, check=True,
    )  # fmt: skip
    return done.stdout.strip()


def test_the_renderer_differs_across_cpus_without_its_pin_and_not_with_it():
    unpinned = {cpu: _frames_digest(cpu, pinned=False) for cpu in EMULATED_CPUS}
    assert len(set(unpinned.values())) == len(EMULATED_CPUS), unpinned  # the control
    pinned = {cpu: _frames_digest(cpu, pinned=True) for cpu in EMULATED_CPUS}
    assert len(set(pinned.values())) == 1, pinned
    assert all(len(d) == len(hashlib.sha256().hexdigest()) for d in pinned.values())
