"""End-to-end speed of the harness on cartpole-swingup: training agent steps per second, and
parallel over sequential evaluation.

Run: ``pytest benchmarks/test_harness_speed.py -o addopts= --benchmark-only -s``.

Training agent steps/s is what the run summary reports (``train_agent_steps_per_s_this_session``):
act → env step (action repeat 4, one render for pixels) → store → the task's 2 gradient steps at batch
256, evaluations excluded. Each case trains a run through its random collection and a warm-up of
agent steps (the first updates compile kernels and grow the allocator's heap), then extends the same
run, in the same process, by the timed agent steps: the extension's session rate is the figure.
Pre-training is switched off (``pretrain_updates=0``) so the benchmark times the steady-state loop
(``benchmarks/test_agent_speed.py`` times PI-SAC's CEB pre-training step on its own).
"""

import statistics
import time

import numpy as np
import pytest

from pisac_bench.agents import make_agent
from pisac_bench.agents.checks import checked_act
from pisac_bench.agents.device import torch_threads_while
from pisac_bench.harness.evaluation.episodes import EvalWorkerPool, evaluate_sequential
from pisac_bench.harness.evaluation.run_evals import EVAL_ACT_TORCH_THREADS
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from pisac_bench.wrappers import make_env

TASK = "cartpole-swingup"
COLLECT_AGENT_STEPS = 300
WARMUP_AGENT_STEPS = 10
FASTEST = {"bf16": True, "channels_last": True, "compile_encoder": True}
#: (agent, agent options, training agent steps timed after the warm-up)
CASES = {
    "state-sac": ("state-sac", {}, 1000),
    "sac-fp32": ("sac", {}, 50),
    "sac-fastest": ("sac", FASTEST, 50),
    "pisac-fp32": ("pisac", {}, 50),
    "pisac-fastest": ("pisac", FASTEST, 50),
}


def _config(agent: str, options: dict, training_agent_steps: int, **overrides) -> RunConfig:
    settings = dict(
        agent=agent,
        task=TASK,
        seed=0,
        budget_env_steps=(COLLECT_AGENT_STEPS + training_agent_steps) * 4,
        device="cpu",
        agent_config=options,
        initial_collect_agent_steps=COLLECT_AGENT_STEPS,
        pretrain_updates=0,
        eval_every_env_steps=100_000,  # only the evaluation at 0 env steps
        eval_episodes=1,
        eval_workers=0,
        checkpoint_every_env_steps=10**9,
    )
    settings.update(overrides)
    return RunConfig(**settings)


@pytest.mark.parametrize("case", list(CASES))
def test_train_agent_steps_per_s(benchmark, case, tmp_path):
    agent, options, agent_steps = CASES[case]
    run_dir = tmp_path / "run"
    train(_config(agent, options, WARMUP_AGENT_STEPS), run_dir, progress=False)
    extended = _config(agent, options, WARMUP_AGENT_STEPS + agent_steps)
    summaries = []

    def run():
        summaries.append(train(extended, run_dir, progress=False))

    benchmark.pedantic(run, rounds=1, iterations=1)
    summary = summaries[0]
    assert summary["env_steps"] == extended.budget_env_steps
    rate = summary["train_agent_steps_per_s_this_session"]
    benchmark.extra_info["train_agent_steps_per_s"] = rate
    benchmark.extra_info["train_env_steps_per_s"] = rate * 4
    print(
        f"\n{case}: {rate:.3g} training agent steps/s = {rate * 4:.3g} env steps/s "
        f"over {agent_steps} agent steps after {WARMUP_AGENT_STEPS} of warm-up"
    )


def test_parallel_over_sequential_evaluation(benchmark):
    """4 pixel episodes of a PI-SAC policy: sequential vs 2 worker processes (2 cores)."""
    env = make_env(TASK, obs="pixels")
    agent = make_agent("pisac", env.observation_space, env.action_space, seed=0, device="cpu")

    def policy(obs):
        return checked_act(agent, obs, explore=False, action_space=env.action_space)

    seeds = [11, 12, 13, 14]
    pool = EvalWorkerPool((TASK, "pixels", {}), workers=2)
    try:
        # As the harness evaluates: the policy acts with EVAL_ACT_TORCH_THREADS, sequential or not.
        with torch_threads_while(EVAL_ACT_TORCH_THREADS):
            started = time.perf_counter()
            sequential = evaluate_sequential(env, policy, seeds)
            sequential_s = time.perf_counter() - started
            times, results = [], []

            def parallel():
                t = time.perf_counter()
                results.append(pool.evaluate(policy, seeds))
                times.append(time.perf_counter() - t)

            benchmark.pedantic(parallel, rounds=2, iterations=1)
    finally:
        pool.close()
    assert all(np.array_equal(r, sequential) for r in results)
    parallel_s = statistics.median(times)
    benchmark.extra_info.update(
        sequential_s=sequential_s, parallel_s=parallel_s, speedup=sequential_s / parallel_s
    )
    print(
        f"\n4 pixel eval episodes: sequential {sequential_s:.1f} s, 2 workers {parallel_s:.1f} s "
        f"(median of 2), speed-up {sequential_s / parallel_s:.2f}x"
    )
