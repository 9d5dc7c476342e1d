"""The prefetching sampler yields exactly the batches, in order, that sampling in series does."""

import numpy as np
import torch

from pisac_bench.harness.run import prefetch
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.prefetch import BatchPrefetcher
from pisac_bench.harness.run.train import train
from pisac_bench.replay import ReplayBuffer
from tests.fakes import make_fake_env


def _buffer():
    buffer = ReplayBuffer((3, 8, 8), np.uint8, 2, 500, frame_stack=3, seed=7)
    rng = np.random.default_rng(0)
    buffer.add_reset(rng.integers(0, 255, (9, 8, 8), dtype=np.uint8))
    for t in range(200):
        done = t % 50 == 49
        frame = rng.integers(0, 255, (9, 8, 8), dtype=np.uint8)
        buffer.add_step(rng.uniform(-1, 1, 2), float(t), False, frame)
        if done:
            buffer.add_reset(rng.integers(0, 255, (9, 8, 8), dtype=np.uint8))
    return buffer


def test_prefetched_batches_are_the_series_batches():
    series, ahead = _buffer(), _buffer()
    expected = [series.sample(16, 5) for _ in range(9)]
    prefetcher = BatchPrefetcher(ahead, 16, 5, "cpu")
    got = [b for count in (1, 5, 3) for b in prefetcher.batches(count)]
    prefetcher.close()
    assert len(got) == len(expected)
    for a, b in zip(got, expected, strict=True):
        for x, y in zip(a, b, strict=True):
            assert torch.equal(x, y)


def test_a_run_with_prefetching_equals_one_without(tmp_path, monkeypatch):
    config = RunConfig(
        agent="state-sac", task="cartpole-swingup", budget_env_steps=2000, initial_collect_agent_steps=250,
        eval_episodes=2, agent_config={"batch_size": 16},
    )  # fmt: skip
    with_prefetch = train(config, tmp_path / "ahead", progress=False, env_factory=make_fake_env)
    original = prefetch.BatchPrefetcher.__init__

    def series_only(self, *args, **kwargs):
        original(self, *args, **kwargs)
        self.enabled = False

    monkeypatch.setattr(prefetch.BatchPrefetcher, "__init__", series_only)
    in_series = train(config, tmp_path / "series", progress=False, env_factory=make_fake_env)
    assert with_prefetch["agent_state_sha256"] == in_series["agent_state_sha256"]
