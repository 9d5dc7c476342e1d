"""Agents written outside the package, loaded by module:Class and driven through the contract."""

import subprocess
import sys
from pathlib import Path

import pytest

from pisac_bench.agents import AgentError, resolve_agent_class
from pisac_bench.cli import main
from pisac_bench.harness.run.check_agent import check_agent
from tests.fakes import make_fake_env

M = "tests.agents.custom_agents"
ROOT = Path(__file__).resolve().parents[2]


def test_module_class_agent_is_driven_through_the_contract():
    report = check_agent(
        f"{M}:RandomStateAgent", "cartpole-swingup", random_agent_steps=10, agent_steps=4
    )
    assert report.updates == 4 and report.last_metrics == {"train/updates": 4.0}
    cls = resolve_agent_class(f"{M}:RandomStateAgent")
    assert cls.window_agent_steps == 3


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        ("WrongShapeAgent", r"action of shape \(3,\); the task's actions are \(1,\)"),
        ("NaNActionAgent", "non-finite action"),
        ("RaisingAgent", "update raised KeyError: \"no such tensor 'next_obs'\""),
        ("NaNLossAgent", "non-finite metrics {'loss/critic': nan}"),
        ("UnsaveableStateAgent", "checkpoint cannot hold: it cannot be written .AttributeError"),
        ("GeneratorStateAgent", "checkpoint cannot hold: it cannot be read back .UnpicklingError"),
        ("RaisingStateAgent", "state_dict raised KeyError: 'actor'"),
        ("ListStateAgent", "state_dict returned list, not a dict"),
    ],
)
def test_broken_agents_get_clear_errors(cls, message):
    with pytest.raises(AgentError, match=message):
        check_agent(f"{M}:{cls}", random_agent_steps=10, agent_steps=2, env_factory=make_fake_env)


def test_check_agent_calls_the_constructor_as_train_does():
    """Only the documented arguments: the spaces, seed, a device name (never None), the options."""
    report = check_agent(f"{M}:StrictConstructorAgent", env_factory=make_fake_env)
    assert report.device == "cpu" and report.updates == 5
    report = check_agent(
        f"{M}:RandomStateAgent", agent_config={"batch_size": 3}, env_factory=make_fake_env
    )
    assert report.updates == 5
    with pytest.raises(ValueError, match="refused its options"):
        check_agent(f"{M}:StrictConstructorAgent", agent_config={"batch_size": 3})


@pytest.mark.parametrize(
    ("name", "error", "message"),
    [
        ("tests.agents.no_such_module:Agent", ValueError, "cannot import module"),
        (f"{M}:NoSuchClass", ValueError, "has no attribute 'NoSuchClass'"),
        (f"{M}:not_a_class", TypeError, "is not a class"),
        (f"{M}:MissingMethods", TypeError, "lacks update, state_dict, load_state_dict"),
        (f"{M}:Abstract", TypeError, "leaves abstract methods"),
        ("pi-sac", ValueError, "did you mean 'pisac'"),
        (":Foo", ValueError, "must be 'package.module:Class'"),
    ],
)
def test_bad_agent_names(name, error, message):
    with pytest.raises(error, match=message):
        resolve_agent_class(name)


