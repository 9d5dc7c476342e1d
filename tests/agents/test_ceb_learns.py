"""CEB learns on real frames: CEB-only steps on random-policy cartpole-swingup frames.

Measured (CPU, fp32, batch 64, seed 0, 2026-12-16): the I(Y;Z) bound (CatGen, nats; at most
log 64 = 4.16) goes from 0.13 (mean of the first 20 steps) to 1.76 (mean of the last 20 of 150).
With the released BatchNorm epsilon of the heads (1e-3) it starts near 0; with PyTorch's 1e-5
(pisac-bench 0.1) it started near -3.0.
About 60 s on 2 cores, hence the slow marker: ``pytest -m slow tests/agents/test_ceb_learns.py``.
"""

import numpy as np
import pytest

from pisac_bench.agents import make_agent
from pisac_bench.replay import replay_for_spaces
from pisac_bench.wrappers import make_env

BATCH = 64
COLLECT_AGENT_STEPS = 300
CEB_UPDATES = 150


@pytest.mark.slow
def test_ceb_pretraining_raises_the_predictive_information_bound():
    env = make_env("cartpole-swingup", seed=0)
    buffer = replay_for_spaces(
        env.observation_space, env.action_space, 1000, frame_stack=env.settings.frame_stack, seed=0
    )
    obs, _ = env.reset()
    buffer.add_reset(obs)
    env.action_space.seed(0)
    for _ in range(COLLECT_AGENT_STEPS):
        action = env.action_space.sample()
        obs, reward, terminated, truncated, _ = env.step(action)
        buffer.add_step(action, reward, terminated, obs)
        if terminated or truncated:
            obs, _ = env.reset()
            buffer.add_reset(obs)
    agent = make_agent("pisac", env.observation_space, env.action_space, seed=0, batch_size=BATCH)
    bounds = [
        float(agent.pretrain_update(buffer.sample(BATCH, 5))["ceb/I_YZ_y0_nats"])
        for _ in range(CEB_UPDATES)
    ]
    start, end = np.mean(bounds[:20]), np.mean(bounds[-20:])
    log_k = np.log(BATCH)
    print(f"I(Y;Z) bound: first 20 steps {start:.3f} nats, last 20 {end:.3f} nats (log K = {log_k:.3f})")
    assert start < 0.5
    assert end > 1.2
    assert end - start > 1.0
    assert max(bounds) <= np.log(BATCH) + 1e-4
