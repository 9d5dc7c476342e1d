"""Gradient-step time of the reference agents, replay sampling time and replay memory.

Run: ``pytest benchmarks/test_agent_speed.py -o addopts= --benchmark-only -s``.
Batch 256 (the protocol's), cartpole-shaped inputs (pixels (9, 84, 84), 1 action; states 5-d).
"""

import statistics
import time

import numpy as np
import pytest
import torch
from gymnasium import spaces

from pisac_bench.agents import make_agent, metrics_to_floats
from pisac_bench.replay import ReplayBuffer

BATCH = 256
PIXELS = spaces.Box(0, 255, (9, 84, 84), np.uint8)
STATES = spaces.Box(-np.inf, np.inf, (5,), np.float32)
ACTIONS = spaces.Box(-1, 1, (1,), np.float32)


def _filled(frame_shape, dtype, stack, slots, capacity=None, seed=0):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(frame_shape, dtype, 1, capacity or slots, frame_stack=stack, seed=seed)
    frames = rng.integers(0, 256, (64, frame_shape[0] * stack, *frame_shape[1:])).astype(dtype)
    buf.add_reset(frames[0])
    for t in range(1, slots):
        if t % 251 == 0:
            buf.add_reset(frames[t % 64])
        else:
            buf.add_step(rng.uniform(-1, 1, 1), 1.0, False, frames[t % 64])
    return buf


@pytest.fixture(scope="module")
def pixel_buffer():
    return _filled((3, 84, 84), np.uint8, 3, 2000)


@pytest.fixture(scope="module")
def state_buffer():
    return _filled((5,), np.float32, 1, 2000)


def _agent(name, bf16):
    space = STATES if name == "state-sac" else PIXELS
    return make_agent(name, space, ACTIONS, seed=0, device="cpu", bf16=bf16)


def _update(agent, batch):
    metrics_to_floats(agent.update(batch))


@pytest.mark.parametrize("bf16", [False, True], ids=["fp32", "bf16"])
@pytest.mark.parametrize("name", ["state-sac", "sac", "pisac"])
def test_update_time(benchmark, name, bf16, pixel_buffer, state_buffer):
    benchmark.group = f"update-{name}"
    agent = _agent(name, bf16)
    buf = state_buffer if name == "state-sac" else pixel_buffer
    batch = buf.sample(BATCH, agent.window_agent_steps)
    _update(agent, batch)  # warm-up
    rounds = 200 if name == "state-sac" else 5
    benchmark.pedantic(_update, args=(agent, batch), rounds=rounds, iterations=1)


@pytest.mark.parametrize("bf16", [False, True], ids=["fp32", "bf16"])
def test_pisac_over_sac_ratio(benchmark, bf16, pixel_buffer):
    """Median PI-SAC update / median SAC update, interleaved in one run."""
    benchmark.group = "ratio"
    sac, pisac = _agent("sac", bf16), _agent("pisac", bf16)
    batch = pixel_buffer.sample(BATCH, 5)
    times = {"sac": [], "pisac": []}
    for _ in range(4):
        for name, agent in (("sac", sac), ("pisac", pisac)):
            start = time.perf_counter()
            _update(agent, batch)
            times[name].append(time.perf_counter() - start)
    sac_s, pisac_s = (statistics.median(times[k][1:]) for k in ("sac", "pisac"))
    benchmark.extra_info.update(
        {"sac_median_s": sac_s, "pisac_median_s": pisac_s, "ratio": pisac_s / sac_s}
    )
    print(
        f"\n{'bf16' if bf16 else 'fp32'}: sac {sac_s:.3f} s, pisac {pisac_s:.3f} s, ratio {pisac_s / sac_s:.2f}"
    )
    benchmark.pedantic(_update, args=(sac, batch), rounds=1, iterations=1)


@pytest.mark.parametrize("name", ["sac", "pisac"])
def test_bf16_losses_against_fp32(benchmark, name, pixel_buffer):
    """Relative difference of the first update's losses, bf16 vs fp32, from the same weights."""
    benchmark.group = "bf16-tolerance"
    batch = pixel_buffer.sample(BATCH, 5)
    fp32 = metrics_to_floats(_agent(name, False).update(batch))
    bf16 = metrics_to_floats(_agent(name, True).update(batch))
    rel = {
        k: abs(bf16[k] - fp32[k]) / max(abs(fp32[k]), 1e-8)
        for k in fp32
        if k.startswith(("loss/", "ceb/"))
    }
    benchmark.extra_info.update({f"rel_diff/{k}": v for k, v in rel.items()})
    print(
        f"\n{name} bf16 vs fp32 relative loss differences: "
        + ", ".join(f"{k} {v:.2e}" for k, v in rel.items())
    )
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)


def test_replay_sample_256x5(benchmark):
    """Sampling 256 windows of 5 agent steps (frames gathered, stacks rebuilt) from 100k slots."""
    benchmark.group = "replay"
    buf = _filled((3, 84, 84), np.uint8, 3, 100_000)
    benchmark(buf.sample, BATCH, 5)


def test_replay_memory_per_agent_step(benchmark):
    """Bytes per stored slot at the protocol's capacity (100k), pixels with 6-d actions."""
    benchmark.group = "replay"
    buf = ReplayBuffer((3, 84, 84), np.uint8, 6, 100_000, frame_stack=3)
    per_slot = buf.nbytes_per_slot()
    benchmark.extra_info.update({"bytes_per_slot": per_slot, "ratio_to_frame": per_slot / 21_168})
    print(
        f"\nreplay: {per_slot:.1f} bytes per slot ({per_slot / 21_168:.4f} x 21,168), "
        f"{per_slot * 100_000 / 1e9:.3f} GB at capacity"
    )
    assert per_slot <= 1.05 * 21_168
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)


def test_torch_threads(benchmark):
    benchmark.extra_info["torch_threads"] = torch.get_num_threads()
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
