"""Wrapper overhead: a protocol agent step against the raw dm_control work it must do.

Run: ``pytest benchmarks/test_env_speed.py --benchmark-only`` (``tox -e bench`` saves the JSON).
The pixel agent step on cheetah-run (action repeat 4) must cost at most 1.05x the raw cost
(4 physics steps plus one 84x84 render), measured interleaved in the same run.
"""

import statistics
import time

import numpy as np
import pytest

from pisac_bench.wrappers import make_env
from tests.oracle import load_raw

TASK = "cheetah-run"
AR = 4


def _pixel_step(env, action):
    _, _, terminated, truncated, _ = env.step(action)
    if terminated or truncated:
        env.reset()


def _raw_step(raw, action):
    for _ in range(AR):
        if raw.step(action).last():
            raw.reset()
    raw.physics.render(84, 84, camera_id=0)


def _state_step(env, action):
    _, _, terminated, truncated, _ = env.step(action)
    if terminated or truncated:
        env.reset()


def _raw_physics_step(raw, action):
    for _ in range(AR):
        if raw.step(action).last():
            raw.reset()


@pytest.fixture
def action():
    return np.random.default_rng(0).uniform(-1, 1, size=6).astype(np.float32)


@pytest.mark.benchmark(group="pixel-agent-step")
def test_pixel_env_agent_step(benchmark, action):
    env = make_env(TASK, seed=0)
    env.reset()
    benchmark(_pixel_step, env, action)


@pytest.mark.benchmark(group="pixel-agent-step")
def test_raw_four_steps_one_render(benchmark, action):
    raw = load_raw(TASK, 0)
    raw.reset()
    benchmark(_raw_step, raw, action)


@pytest.mark.benchmark(group="state-agent-step")
def test_state_env_agent_step(benchmark, action):
    env = make_env(TASK, obs="states", seed=0)
    env.reset()
    benchmark(_state_step, env, action)


@pytest.mark.benchmark(group="state-agent-step")
def test_raw_four_steps(benchmark, action):
    raw = load_raw(TASK, 0)
    raw.reset()
    benchmark(_raw_physics_step, raw, action)


def _interleaved_medians(fn_a, fn_b, rounds):
    a, b = [], []
    for _ in range(rounds):
        for fn, out in ((fn_a, a), (fn_b, b)):
            start = time.perf_counter()
            fn()
            out.append(time.perf_counter() - start)
    return statistics.median(a), statistics.median(b)


@pytest.mark.benchmark(group="ratios")
def test_pixel_overhead_ratio(benchmark, action):
    """Median wrapper agent step / median raw (4 physics steps + 1 render), interleaved."""
    env, raw = make_env(TASK, seed=0), load_raw(TASK, 0)
    env.reset()
    raw.reset()
    for _ in range(10):  # warm up both renderers
        _pixel_step(env, action)
        _raw_step(raw, action)
    ours, theirs = _interleaved_medians(
        lambda: _pixel_step(env, action), lambda: _raw_step(raw, action), rounds=300
    )
    ratio = ours / theirs
    benchmark.extra_info.update({"wrapper_median_s": ours, "raw_median_s": theirs, "ratio": ratio})
    benchmark.pedantic(_pixel_step, args=(env, action), rounds=5, iterations=1)
    print(f"\npixel agent step {ours * 1e3:.2f} ms, raw {theirs * 1e3:.2f} ms, ratio {ratio:.4f}")
    assert ratio <= 1.05


@pytest.mark.benchmark(group="ratios")
def test_state_overhead(benchmark, action):
    """State env agent step against 4 raw dm_control steps: the overhead per agent step."""
    env, raw = make_env(TASK, obs="states", seed=0), load_raw(TASK, 0)
    env.reset()
    raw.reset()
    ours, theirs = _interleaved_medians(
        lambda: _state_step(env, action), lambda: _raw_physics_step(raw, action), rounds=3000
    )
    benchmark.extra_info.update(
        {
            "wrapper_median_s": ours,
            "raw_median_s": theirs,
            "ratio": ours / theirs,
            "overhead_us_per_agent_step": (ours - theirs) * 1e6,
        }
    )
    benchmark.pedantic(_state_step, args=(env, action), rounds=100, iterations=1)
    print(
        f"\nstate agent step {ours * 1e6:.1f} us, raw {theirs * 1e6:.1f} us, "
        f"overhead {(ours - theirs) * 1e6:.1f} us ({ours / theirs:.3f}x)"
    )
