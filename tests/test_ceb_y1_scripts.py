"""scripts/ceb_y1_terms.py and scripts/last_action_share.py against values worked out by hand: a
committed PI-SAC record's windows, a synthetic record, and frames whose spread is known."""

import doctest
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.scripts import ROOT, load_script, run_script

last_action_share = load_script("last_action_share")


def _terms(*args: str) -> subprocess.CompletedProcess:
    return run_script("ceb_y1_terms", *args)


def test_the_committed_cartpole_windows_and_their_bound():
    done = _terms("results/pixels-cpu/pisac/cartpole-swingup/seed_0", "--at", "100000")
    assert done.returncode == 0, done.stderr
    line = next(row for row in done.stdout.splitlines() if row.startswith("| 100,000 "))
    cells = [c.strip() for c in line.strip("|").split("|")]
    window = json.loads(
        (ROOT / "results/pixels-cpu/pisac/cartpole-swingup/seed_0/metrics.jsonl")
        .read_text()
        .splitlines()[-1]
    )
    assert window["env_steps"] == 100_000
    res0, res1 = window["ceb/I_XZ_given_Y_y0_nats"], window["ceb/I_XZ_given_Y_y1_nats"]
    assert cells[1] == f"{int(window['updates']):,}" and cells[2] == "783.2"
    assert cells[5:7] == [f"{res0:.2f}", f"{res1:.2f}"]
    assert cells[7] == f"{(math.sqrt(res1) - math.sqrt(res0)) ** 2:.2f}"
    assert cells[8:] == ["not logged"] * 3


def _record(tmp_path: Path, windows: list[dict]) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text("".join(json.dumps(w) + "\n" for w in windows))
    (run / "evals.json").write_text(json.dumps([{"env_steps": 2000, "returns": [10.0, 20.0]}]))
    return run


def test_a_record_with_the_geometry_shows_it_beside_the_bound(tmp_path):
    window = {
        "updates": 100, "env_steps": 2000, "ceb/I_YZ_y0_nats": 5.0, "ceb/I_YZ_y1_nats": 4.0,
        "ceb/I_XZ_given_Y_y0_nats": 4.0, "ceb/I_XZ_given_Y_y1_nats": 9.0,
        "ceb/KL_b_y0_b_y1_nats": 1.5, "ceb/KL_b_y0_nearest_other_nats": 0.75, "ceb/z_mean_rms": 0.5,
    }  # fmt: skip
    pretraining = {**window, "updates": 0, "env_steps": 1000}
    done = _terms(str(_record(tmp_path, [pretraining, window])), "--every-env-steps", "1000")
    assert done.returncode == 0, done.stderr
    rows = [r for r in done.stdout.splitlines() if r.startswith("| 2,000")]
    # (sqrt 9 - sqrt 4)^2 = 1; the mean return (10 + 20) / 2; pre-training left out.
    assert rows == ["| 2,000 | 100 | 15.0 | 5.00 | 4.00 | 4.00 | 9.00 | 1.00 | 1.50 | 0.75 | 0.50 |"]
    assert "| 1,000 " not in done.stdout


def test_a_run_without_y1_terms_is_refused_with_a_reason(tmp_path):
    done = _terms(str(_record(tmp_path, [{"updates": 100, "env_steps": 2000, "loss/critic": 1.0}])))
    assert done.returncode == 2
    assert "no training window with the y1 terms" in done.stderr and "Traceback" not in done.stderr
    missing = _terms(str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "Traceback" not in missing.stderr


def test_the_share_is_the_within_over_the_across_spread():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (5, 3, 4, 3), dtype=np.uint8)
    other = frames.copy()
    other[:, 0, 0, 0] = frames[:, 0, 0, 0] ^ np.uint8(1)
    a, b = frames.reshape(5, -1).astype(float), other.reshape(5, -1).astype(float)
    within = np.mean([((a[i] - b[i]) ** 2).sum() for i in range(5)])
    across = np.mean([((a[i] - a[j]) ** 2).sum() for i in range(5) for j in range(5) if i != j])
    assert last_action_share.action_share(frames, other) == pytest.approx(within / across, rel=1e-12)
    # The same frames after both actions: the action decides nothing.
    assert last_action_share.action_share(frames, frames) == 0.0
    with pytest.raises(ValueError, match="N >= 2"):
        last_action_share.action_share(frames[:1], frames[:1])


