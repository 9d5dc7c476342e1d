"""scripts/zero_action_returns.py against a second implementation in raw dm_control: each episode's
initial physics state, taken from the protocol env after its seeded reset, set in
``suite.load``'s env and stepped with zero controls for the task's 1000 control steps."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from dm_control import suite

from pisac_bench.seeding import eval_episode_seed
from pisac_bench.wrappers import make_env

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "zero_action_returns.py"


def _raw_zero_action_return(raw, state: np.ndarray) -> float:
    raw.reset()
    with raw.physics.reset_context():
        raw.physics.set_state(state)
    total, step = 0.0, raw.step(np.zeros(raw.action_spec().shape))
    while True:
        total += float(step.reward)
        if step.last():
            return total
        step = raw.step(np.zeros(raw.action_spec().shape))


def test_the_first_ten_returns_match_raw_dm_control():
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "ball_in_cup-catch", "--episodes", "10", "--seed", "0"],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    printed = [float(x) for x in re.search(r"the first 10: (.*)", done.stdout).group(1).split()]

    env = make_env("ball_in_cup-catch", obs="states")
    raw = suite.load("ball_in_cup", "catch")
    expected = []
    for k in range(10):
        env.reset(seed=eval_episode_seed(0, 0, k))
        expected.append(_raw_zero_action_return(raw, env.unwrapped.physics.get_state().copy()))
    env.close()
    assert printed == [round(r, 1) for r in expected]
    # the committed runs' untrained actors caught the ball in the same one episode (evals.json at 0)
    assert [k for k, r in enumerate(printed) if r >= 900] == [6]
    counts = re.search(r"at least 900: (\d+); 0: (\d+)", done.stdout)
    assert (int(counts.group(1)), int(counts.group(2))) == (1, 9)


def test_an_unknown_task_exits_2_with_the_closest_names():
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "ball_in_cup-cath"], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 2
    assert "did you mean 'ball_in_cup-catch'" in done.stderr
    assert "Traceback" not in done.stderr
