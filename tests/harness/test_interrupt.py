"""Ctrl-C during a run: the first stops it at the episode end with a checkpoint, the second at once.

On the fake env of tests/fakes.py with state SAC (real agent, replay and checkpoints). The training
env sends SIGINT to this process at chosen agent steps, as a terminal's Ctrl-C would.
"""

import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pisac_bench.harness.evaluation.episodes import EvalWorkerPool
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.report.verify import verify_run
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.interrupt import RunInterrupted
from pisac_bench.harness.run.train import train
from tests.fakes import FakeEnv, make_fake_env

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _sigint_as_at_a_terminal():
    """Python's own SIGINT handler, as in an interactive shell: a suite started in the background
    of a non-interactive shell inherits SIGINT ignored, and so would its subprocesses."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


# cartpole's action repeat is 4: 250 agent steps an episode of the fake env's 1000 env steps.
CONFIG = RunConfig(
    agent="state-sac",
    task="cartpole-swingup",
    seed=5,
    budget_env_steps=4000,
    initial_collect_agent_steps=50,
    updates_per_agent_step=1,
    eval_episodes=1,
    eval_workers=0,
    checkpoint_every_env_steps=10_000,  # no scheduled checkpoint before the end
    agent_config={"batch_size": 8},
)


def _ctrl_c_at(*agent_steps: int):
    """An env factory whose training episodes (reset without a seed; evaluation episodes have
    theirs) send SIGINT at those agent steps, counted over the training episodes."""

    class CtrlCEnv(FakeEnv):
        taken = 0
        training = False

        def reset(self, *, seed=None, options=None):
            self.training = seed is None
            return super().reset(seed=seed, options=options)

        def step(self, action):
            result = super().step(action)
            if self.training:
                CtrlCEnv.taken += 1
                if CtrlCEnv.taken in agent_steps:
                    signal.raise_signal(signal.SIGINT)
            return result

    def factory(task, *, obs="states", seed=None, **overrides):
        return CtrlCEnv(task, obs=obs, seed=seed, **overrides)

    return factory


def _returns(record):
    return [(e["env_steps"], e["returns"]) for e in record.evals()]


def test_first_ctrl_c_stops_at_the_episode_end_and_resumes_exactly(tmp_path):
    reference = RunRecord(tmp_path / "reference")
    train(CONFIG, reference.dir, env_factory=make_fake_env)

    record = RunRecord(tmp_path / "run")
    with pytest.raises(RunInterrupted, match="at an episode end, 2000 env steps, with a checkpoint"):
        train(CONFIG, record.dir, env_factory=_ctrl_c_at(300))  # in the second episode
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    summary = record.summary()
    assert summary["status"] == "running" and summary["env_steps"] == 2000
    assert summary["reason"].startswith("stopped after Ctrl-C at an episode end, 2000 env steps")
    assert record.checkpoint_dir.is_dir()
    assert [e["env_steps"] for e in record.evals()] == [0, 1000, 2000]
    assert [m["env_steps"] for m in record.metrics()][-1] <= 2000

    resumed = train(CONFIG, record.dir, env_factory=make_fake_env)
    assert resumed["status"] == "finished"
    assert _returns(record) == _returns(reference)
    assert resumed["agent_state_sha256"] == reference.summary()["agent_state_sha256"]
    # The stop fell inside a metrics window (450 updates, windows of 100): the window is carried
    # in the checkpoint, so the lines are those of the uninterrupted run.
    assert record.metrics() == reference.metrics()


def test_second_ctrl_c_stops_at_once_without_a_checkpoint(tmp_path):
    record = RunRecord(tmp_path / "run")
    with pytest.raises(KeyboardInterrupt) as raised:
        train(CONFIG, record.dir, env_factory=_ctrl_c_at(300, 310))
    assert not isinstance(raised.value, RunInterrupted)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert record.summary()["status"] == "running"
    assert not record.checkpoint_dir.exists()


def test_ctrl_c_in_the_last_episode_lets_the_run_finish(tmp_path):
    config = dataclasses.replace(CONFIG, budget_env_steps=2000)
    summary = train(config, tmp_path / "run", env_factory=_ctrl_c_at(300))  # 2000 env steps at 500
    assert summary["status"] == "finished" and summary["env_steps"] == 2000


@pytest.mark.slow  # a run, then its verification stopped (20-25 s)
def test_verify_stops_its_rerun_at_once(tmp_path):
    """``verify`` throws its rerun away: a Ctrl-C there stops at once, with no checkpoint kept."""
    run_dir = tmp_path / "run"
    train(CONFIG, run_dir, env_factory=make_fake_env)
    with pytest.raises(KeyboardInterrupt) as raised:
        verify_run(run_dir, env_factory=_ctrl_c_at(300))
    assert not isinstance(raised.value, RunInterrupted)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_callers_sigint_handler_is_left_alone(tmp_path):
    calls = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: calls.append(signum))
    try:
        summary = train(CONFIG, tmp_path / "run", env_factory=_ctrl_c_at(300))
        assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    assert calls == [signal.SIGINT]
    assert summary["status"] == "finished"


def test_evaluation_workers_ignore_ctrl_c():
    """A terminal's Ctrl-C reaches the whole process group; the pool's owner stops its workers."""
    with EvalWorkerPool(
        ("cartpole-swingup", "states", {}), workers=2, env_factory=make_fake_env
    ) as pool:
        expected = pool.evaluate(lambda obs: np.zeros(1, np.float32), seeds=[1, 2])
        for proc in pool._procs:
            os.kill(proc.pid, signal.SIGINT)
        again = pool.evaluate(lambda obs: np.zeros(1, np.float32), seeds=[1, 2])
        assert all(proc.is_alive() for proc in pool._procs)
    assert again == expected


def test_cli_ctrl_c_exits_130_with_a_checkpoint(tmp_path):
    """``pisac-bench train`` on the real cartpole-swingup (states): SIGINT after its first
    evaluation line; it stops at that episode's end, checkpointed, and says how to continue."""
    run_dir = tmp_path / "run"
    command = [sys.executable, "-m", "pisac_bench.cli", "train", "--agent", "state-sac"]
    command += ["--task", "cartpole-swingup", "--run-dir", str(run_dir), "--env-steps", "100k"]
    command += ["--initial-collect-agent-steps", "300", "--eval-episodes", "1", "--eval-workers", "0"]
    command += ["--agent-config", "batch_size=8", "--progress", "lines", "--torch-threads", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(command, env=env, stderr=subprocess.PIPE, text=True)
    lines = []
    for line in proc.stderr:  # the evaluation at 0 env steps, then the one at 1000
        lines.append(line)
        if "1,000/100,000 env steps" in line:
            proc.send_signal(signal.SIGINT)
            break
    _, rest = proc.communicate(timeout=120)
    assert proc.returncode == 130, "".join(lines) + rest
    assert "Ctrl-C: the run stops at the end of this episode" in rest
    assert "stopped after Ctrl-C at an episode end, " in rest
    summary = RunRecord(run_dir).summary()
    assert summary["status"] == "running" and summary["env_steps"] % 1000 == 0
    assert (run_dir / "checkpoint").is_dir()