def test_standardizing_keeps_the_share_of_independent_draws_near_one():
    # A "next state" that ignores the state and is all action: the share is 1 up to sampling.
    rng = np.random.default_rng(1)
    a, b = (
        rng.normal(size=(4000, 3)) * [1.0, 10.0, 100.0],
        rng.normal(size=(4000, 3)) * [1.0, 10.0, 100.0],
    )
    assert last_action_share.action_share(*last_action_share.standardized(a, b)) == pytest.approx(
        1.0, abs=0.05
    )


@pytest.mark.parametrize("name, examples", [("ceb_y1_terms", 3), ("last_action_share", 4)])
def test_the_scripts_doctests(name, examples):
    result = doctest.testmod(load_script(name))
    assert result.attempted >= examples and result.failed == 0


def test_the_same_action_twice_gives_the_same_next_frame_in_raw_dm_control(monkeypatch):
    # The oracle: stepping back from a saved state under one action twice must give one frame
    # and one physical state. Reacher keeps its episode's target (a model parameter that a reset
    # would move) and the physics ends back at the saved state.
    monkeypatch.setenv("MUJOCO_GL", "egl")
    from dm_control import suite

    env = suite.load("reacher", "easy", task_kwargs={"random": 0})
    env.reset()
    for _ in range(5):
        env.step(np.full(2, 0.7))
    state = env.physics.get_state().copy()
    target = env.physics.named.model.geom_pos["target"].copy()
    action = np.array([0.9, -0.9])
    frames, physical = last_action_share.step_from(env, state, [action, action], 4, 0)
    assert np.array_equal(frames[0], frames[1]) and np.array_equal(physical[0], physical[1])
    assert np.array_equal(env.physics.get_state(), state)
    assert np.array_equal(env.physics.named.model.geom_pos["target"], target)
    # Another action moves the arm: the frames differ.
    other, _ = last_action_share.step_from(env, state, [action, -action], 4, 0)
    assert not np.array_equal(other[0], other[1])


def test_a_state_sac_replay_gives_states_its_observations_rebuild(tmp_path, monkeypatch):
    # A short real state-SAC run (250 agent steps, checkpointed at its end); the states drawn from
    # its replay must be observed by cartpole's task as the stored observations (checked inside).
    import os

    monkeypatch.setenv("MUJOCO_GL", "egl")
    command = [sys.executable, "-m", "pisac_bench.cli", "train", "--agent", "state-sac",
               "--task", "cartpole-swingup", "--env-steps", "1000", "--initial-collect-agent-steps", "100",
               "--eval-episodes", "1", "--eval-workers", "0", "--agent-config", "batch_size=8",
               "--progress", "off", "--torch-threads", "1", "--root", str(tmp_path)]  # fmt: skip
    env_vars = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, env=env_vars, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    run = tmp_path / "state-sac" / "cartpole-swingup" / "seed_0"
    from dm_control import suite

    env = suite.load("cartpole", "swingup", task_kwargs={"random": 0})
    env.reset()
    rng = np.random.default_rng(0)
    states = last_action_share.cartpole_replay_states(env, run, 800, 4, 40, rng)
    assert len(states) == 40 and all(s.shape == (4,) for s in states)
    # Up to 40 env steps the replay holds the reset observation and 10 more: not 40.
    with pytest.raises(ValueError, match="slots up to 40 env steps"):
        last_action_share.cartpole_replay_states(env, run, 40, 4, 40, rng)
    with pytest.raises(ValueError, match="no complete checkpoint"):
        last_action_share.cartpole_replay_states(env, tmp_path, 1000, 4, 4, rng)


def test_confusable_states_are_those_the_action_moves_past_their_nearest_neighbour():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(30, 4))
    b = a + rng.normal(size=(30, 4)) * rng.uniform(0, 1.5, (30, 1))
    expected = np.mean(
        [
            np.linalg.norm(a[i] - b[i]) > min(np.linalg.norm(a[i] - a[j]) for j in range(30) if j != i)
            for i in range(30)
        ]
    )
    assert 0 < expected < 1
    assert last_action_share.confusable_fraction(a, b) == pytest.approx(expected, abs=1e-12)
    assert last_action_share.confusable_fraction(a, a) == 0.0
