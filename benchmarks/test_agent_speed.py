"""Gradient-step time of the reference agents, their convolution floor, replay sampling and memory.

Run: ``pytest benchmarks/test_agent_speed.py -o addopts= --benchmark-only -s``.
Batch 256 (the protocol's), cartpole-shaped inputs (pixels (9, 84, 84), 1 action; states 5-d).

The convolution floor of a pixel agent's update: the convolutions that update runs (recorded by
hooks on the encoders' ``Conv2d`` layers during a real update: how many encoder passes, which with
gradients), replayed alone with ``torch.nn.functional.conv2d`` on inputs of the same shapes, dtype and
memory format, forward and, for the passes with gradients, backward. ``update / floor`` is how much
of an update is not convolution.
"""

import statistics
import time
from contextlib import nullcontext

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from gymnasium import spaces
from torch import nn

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


PRECISIONS = {
    "fp32": {},
    "bf16": {"bf16": True},
    "bf16-cl": {"bf16": True, "channels_last": True},
    # torch.compile of the encoder's input scaling and FRN+TLU layers (compiled in the warm-up)
    "fp32-compiled": {"compile_encoder": True},
    "fp32-cl-compiled": {"channels_last": True, "compile_encoder": True},
    "bf16-cl-compiled": {"bf16": True, "channels_last": True, "compile_encoder": True},
}
ENCODER_ONLY = ("channels_last", "compile_encoder")
#: Updates before an update is timed against its floor: the first ones of a process are slower
#: while glibc's heap grows to the update's working set (page faults), which a training run's
#: 48,000 updates do not see.
WARMUP_UPDATES = 3


def _agent(name, precision):
    space = STATES if name == "state-sac" else PIXELS
    options = dict(PRECISIONS[precision])
    if name == "state-sac":
        for key in ENCODER_ONLY:
            options.pop(key, None)
    return make_agent(name, space, ACTIONS, seed=0, device="cpu", **options)


def _update(agent, batch):
    metrics_to_floats(agent.update(batch))


def _recorded_convolutions(agent, batch):
    """The encoder passes of one update: per pass, the (input shape, dtype, memory format, weight,
    stride) of each conv layer, and whether the pass records gradients."""
    calls = []

    def hook(module, inputs, _output):
        x = inputs[0]
        cl = x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last)
        calls.append((module, tuple(x.shape), x.dtype, cl, torch.is_grad_enabled()))

    convs = [m for m in agent._modules().values() for m in m.modules() if isinstance(m, nn.Conv2d)]
    handles = [m.register_forward_hook(hook) for m in convs]
    try:
        _update(agent, batch)
    finally:
        for h in handles:
            h.remove()
    per_pass = sum(1 for m in agent.encoder.modules() if isinstance(m, nn.Conv2d))
    assert len(calls) % per_pass == 0, len(calls)
    return [calls[i : i + per_pass] for i in range(0, len(calls), per_pass)]


def _conv_floor(passes, autocast_bf16):
    """A callable running the recorded encoder passes' convolutions alone (forward; backward for
    the passes with gradients)."""
    prepared = []
    for layers in passes:
        first = layers[0]
        fmt = torch.channels_last if first[3] else torch.contiguous_format
        x = torch.rand(first[1], dtype=first[2]).contiguous(memory_format=fmt)
        weights = [
            (
                m.weight.detach().clone().requires_grad_(),
                m.bias.detach().clone().requires_grad_(),
                m.stride,
            )
            for m, *_ in layers
        ]
        prepared.append((x, weights, first[4]))

    def run():
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if autocast_bf16 else nullcontext()
        for x, weights, grad in prepared:
            with ctx, torch.set_grad_enabled(grad):
                h = x
                for w, b, stride in weights:
                    h = F.conv2d(h, w, b, stride=stride)
            if grad:
                h.backward(torch.ones_like(h))

    return run


@pytest.mark.parametrize("precision", list(PRECISIONS))
@pytest.mark.parametrize("name", ["state-sac", "sac", "pisac"])
def test_update_time(benchmark, name, precision, pixel_buffer, state_buffer):
    if name == "state-sac" and any(k in PRECISIONS[precision] for k in ENCODER_ONLY):
        pytest.skip("no conv encoder")
    benchmark.group = f"update-{name}"
    agent = _agent(name, precision)
    buf = state_buffer if name == "state-sac" else pixel_buffer
    batch = buf.sample(BATCH, agent.window_agent_steps)
    _update(agent, batch)  # warm-up
    rounds = 200 if name == "state-sac" else 5
    benchmark.pedantic(_update, args=(agent, batch), rounds=rounds, iterations=1)


