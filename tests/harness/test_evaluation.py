"""Parallel evaluation equals sequential evaluation."""

import numpy as np
import pytest
import torch

from pisac_bench.agents import make_agent
from pisac_bench.harness.evaluation.episodes import (
    EvalWorkerPool,
    evaluate_sequential,
    make_eval_env,
    worker_context,
)
from pisac_bench.seeding import eval_episode_seed
from pisac_bench.wrappers import make_env
from tests.fakes import make_fake_env

SPEC = ("cartpole-swingup", "pixels", {"action_repeat": 8})


def _parallel_equals_sequential_on_pixels(env_factory, episodes):
    env = make_eval_env(SPEC, env_factory)
    agent = make_agent("sac", env.observation_space, env.action_space, seed=0)

    def policy(obs):
        return agent.act(obs, explore=False)

    seeds = [eval_episode_seed(0, 1, k) for k in range(episodes)]
    sequential = evaluate_sequential(env, policy, seeds)
    with EvalWorkerPool(SPEC, workers=2, env_factory=env_factory) as pool:
        parallel = pool.evaluate(policy, seeds)
    assert parallel == sequential
    assert len(set(sequential)) == episodes, "different seeds, different episodes"


@pytest.mark.slow  # 12 s, mostly the workers' start; test_state_parallel_equals_sequential stays
def test_parallel_equals_sequential_on_fake_pixels():
    """Five episodes on two workers: the pipelining hands the later seeds to whichever is free."""
    _parallel_equals_sequential_on_pixels(make_fake_env, 5)


@pytest.mark.slow
def test_parallel_equals_sequential_on_pixels():
    _parallel_equals_sequential_on_pixels(None, 3)


def test_worker_context_is_not_fork():
    assert worker_context().get_start_method() in ("forkserver", "spawn")


def test_worker_env_error_is_reported():
    with pytest.raises(RuntimeError, match="evaluation environment error"):
        EvalWorkerPool(("cheetah-sprint", "states", {}), workers=1)


def test_a_worker_whose_owner_is_gone_exits_quietly():
    """Its owner killed (here: its end of the pipe closed), a worker exits with status 0 instead of
    printing a traceback of the EOFError."""
    pool = EvalWorkerPool(("cartpole-swingup", "states", {}), workers=1, env_factory=make_fake_env)
    (proc,) = pool._procs
    pool._conns[0].close()
    proc.join(timeout=30)
    assert proc.exitcode == 0


def test_state_parallel_equals_sequential():
    spec = ("reacher-easy", "states", {})
    env = make_env(spec[0], obs=spec[1])
    weights = np.random.default_rng(0).normal(size=(env.observation_space.shape[0], 2))

    def policy(obs):
        return np.tanh(obs @ weights).astype(np.float32)

    seeds = [11, 12, 13, 14]
    with EvalWorkerPool(spec, workers=2) as pool:
        assert pool.evaluate(policy, seeds) == evaluate_sequential(env, policy, seeds)


@pytest.mark.parametrize("workers", [0, 2])
def test_evaluations_act_with_one_torch_thread(workers, tmp_path):
    """A run with 2 torch threads explores with 2 and evaluates with 1 (sequential or with workers),
    then gets its 2 back (it explores after its evaluations at 0 and 1000 env steps); the caller
    has its own count after the run."""
    from pisac_bench.harness.evaluation.run_evals import EVAL_ACT_TORCH_THREADS
    from pisac_bench.harness.run.config import RunConfig
    from pisac_bench.harness.run.train import train
    from tests.agents.custom_agents import ThreadCountingAgent

    ThreadCountingAgent.seen.clear()
    callers = torch.get_num_threads()
    config = RunConfig(
        agent="tests.agents.custom_agents:ThreadCountingAgent",
        task="cartpole-swingup",
        seed=0,
        budget_env_steps=2000,
        initial_collect_agent_steps=100,
        eval_episodes=2,
        eval_workers=workers,
        torch_threads=2,
    )
    train(config, tmp_path / "run", env_factory=make_fake_env, progress=False)
    assert EVAL_ACT_TORCH_THREADS == 1
    assert ThreadCountingAgent.seen == {"explore": {2}, "evaluate": {1}}
    assert torch.get_num_threads() == callers
