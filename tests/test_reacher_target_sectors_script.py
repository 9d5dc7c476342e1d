"""scripts/reacher_target_sectors.py against raw dm_control: each evaluation episode's target, from
``suite.load`` seeded with the episode's seed (the model's target position, which the task sets at
reset), and the returns of the run's evals.json, episode by episode."""

import json
from pathlib import Path

import numpy as np
from dm_control import suite

from pisac_bench.seeding import eval_episode_seed
from tests.scripts import load_script, run_script


def _run_dir(tmp_path: Path, task: str, seed: int, returns: list[list[float]]) -> Path:
    run = tmp_path / task
    run.mkdir()
    config = {"config": {"task": task, "seed": seed, "protocol": "pisac"}}
    (run / "config.json").write_text(json.dumps(config))
    evals = [
        {"env_steps": 1000 * i, "returns": r, "mean_return": sum(r) / len(r)}
        for i, r in enumerate(returns)
    ]
    (run / "evals.json").write_text(json.dumps(evals))
    return run


def test_the_targets_and_returns_are_those_of_raw_dm_control_and_the_record(tmp_path):
    returns = [[float(1000 * ((i + k) % 3 != 0)) for k in range(4)] for i in range(3)]
    run = _run_dir(tmp_path, "reacher-easy", 5, returns)
    rows = load_script("reacher_target_sectors").episode_starts(
        run, from_env_steps=1000, to_env_steps=2000
    )  # evaluations 1, 2
    assert rows.shape == (8, 4)
    expected = []
    for i in (1, 2):
        for k in range(4):
            raw = suite.load("reacher", "easy", task_kwargs={"random": eval_episode_seed(5, i, k)})
            raw.reset()
            x, y = raw.physics.named.model.geom_pos["target"][:2]
            expected.append((returns[i][k], np.degrees(np.arctan2(y, x)), np.hypot(x, y)))
    np.testing.assert_allclose(rows[:, [0, 1, 3]], np.array(expected), rtol=0, atol=1e-9)
    assert np.all(np.abs(rows[:, 2]) <= 180.0)


def test_the_command_counts_failures_per_sector_and_refuses_other_tasks(tmp_path):
    run = _run_dir(tmp_path, "reacher-easy", 0, [[0.0, 990.0, 0.0], [970.0, 5.0, 1000.0]])
    done = run_script("reacher_target_sectors", str(run), "--sectors", "2")
    assert done.returncode == 0, done.stderr
    assert f"{run}: 6 episodes, 3 below 100" in done.stdout
    halves = done.stdout.splitlines()[1]  # "  target angle (deg): -180: a/b, 0: c/d"
    cells = [cell.split(": ")[-1] for cell in halves.split(", ")]
    assert sum(int(c.split("/")[0]) for c in cells) == 3
    assert sum(int(c.split("/")[1]) for c in cells) == 6
    other = _run_dir(tmp_path, "cartpole-swingup", 0, [[1.0]])
    done = run_script("reacher_target_sectors", str(other))
    assert done.returncode == 2
    assert "is a run of cartpole-swingup, not reacher-easy" in done.stderr
    assert "Traceback" not in done.stderr
