"""Kill -9 at a random point, resume, and get the evaluations of an uninterrupted run.

On the fake env of tests/fakes.py (the agents, replay, frames and checkpoints are real; pixel SAC
at 32x32 to keep it quick), and, behind the slow marker, state SAC on the real cartpole-swingup
(the dm_control task's random state restored).
"""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from tests.fakes import make_fake_env, small_run_config

ROOT = Path(__file__).resolve().parents[2]

STATE = small_run_config()  # state-sac, seed 3, 4000 env steps, a checkpoint every 1000
PIXELS = RunConfig(
    agent="sac",
    task="cartpole-swingup",
    seed=4,
    budget_env_steps=2000,
    env_overrides={"action_repeat": 8, "image_size": 32},
    initial_collect_agent_steps=50,
    updates_per_agent_step=1,
    eval_episodes=1,
    eval_workers=0,
    checkpoint_every_env_steps=1000,
    agent_config={"batch_size": 8},
    torch_threads=1,  # the subprocess and this one alike, whatever a fresh process would get
)


def _kill_at_random_point(config, run_dir, duration_s, rng, fake, tries=4):
    """SIGKILL a subprocess run at a random time; a shorter one if it finished first.

    The subprocess can run faster than the reference did when the machine's load changes, so a
    try whose run finished before the kill (its summary says finished, whether or not the process
    had exited) is discarded and retried with half the delay.
    """
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    payload = json.dumps(dataclasses.asdict(config))
    fraction = rng.uniform(0.1, 0.9)
    for _ in range(tries):
        proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("run_train.py")), payload, str(run_dir)]
            + (["fake"] if fake else []),
            env=env,
        )
        deadline = time.time() + 120
        while not (run_dir / "summary.json").exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        delay = fraction * duration_s
        time.sleep(delay)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        # Killed mid-way: done. Finished (exit 0), or killed after writing its final summary (in
        # its teardown): too late, try again earlier.
        if proc.returncode != 0 and RunRecord(run_dir).status() != "finished":
            break
        shutil.rmtree(run_dir)
        fraction /= 2
    return delay, proc.returncode


@pytest.mark.parametrize(
    ("config", "fake"),
    [
        # A SIGKILL at a random point, retried until it lands mid-run: 30-70 s each, so slow; the
        # default suite resumes exactly in test_train.py (wall-time stop) and test_damaged_records.py.
        pytest.param(STATE, True, marks=pytest.mark.slow),
        pytest.param(STATE, False, marks=pytest.mark.slow),
        pytest.param(PIXELS, True, marks=pytest.mark.slow),
    ],
    ids=["state-sac-fake-env", "state-sac", "sac-pixels-fake-env"],
)
def test_sigkill_then_resume_equals_uninterrupted(tmp_path, config, fake):
    factory = make_fake_env if fake else None
    start = time.time()
    reference = train(config, tmp_path / "reference", env_factory=factory)
    duration = time.time() - start
    assert reference["status"] == "finished"
    expected = RunRecord(tmp_path / "reference")

    rng = np.random.default_rng(int(time.time()))
    run_dir = tmp_path / "killed"
    delay, returncode = _kill_at_random_point(config, run_dir, duration, rng, fake)
    killed = RunRecord(run_dir)
    assert returncode == -signal.SIGKILL, "the run should have been killed mid-way; make it longer"
    assert killed.status() == "running"
    print(f"killed after {delay:.1f} s at {killed.summary().get('env_steps')} env steps (checkpointed)")
    resumed = train(config, run_dir, env_factory=factory)
    assert resumed["status"] == "finished"
    got, want = killed.evals(), expected.evals()
    assert [e["env_steps"] for e in got] == [e["env_steps"] for e in want]
    for a, b in zip(got, want, strict=True):
        assert a["returns"] == b["returns"], f"evaluation at {a['env_steps']} env steps differs"
    assert killed.metrics() == expected.metrics()
