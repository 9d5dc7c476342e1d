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
from pathlib import Path

import pytest

from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.run.config import RunConfig
from tests.repro.portable import (
    EMULATED_CPUS,
    QEMU,
    portable_environ,
    python_command,
    train_portable,
)

pytestmark = [
    pytest.mark.repro,
    pytest.mark.slow,
    pytest.mark.skipif(QEMU is None, reason="needs qemu-x86_64 (apt-get install qemu-user)"),
]

#: Short enough for an emulated CPU (a few minutes): 400 gradient steps, three evaluations.
STATE_RUN = RunConfig(
    agent="state-sac", task="cartpole-swingup", seed=2, budget_env_steps=1000, device="cpu",
    agent_config={"batch_size": 16}, initial_collect_agent_steps=50, eval_every_env_steps=500,
    eval_episodes=1, eval_workers=0, torch_threads=1,
)  # fmt: skip


def _outcome(run_dir: Path) -> tuple[list[list[float]], str]:
    record = RunRecord(run_dir)
    return [e["returns"] for e in record.evals()], record.summary()["agent_state_sha256"]


def test_a_portable_state_run_is_identical_on_emulated_intel_and_amd_cpus(tmp_path):
    """The whole run: physics, the harness, the agent's math and the evaluations."""
    train_portable(STATE_RUN, tmp_path / "here")
    here = _outcome(tmp_path / "here")
    assert RunRecord(tmp_path / "here").summary()["updates"] > 0
    for cpu in EMULATED_CPUS:
        train_portable(STATE_RUN, tmp_path / cpu, emulate=cpu)
        # (cpu_flags come from /proc/cpuinfo, which the emulator passes through from the host.)
        assert RunRecord(tmp_path / cpu).config()["numerics"]["torch_cpu_capability"] == "AVX2"
        assert _outcome(tmp_path / cpu) == here, f"the run on an emulated {cpu} differs from here"


#: The pixel agents' math in portable mode, without the renderer (whose part is the frames test
#: below; a pixel run under emulation renders too slowly for a test): seeded SAC and PI-SAC on a
#: seeded replay of random frames, a CEB pre-training step (PI-SAC) and two updates at batch 4,
#: then an action; the digest of every parameter and optimizer state and of the actions.
_AGENT_MATH = (
    "import hashlib, numpy as np, torch\n"
    "from gymnasium import spaces\n"
    "from pisac_bench.agents import make_agent\n"
    "from pisac_bench.harness.run.checkpoint import state_sha256\n"
    "from pisac_bench.numerics import check_in_force, run_kernels\n"
    "from pisac_bench.replay import ReplayBuffer\n"
    "check_in_force('portable')\n"
    "torch.set_num_threads(1)\n"
    "pixels, actions = spaces.Box(0, 255, (9, 84, 84), np.uint8), spaces.Box(-1, 1, (1,), np.float32)\n"
    "rng = np.random.default_rng(0)\n"
    "buf = ReplayBuffer((3, 84, 84), np.uint8, 1, 64, frame_stack=3, seed=0)\n"
    "buf.add_reset(rng.integers(0, 256, (9, 84, 84), dtype=np.uint8))\n"
    "for _ in range(40):\n"
    "    buf.add_step(rng.uniform(-1, 1, 1), float(rng.uniform()), False, rng.integers(0, 256, (9, 84, 84), dtype=np.uint8))\n"
    "out = []\n"
    "with run_kernels('portable'):\n"
    "    for name in ('sac', 'pisac'):\n"
    "        agent = make_agent(name, pixels, actions, seed=1, device='cpu', batch_size=4)\n"
    "        if name == 'pisac':\n"
    "            agent.pretrain_update(buf.sample(4, agent.window_agent_steps))\n"
    "        for _ in range(2):\n"
    "            agent.update(buf.sample(4, agent.window_agent_steps))\n"
    "        act = agent.act(rng.integers(0, 256, (9, 84, 84), dtype=np.uint8), explore=False)\n"
    "        out.append(state_sha256(agent.state_dict()) + hashlib.sha256(np.asarray(act).tobytes()).hexdigest())\n"
    "print(' '.join(out))\n"
)


def _agent_math_digest(cpu: str | None) -> str:
    done = subprocess.run(
        [*python_command(cpu), "-c", _AGENT_MATH],
        env=portable_environ(), capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-4000:]
    return done.stdout.strip()


def test_the_pixel_agents_math_is_identical_on_emulated_intel_and_amd_cpus():
    here = _agent_math_digest(None)
    assert len(here.split()) == 2
    for cpu in EMULATED_CPUS:
        assert _agent_math_digest(cpu) == here, f"SAC or PI-SAC on an emulated {cpu} differs from here"


