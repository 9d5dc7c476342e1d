"""A loop of one's own with the protocol's envs, evaluator and record (pisac_bench.own_loop).

Oracles: the harness's own ``train`` (same seed, same deterministic policy: the same evaluation
returns bit for bit), the leaderboard validator and builder, ``report`` and ``verify`` on the record
the loop leaves, and the documented example run as the docs say.
"""

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pisac_bench.cli import main
from pisac_bench.harness.records.run_record import RunRecord, RunRecordError
from pisac_bench.harness.report.runs import load_runs
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from pisac_bench.leaderboards.build import empty_leaderboard, measured_entries, merge_entries
from pisac_bench.leaderboards.validate import validate_data
from pisac_bench.own_loop import OwnLoopRun
from tests.fakes import make_fake_env

ROOT = Path(__file__).resolve().parents[2]
CODE = "https://example.org/my-agent@0123abc"
OwnLoop = functools.partial(OwnLoopRun, env_factory=make_fake_env, obs="states", code=CODE)


def fixed_policy(obs):
    """A deterministic policy of the observation (what a trained actor is to the evaluator)."""
    return np.tanh(np.array([obs.sum() - 0.5], dtype=np.float32))


def _loop(run, budget_env_steps, agent_steps_per_call=1):
    """A user's loop: a random walk through the train env; evaluations where they are due."""
    env = run.make_env()
    env.reset()
    env_steps = agent_steps = updates = 0
    run.evaluate(fixed_policy, env_steps=0, agent_steps=0, updates=0)
    rng = np.random.default_rng(0)
    while env_steps < budget_env_steps:
        for _ in range(agent_steps_per_call):
            _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, (1,)).astype(np.float32))
            agent_steps += 1
            env_steps += info["env_steps"]
            if terminated or truncated:
                env.reset()
        updates += 1
        if run.is_due(env_steps):
            run.evaluate(fixed_policy, env_steps=env_steps, agent_steps=agent_steps, updates=updates)
    env.close()


class FixedPolicyAgent:
    """The same policy as an agent of the harness (random while exploring)."""

    obs_kind = "states"
    batch_size = 4

    def __init__(self, observation_space, action_space, *, seed=0, device=None):
        self.rng = np.random.default_rng(seed)

    def act(self, obs, *, explore):
        if explore:
            return self.rng.uniform(-1, 1, (1,)).astype(np.float32)
        return fixed_policy(obs)

    def update(self, batch):
        return {}

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass


def test_its_evaluations_are_the_harness_evaluations_bit_for_bit(tmp_path):
    with OwnLoop(
        "fixed",
        "cartpole-swingup",
        seed=5,
        root=tmp_path / "own",
        budget_env_steps=3000,
        eval_episodes=3,
    ) as run:
        _loop(run, 3000)
    config = RunConfig(
        f"{__name__}:FixedPolicyAgent",
        "cartpole-swingup",
        seed=5,
        budget_env_steps=3000,
        eval_episodes=3,
        initial_collect_agent_steps=10,
        eval_workers=0,
        device="cpu",
    )
    train(config, tmp_path / "harness", env_factory=make_fake_env)
    own = RunRecord(tmp_path / "own" / "fixed" / "cartpole-swingup" / "seed_5")
    harness = RunRecord(tmp_path / "harness")
    assert [e["returns"] for e in own.evals()] == [e["returns"] for e in harness.evals()]
    assert [e["env_steps"] for e in own.evals()] == [0, 1000, 2000, 3000]
    assert own.summary()["status"] == "finished"
    config_record = own.config()
    assert config_record["origin"]["kind"] == "own_loop" and config_record["origin"]["code"] == CODE
    assert config_record["identity"]["origin"] == {"kind": "own_loop", "code": CODE}
    assert "eval_episodes 3 != protocol 10" in config_record["off_protocol_reasons"]