@pytest.mark.parametrize("precision", ["fp32", "bf16-cl-compiled"])
def test_pretrain_update_time(benchmark, precision, pixel_buffer):
    """PI-SAC's CEB-only pre-training step (5000 of them before its first SAC update)."""
    benchmark.group = "pretrain-pisac"
    agent = _agent("pisac", precision)
    batch = pixel_buffer.sample(BATCH, agent.window_agent_steps)

    def pretrain():
        metrics_to_floats(agent.pretrain_update(batch))

    pretrain()  # warm-up (and compilation)
    benchmark.pedantic(pretrain, rounds=5, iterations=1)
    median_s = benchmark.stats.stats.median
    print(f"\npisac {precision}: CEB pre-training update {median_s:.3f} s (median of 5)")


def _median_s(fn, rounds):
    fn()
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


@pytest.mark.parametrize("precision", list(PRECISIONS))
@pytest.mark.parametrize("name", ["sac", "pisac"])
def test_update_over_convolution_floor(benchmark, name, precision, pixel_buffer):
    """Median update time, median time of its convolutions alone, and their ratio, in one test."""
    benchmark.group = f"floor-{name}"
    agent = _agent(name, precision)
    batch = pixel_buffer.sample(BATCH, agent.window_agent_steps)
    for _ in range(WARMUP_UPDATES):  # compilation, and the heap grown to the update's working set
        _update(agent, batch)
    passes = _recorded_convolutions(agent, batch)
    floor = _conv_floor(passes, autocast_bf16=agent.cfg.bf16)
    update_s = _median_s(lambda: _update(agent, batch), rounds=5)
    floor_s = _median_s(floor, rounds=5)
    with_grad = sum(1 for layers in passes if layers[0][4])
    benchmark.extra_info.update(
        update_s=update_s,
        floor_s=floor_s,
        ratio=update_s / floor_s,
        encoder_passes=len(passes),
        encoder_passes_with_grad=with_grad,
    )
    print(
        f"\n{name} {precision}: update {update_s:.3f} s, convolution floor {floor_s:.3f} s "
        f"({len(passes)} encoder passes, {with_grad} with backward), update / floor "
        f"{update_s / floor_s:.2f}"
    )
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)


@pytest.mark.parametrize("precision", list(PRECISIONS))
def test_pisac_over_sac_ratio(benchmark, precision, pixel_buffer):
    """Median PI-SAC update / median SAC update, interleaved in one run."""
    benchmark.group = "ratio"
    sac, pisac = _agent("sac", precision), _agent("pisac", precision)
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
    print(f"\n{precision}: sac {sac_s:.3f} s, pisac {pisac_s:.3f} s, ratio {pisac_s / sac_s:.2f}")
    benchmark.pedantic(_update, args=(sac, batch), rounds=1, iterations=1)


@pytest.mark.parametrize("precision", [p for p in PRECISIONS if p != "fp32"])
@pytest.mark.parametrize("name", ["sac", "pisac"])
def test_speed_option_losses_against_fp32(benchmark, name, precision, pixel_buffer):
    """The first update's losses with a speed option and in fp32 eager, same weights and batch."""
    benchmark.group = "speed-option-tolerance"
    batch = pixel_buffer.sample(BATCH, 5)
    fp32 = metrics_to_floats(_agent(name, "fp32").update(batch))
    option = metrics_to_floats(_agent(name, precision).update(batch))
    keys = [k for k in fp32 if k.startswith(("loss/", "ceb/"))]
    diff = {k: abs(option[k] - fp32[k]) for k in keys}
    benchmark.extra_info.update({f"abs_diff/{k}": v for k, v in diff.items()})
    benchmark.extra_info.update({f"fp32/{k}": fp32[k] for k in keys})
    rows = ", ".join(f"{k} {fp32[k]:.4g} ({diff[k]:.1e})" for k in keys)
    print(f"\n{name} {precision}: fp32 value (|{precision} - fp32|): {rows}")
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