#: Frames of every PlaNet task and finger-spin: the reset and five seeded random steps each.
_FRAMES = (
    "import hashlib, numpy as np\n"
    "from pisac_bench.wrappers.factory import make_env\n"
    "digest = hashlib.sha256()\n"
    "for task in ('cartpole-swingup', 'cheetah-run', 'walker-walk', 'ball_in_cup-catch',\n"
    "             'reacher-easy', 'finger-spin'):\n"
    "    env = make_env(task, obs='pixels')\n"
    "    obs, _ = env.reset(seed=1)\n"
    "    digest.update(np.asarray(obs).tobytes())\n"
    "    rng = np.random.default_rng(0)\n"
    "    for _ in range(5):\n"
    "        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))\n"
    "        digest.update(np.asarray(obs).tobytes())\n"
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
        [*python_command(cpu), "-c", _FRAMES],
        env=env, capture_output=True, text=True, timeout=1800, check=True,
    )  # fmt: skip
    return done.stdout.strip()


def test_the_renderer_differs_across_cpus_without_its_pin_and_not_with_it():
    unpinned = {cpu: _frames_digest(cpu, pinned=False) for cpu in EMULATED_CPUS}
    assert len(set(unpinned.values())) == len(EMULATED_CPUS), unpinned  # the control
    pinned = {cpu: _frames_digest(cpu, pinned=True) for cpu in EMULATED_CPUS}
    assert len(set(pinned.values())) == 1, pinned
    assert all(len(d) == len(hashlib.sha256().hexdigest()) for d in pinned.values())


#: MKL's vector math as torch reaches it (float tensors: the policies' squashing and
#: log-probabilities), on fixed inputs, then a GEMM, for which MKL_VERBOSE names the code MKL
#: dispatched. ``sqrt`` is left out: QEMU computes the ``rsqrtps`` it starts from exactly.
_VECTOR_MATH = (
    "import hashlib, torch\n"
    "torch.manual_seed(0)\n"
    "x = torch.rand(50000) * 4 - 2\n"
    "out = [torch.exp(x), torch.log(x.abs() + 1e-3), torch.tanh(x), torch.erf(x), torch.sin(x)]\n"
    "print(' '.join(hashlib.sha256(y.numpy().tobytes()).hexdigest()[:16] for y in out))\n"
    "torch.rand(64, 64) @ torch.rand(64, 64)\n"
)


def _vector_math(cpu: str | None, mkl_instructions: str, *, cbwr: bool = True) -> tuple[str, str]:
    """The digests of :data:`_VECTOR_MATH`, and MKL's line naming the code it dispatched."""
    env = {**portable_environ(), "MKL_ENABLE_INSTRUCTIONS": mkl_instructions, "MKL_VERBOSE": "1"}
    if not cbwr:  # MKL's BLAS then dispatches by the CPU (and the cap), and names what it took
        env.pop("MKL_CBWR")
    done = subprocess.run(
        [*python_command(cpu), "-c", _VECTOR_MATH],
        env=env, capture_output=True, text=True, timeout=1800, check=True,
    )  # fmt: skip
    lines = done.stdout.splitlines()
    dispatched = next((line for line in lines if " for Intel(R) 64 architecture " in line), "")
    return next(line for line in lines if not line.startswith("MKL_VERBOSE")), dispatched


def test_mkl_vector_math_is_the_same_in_each_code_path_and_the_cap_holds_on_intel():
    """``MKL_ENABLE_INSTRUCTIONS=AVX2`` (portable mode's cap) keeps MKL on code whose vector math
    gives the same bits as MKL's code here and its SSE4.2 code on an emulated Intel CPU.
    The control shows MKL honours the cap on an Intel CPU: capped at SSE4.2, it says it took that
    code instead of the AVX2 code it takes uncapped."""
    _, uncapped_code = _vector_math("Haswell", "", cbwr=False)
    _, older_code = _vector_math("Haswell", "SSE4_2", cbwr=False)
    assert "(Intel(R) AVX2)" in uncapped_code and "(Intel(R) SSE4.2)" in older_code, (
        uncapped_code,
        older_code,
    )
    here, _ = _vector_math(None, "AVX2")
    capped, _ = _vector_math("Haswell", "AVX2")
    older, _ = _vector_math("Haswell", "SSE4_2")
    assert len(here.split()) == 5
    assert capped == here, "MKL's AVX2 vector math on an emulated Intel CPU differs from here"
    assert older == here, "MKL's SSE4.2 vector math on an emulated Intel CPU differs from here"