def test_a_finished_own_loop_run_enters_a_leaderboard_marked_as_such(tmp_path):
    with OwnLoop(
        "fixed",
        "cheetah-run",
        seed=0,
        root=tmp_path,
        settings={"num_envs": 5},
        device="an NVIDIA A100",
    ) as run:
        # cheetah-run: evaluations every 2500 env steps (41 to 100k); a vector of 5 envs: 5 agent
        # steps a call, which divides the 625 agent steps between evaluations
        _loop(run, 100_000, agent_steps_per_call=5)
    entries, refused = measured_entries([tmp_path])
    assert refused == {}
    (entry,) = entries
    assert entry["budget_env_steps"] == 100_000 and entry["agent"]["source"] == CODE
    evals = RunRecord(tmp_path / "fixed" / "cheetah-run" / "seed_0").evals()
    assert entry["scores"] == [{"seed": 0, "score": evals[-1]["mean_return"]}]
    (run_entry,) = entry["provenance"]["runs"]
    assert run_entry["origin"] == {"kind": "own_loop", "code": CODE, "settings": {"num_envs": 5}}
    assert run_entry["device"] == "an NVIDIA A100"
    board = merge_entries(empty_leaderboard(), entries)
    validate_data(board)
    (data,) = load_runs([tmp_path])
    assert data.agent == "fixed (own loop)" and data.milestone(100_000) == entry["mean"]


def test_an_own_loop_run_never_shares_a_row_with_the_harness_runs_of_its_name(tmp_path):
    with OwnLoop("state-sac", "cartpole-swingup", seed=0, root=tmp_path, budget_env_steps=1000) as run:
        _loop(run, 1000)
    harness_like = tmp_path / "state-sac" / "cartpole-swingup" / "seed_1"
    record = json.loads(
        (tmp_path / "state-sac" / "cartpole-swingup" / "seed_0" / "config.json").read_text()
    )
    record.pop("origin")
    harness_like.mkdir(parents=True)
    (harness_like / "config.json").write_text(json.dumps(record))
    for name in ("evals.json", "summary.json"):
        source = tmp_path / "state-sac" / "cartpole-swingup" / "seed_0" / name
        (harness_like / name).write_text(source.read_text())
    from pisac_bench.leaderboards import build

    keys = {
        build._row_key(RunRecord(p).config()) for p in (harness_like, harness_like.parent / "seed_0")
    }
    assert len(keys) == 2


def test_verify_refuses_a_record_it_did_not_train(tmp_path, capsys):
    with OwnLoop("fixed", "cartpole-swingup", root=tmp_path, budget_env_steps=1000) as run:
        _loop(run, 1000)
    assert main(["verify", str(tmp_path / "fixed" / "cartpole-swingup" / "seed_0")]) == 2
    err = capsys.readouterr().err
    assert "trained outside the harness (own loop" in err and CODE in err and "Traceback" not in err


