"""``pisac-bench verify``: a rerun from scratch compared with the record, bit for bit."""

import dataclasses
import json
import shutil

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.report.verify import verify_run
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from tests.fakes import make_fake_env

CONFIG = RunConfig(
    agent="tests.agents.custom_agents:RandomStateAgent",
    task="cartpole-swingup",
    seed=5,
    budget_env_steps=3000,
    initial_collect_agent_steps=250,
    eval_episodes=2,
    checkpoint_every_env_steps=2000,
)
#: A learning agent, on the fake env: its evaluations depend on every update.
LEARNING = dataclasses.replace(
    CONFIG, agent="state-sac", updates_per_agent_step=1, agent_config={"batch_size": 16}
)


@pytest.fixture(scope="module")
def trained_record(tmp_path_factory):
    """A short seeded run on the real cartpole-swingup (seconds of physics), made once."""
    run_dir = tmp_path_factory.mktemp("verify") / "run"
    assert train(CONFIG, run_dir, progress=False)["status"] == "finished"
    return run_dir


@pytest.fixture
def record(trained_record, tmp_path):
    """A copy of the trained record that a test may alter."""
    return shutil.copytree(trained_record, tmp_path / "run")


def test_a_faithful_record_is_identical(record, capsys):
    assert main(["verify", str(record)]) == 0
    out = capsys.readouterr().out
    # The default depth is the record's checkpoint interval: evaluations at 0, 1000 and 2000.
    assert "to 2,000 env steps" in out and "identical: all 3 evaluations equal bit for bit" in out
    assert "torch threads: record" in out and "package versions: the record's" in out
    assert main(["verify", str(record), "--env-steps", "3000"]) == 0
    assert "identical: all 4 evaluations" in capsys.readouterr().out


def test_a_changed_return_is_reported_with_both_values(record, capsys):
    evals = json.loads((record / "evals.json").read_text())
    true_value = evals[2]["returns"][1]
    evals[2]["returns"][1] = true_value + 1e-9
    (record / "evals.json").write_text(json.dumps(evals))
    assert main(["verify", str(record)]) == 1
    out = capsys.readouterr().out
    assert "different: first at 2,000 env steps, episode 1" in out
    assert f"record {true_value + 1e-9!r}, rerun {true_value!r}" in out
    assert "2 evaluations before it are identical" in out


def test_other_package_versions_are_named(record, capsys):
    config = json.loads((record / "config.json").read_text())
    config["versions"]["mujoco"] = "3.0.0"
    config["torch_threads"] = 1
    (record / "config.json").write_text(json.dumps(config))
    result = verify_run(record, 1000)
    assert result.identical  # the same numbers: the record only claims another mujoco
    assert result.versions["mujoco"][0] == "3.0.0"
    assert main(["verify", str(record), "--env-steps", "1000"]) == 0
    out = capsys.readouterr().out
    assert "mujoco: record 3.0.0, " in out and " here" in out
    assert "torch threads: record 1, the same" in out


def test_the_cpu_is_named_and_blamed_only_where_it_differs(record, capsys):
    here = verify_run(record, 1000).cpu
    assert here[0] == here[1] and here[1].endswith(")")  # "<model name> (<torch's kernels>)"
    config = json.loads((record / "config.json").read_text())
    config["compute"] |= {"cpu": "Other CPU", "cpu_capability": "AVX512"}
    (record / "config.json").write_text(json.dumps(config))
    evals = json.loads((record / "evals.json").read_text())
    evals[1]["returns"][0] += 1.0
    (record / "evals.json").write_text(json.dumps(evals))
    assert main(["verify", str(record), "--env-steps", "1000"]) == 1
    out = capsys.readouterr().out
    assert f"cpu: record Other CPU (AVX512), {here[1]} here" in out
    assert "the CPU differs from the record's" in out
    del config["compute"]["cpu"]  # a record made before the CPU was recorded
    (record / "config.json").write_text(json.dumps(config))
    assert main(["verify", str(record), "--env-steps", "1000"]) == 1
    out = capsys.readouterr().out
    assert "cpu: record not recorded, " in out and "the CPU differs" not in out