def test_an_agent_module_that_raises_on_import_is_an_agent_error_naming_where(
    tmp_path, monkeypatch, capsys
):
    (tmp_path / "raising_agent_module.py").write_text("x = 1\nraise RuntimeError('boom at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "raising_agent_module:Agent"
    with pytest.raises(AgentError) as broken:
        resolve_agent_class(name)
    where = f"{tmp_path / 'raising_agent_module.py'}:2"
    assert f"raised RuntimeError: boom at import (at {where})" in str(broken.value)
    assert (
        main(["train", "--agent", name, "--task", "cartpole-swingup", "--root", str(tmp_path / "r")])
        == 3
    )
    assert (
        main(
            [
                "sweep",
                "--agents",
                "state-sac",
                name,
                "--tasks",
                "cartpole-swingup",
                "--seeds",
                "0",
                "--root",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )  # refused before state-sac's run starts
    err = capsys.readouterr().err
    assert err.count("boom at import") == 2 and "Traceback" not in err
    assert "pisac-bench: agent error: importing module 'raising_agent_module'" in err
    assert not (tmp_path / "r").exists()


def test_cli_check_agent_exit_codes(capsys):
    assert main(["check-agent", f"{M}:RandomStateAgent", "--random-agent-steps", "10"]) == 0
    assert "passed on cartpole-swingup" in capsys.readouterr().out
    assert main(["check-agent", f"{M}:NaNActionAgent", "--random-agent-steps", "10"]) == 3
    assert "non-finite action" in capsys.readouterr().err
    assert main(["check-agent", "nonsense"]) == 2


def test_cli_check_agent_takes_torch_threads(capsys):
    from tests.agents.custom_agents import ThreadCountingAgent

    for threads in (2, 1):
        ThreadCountingAgent.seen = {}
        agent = f"{M}:ThreadCountingAgent"
        command = ["check-agent", agent, "--random-agent-steps", "10", "--torch-threads", str(threads)]
        assert main(command) == 0
        assert ThreadCountingAgent.seen["explore"] == {threads}
    assert "run context: bound" in capsys.readouterr().out
    assert main(["check-agent", f"{M}:RandomStateAgent", "--torch-threads", "0"]) == 2
    assert "--torch-threads must be" in capsys.readouterr().err


def test_documented_example_agent_runs():
    """The example in docs/agents.md, run exactly as the docs say."""
    env = {"PYTHONPATH": str(ROOT / "docs" / "examples")}
    command = [
        sys.executable,
        "-m",
        "pisac_bench.cli",
        "check-agent",
        "ddpg_agent:DDPGAgent",
        "--task",
        "cartpole-swingup",
    ]
    result = subprocess.run(
        command, capture_output=True, text=True, cwd=ROOT, env={**_base_env(), **env}
    )
    assert result.returncode == 0, result.stderr
    assert "agent ddpg_agent:DDPGAgent passed" in result.stdout
    assert "loss/critic" in result.stdout


def _base_env():
    import os

    return dict(os.environ)


@pytest.mark.parametrize("name", ["state-sac", "sac", "pisac"])
def test_reference_agents_pass_the_check(name):
    report = check_agent(
        name, "cartpole-swingup", random_agent_steps=12, agent_steps=2, agent_config={"batch_size": 8}
    )
    assert report.updates == 2
    assert "loss/critic" in report.last_metrics
    if name == "pisac":
        assert "ceb/I_YZ_y0_nats" in report.last_metrics


@pytest.mark.slow
def test_the_stable_baselines3_example_trains_and_resumes_exactly(tmp_path, monkeypatch):
    """docs/examples/sb3_sac_agent.py: passes check-agent, trains, and a run stopped at its
    wall-time limit and resumed gives the uninterrupted run's evaluations (its state_dict is whole)."""
    pytest.importorskip("stable_baselines3", reason="the SB3 example needs stable-baselines3")
    from pisac_bench.harness.run.config import RunConfig
    from pisac_bench.harness.run.train import train

    monkeypatch.syspath_prepend(str(ROOT / "docs" / "examples"))
    agent = "sb3_sac_agent:SB3SACAgent"
    assert check_agent(agent, device="cpu").updates == 5
    config = RunConfig(
        agent=agent, task="cartpole-swingup", budget_env_steps=3000, device="cpu",
        initial_collect_agent_steps=250, eval_episodes=2, agent_config={"batch_size": 64},
    )  # fmt: skip
    whole = train(config, tmp_path / "whole", progress=False, env_factory=make_fake_env)
    assert whole["status"] == "finished" and whole["updates"] == (750 - 250) * 2
    import dataclasses

    cut = dataclasses.replace(config, max_wall_s=1e-3)
    assert train(cut, tmp_path / "cut", progress=False, env_factory=make_fake_env)["env_steps"] == 1000
    resumed = train(config, tmp_path / "cut", progress=False, env_factory=make_fake_env)
    assert resumed["agent_state_sha256"] == whole["agent_state_sha256"]