def test_the_schedule_and_the_counters_are_checked(tmp_path):
    run = OwnLoop("fixed", "cartpole-swingup", root=tmp_path, budget_env_steps=2000)
    assert run.eval_points_env_steps == (0, 1000, 2000) and run.agent_steps_per_eval == 250
    with pytest.raises(ValueError, match="next evaluation point is 0"):
        run.evaluate(fixed_policy, env_steps=1000, agent_steps=250, updates=0)
    run.evaluate(fixed_policy, env_steps=0, agent_steps=0, updates=0)
    with pytest.raises(ValueError, match="N must divide 250 agent steps"):
        run.evaluate(fixed_policy, env_steps=1008, agent_steps=252, updates=0)
    with pytest.raises(ValueError, match="x action repeat 4 is not env_steps 1000"):
        run.evaluate(fixed_policy, env_steps=1000, agent_steps=1000, updates=0)
    run.evaluate(fixed_policy, env_steps=1000, agent_steps=250, updates=7)
    with pytest.raises(ValueError, match="updates went back from 7 to 3"):
        run.log_metrics({"loss": 1.0}, env_steps=1000, agent_steps=250, updates=3)
    with pytest.raises(ValueError, match="not finite"):
        run.log_metrics({"loss": float("nan")}, env_steps=1000, agent_steps=250, updates=8)
    with pytest.raises(ValueError, match="the next point, 2000, and the rest"):
        run.finish()
    assert RunRecord(run.run_dir).summary()["status"] == "running"
    run.fail("stopped by hand")
    assert RunRecord(run.run_dir).summary()["reason"] == "stopped by hand"
    with pytest.raises(RunRecordError, match="already holds a run record"):
        OwnLoop("fixed", "cartpole-swingup", root=tmp_path, budget_env_steps=2000)
    with pytest.raises(ValueError, match="give code="):
        OwnLoopRun("fixed", "cartpole-swingup", root=tmp_path / "x", code=" ", env_factory=make_fake_env)
    with pytest.raises(ValueError, match=r"'cheetah_run' \(did you mean 'cheetah-run'\?\)\. Own"):
        OwnLoopRun("fixed", "cheetah_run", root=tmp_path / "y", code="x", env_factory=make_fake_env)


def test_an_exception_in_the_loop_fails_the_record_with_its_reason(tmp_path):
    with pytest.raises(KeyError), OwnLoop("fixed", "cartpole-swingup", root=tmp_path) as run:
        run.evaluate(fixed_policy, env_steps=0, agent_steps=0, updates=0)
        raise KeyError("replay")
    record = RunRecord(run.run_dir)
    assert record.summary()["status"] == "failed"
    assert "the loop raised KeyError" in record.summary()["reason"]
    assert "KeyError" in (run.run_dir / "traceback.txt").read_text()
    assert len(record.evals()) == 1


def test_each_evaluation_reports_progress_as_train_does(tmp_path, capsys):
    with OwnLoop(
        "fixed", "cartpole-swingup", root=tmp_path, budget_env_steps=2000, progress="lines"
    ) as run:
        _loop(run, 2000)
    lines = capsys.readouterr().err.splitlines()
    returns = [e["mean_return"] for e in RunRecord(run.run_dir).evals()]
    assert lines == [
        f"fixed cartpole-swingup seed 0: {steps:,}/2,000 env steps ({share}%), eval return {mean:.1f}"
        for steps, share, mean in zip((0, 1000, 2000), (0, 50, 100), returns, strict=True)
    ]
    with OwnLoop(
        "fixed", "cartpole-swingup", root=tmp_path / "quiet", budget_env_steps=1000, progress="off"
    ) as run:
        _loop(run, 1000)
    assert capsys.readouterr().err == ""


def test_vectorised_envs_get_their_own_seeds(tmp_path):
    run = OwnLoop("fixed", "cartpole-swingup", root=tmp_path, budget_env_steps=1000)
    first_obs = [fn().reset()[0].tolist() for fn in run.env_fns(3)]
    assert len({tuple(o) for o in first_obs}) == 3
    assert run.make_env().reset()[0].tolist() == first_obs[0]
    run.fail("test")


@pytest.mark.slow
@pytest.mark.parametrize("vectorization", ["async", "sync"])
def test_the_documented_example_runs_with_gymnasium_vector_envs(tmp_path, vectorization):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    command = [
        sys.executable,
        str(ROOT / "docs" / "examples" / "own_loop.py"),
        "--env-steps",
        "2000",
        "--num-envs",
        "2",
        "--root",
        str(tmp_path),
        "--vectorization",
        vectorization,
    ]
    result = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    record = RunRecord(tmp_path / "random-search" / "cartpole-swingup" / "seed_0")
    assert record.summary()["status"] == "finished"
    assert [e["env_steps"] for e in record.evals()] == [0, 1000, 2000]
    assert len(record.evals()[0]["returns"]) == 10