@pytest.mark.parametrize(
    ("where", "key", "value", "said"),
    [
        ("top", "torch_threads", "two", "torch_threads must be an int >= 1, got 'two'"),
        ("config", "eval_episodes", 0, "eval_episodes must be an int >= 1, got 0"),
        (
            "config",
            "agent",
            None,
            "missing 1 required positional argument: 'agent'",
        ),
    ],
)
def test_a_config_it_cannot_rerun_is_named_before_anything_runs(record, capsys, where, key, value, said):
    config = json.loads((record / "config.json").read_text())
    target = config if where == "top" else config["config"]
    if value is None:
        del target[key]  # a required field gone
    else:
        target[key] = value
    (record / "config.json").write_text(json.dumps(config))
    assert main(["verify", str(record), "--env-steps", "1000"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"pisac-bench: error: {record / 'config.json'} holds a run config this pisac-bench"
    )
    assert said in err and "restore it from a copy, or verify it with the version that made it" in err


def test_a_damaged_evaluation_is_refused_before_the_rerun(record, capsys, monkeypatch):
    def no_rerun(*args, **kwargs):
        raise AssertionError("verify reran a record whose evaluations it cannot compare")

    monkeypatch.setattr("pisac_bench.harness.run.train.train", no_rerun)
    evals = json.loads((record / "evals.json").read_text())
    evals[1]["returns"][0] = "lost"
    (record / "evals.json").write_text(json.dumps(evals))
    assert main(["verify", str(record), "--env-steps", "1000"]) == 2
    assert "its entry 1 (the evaluation at 1000 env steps): episode 0's return is 'lost'" in (
        capsys.readouterr().err
    )


def test_on_the_fake_env_and_bad_input(tmp_path, capsys):
    run_dir = tmp_path / "fake"
    train(LEARNING, run_dir, progress=False, env_factory=make_fake_env)
    result = verify_run(run_dir, 3000, env_factory=make_fake_env)
    assert result.identical and result.compared == 4
    assert main(["verify", str(run_dir), "--env-steps", "4000"]) == 2
    assert "reached 3000 env steps; verify at most that many" in capsys.readouterr().err
    assert main(["verify", str(tmp_path / "nothing")]) == 2
    assert "holds no run record" in capsys.readouterr().err


def test_a_rerun_that_differs_gets_the_closeness_verdict_beside_the_bitwise_one():
    """Hand-computed: episode relative differences, the record's spread, and the verdict."""
    from pisac_bench.harness.report.verify import Verification, evaluation_closeness, format_verification

    recorded = [
        {"env_steps": 0, "returns": [2.0, 2.0], "mean_return": 2.0},
        {"env_steps": 1000, "returns": [100.0, 300.0], "mean_return": 200.0},
    ]
    close = [
        {"env_steps": 0, "returns": [2.0001, 2.0], "mean_return": 2.00005},
        {"env_steps": 1000, "returns": [150.0, 290.0], "mean_return": 220.0},
    ]
    closeness = evaluation_closeness(recorded, close)
    assert closeness == [
        {"env_steps": 0, "max_rel_diff": pytest.approx(5e-5), "within_spread": False},
        {"env_steps": 1000, "max_rel_diff": pytest.approx(0.5), "within_spread": True},
    ]
    difference = {"env_steps": 0, "episode": 0, "recorded": 2.0, "rerun": 2.0001,
                  "recorded_mean": 2.0, "rerun_mean": 2.00005}  # fmt: skip
    result = Verification("run", 1000, 1, difference, closeness=closeness)
    assert result.numerically_close
    text = format_verification(result)
    assert "different: first at 0 env steps" in text
    assert "numerically close: the largest relative difference of an episode's return is 0.5" in text
    assert "within the record's episode spread at 1 of 2 evaluations" in text
    far = [{"env_steps": 1000, "returns": [400.0, 290.0], "mean_return": 345.0}]
    result.closeness = evaluation_closeness(recorded, far)
    assert not result.numerically_close
    assert "not numerically close" in format_verification(result)
