"""Task transfer (``--init-representation``): a run on the frozen representation of another run.

The runs are short Representation PI-SAC runs on the fake pixel env of tests/fakes.py under the
representation protocol (action repeat 2): cartpole-balance as the source, cartpole-swingup as the
target, as in the paper's transfer experiment.
"""

import json
import re
import shutil

import numpy as np
import pytest
import torch

from pisac_bench.agents import make_agent
from pisac_bench.cli import main
from pisac_bench.harness.run.checkpoint import load_checkpoint, save_checkpoint, state_sha256
from pisac_bench.harness.run.train import train
from tests.fakes import make_fake_env, short_representation_run

FROZEN = ["encoder", "target_encoder", "forward_head", "critic_forward_head", "target_critic_head"]


def _config(task, **changes):
    return short_representation_run("pisac-rep-both", task, **changes)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("source") / "balance"
    summary = train(_config("cartpole-balance"), run_dir, progress=False, env_factory=make_fake_env)
    assert summary["status"] == "finished"
    return run_dir


@pytest.fixture(scope="module")
def target(source, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("target") / "swingup"
    config = _config("cartpole-swingup", init_representation=str(source))
    assert train(config, run_dir, progress=False, env_factory=make_fake_env)["status"] == "finished"
    return run_dir


def _agent_state(run_dir):
    state, _ = load_checkpoint(run_dir / "checkpoint")
    return state


def test_the_frozen_representation_is_the_sources_after_training(source, target):
    src, got = _agent_state(source)["agent"], _agent_state(target)["agent"]
    for name, origin in zip(
        FROZEN,
        ["encoder", "encoder", "forward_head", "critic_forward_head", "critic_forward_head"],
        strict=True,
    ):
        for key, value in src[origin].items():
            assert torch.equal(got[name][key], value), (name, key)
    assert _agent_state(target)["loop"]["updates"] == 10
    # The actor and critics trained: they are not the untrained agent's of the same seed.
    fresh = make_agent(
        "pisac-rep-both", *_spaces(), seed=0, device="cpu", frozen_representation=True
    ).state_dict()
    trained = got["sac"]
    assert any(not torch.equal(trained[k], fresh["sac"][k]) for k in trained if k.startswith("actor."))


def _spaces():
    env = make_fake_env("cartpole-swingup", obs="pixels", protocol="representation")
    return env.observation_space, env.action_space


def test_the_record_names_the_source_and_the_frozen_parts(source, target):
    saved = json.loads((target / "config.json").read_text())
    record = saved["init_representation"]
    assert record["run_dir"] == str(source) and record["agent"] == "pisac-rep-both"
    assert record["task"] == "cartpole-balance" and record["seed"] == 0 and record["env_steps"] == 1000
    assert record["frozen"] == FROZEN
    assert record["agent_state_sha256"] == state_sha256(_agent_state(source)["agent"])
    assert record["protocol"]["name"] == "representation"
    assert saved["identity"]["init_representation"] == str(source)
    assert saved["config"]["agent_config"] == {"batch_size": 4}  # as given; frozen is implied


@pytest.mark.slow  # 500 more pixel updates: about 20 s
def test_a_resumed_transfer_run_needs_its_own_checkpoint_only(source, target, tmp_path):
    moved_source, run_dir = tmp_path / "gone", tmp_path / "swingup"
    shutil.copytree(target, run_dir)
    record_before = json.loads((run_dir / "config.json").read_text())["init_representation"]
    shutil.move(source / "checkpoint", moved_source)
    try:
        config = _config("cartpole-swingup", init_representation=str(source), budget_env_steps=2000)
        summary = train(config, run_dir, progress=False, env_factory=make_fake_env)
    finally:
        shutil.move(moved_source, source / "checkpoint")
    assert summary["status"] == "finished" and summary["env_steps"] == 2000
    assert json.loads((run_dir / "config.json").read_text())["init_representation"] == record_before
    state = _agent_state(run_dir)["agent"]
    for key, value in _agent_state(source)["agent"]["encoder"].items():
        assert torch.equal(state["encoder"][key], value)


def _train_cli(tmp_path, source, *extra, agent="pisac-rep-both"):
    return main(
        [
            "train",
            "--agent",
            agent,
            "--task",
            "cartpole-swingup",
            "--protocol",
            "representation",
            "--init-representation",
            str(source),
            "--device",
            "cpu",
            "--eval-workers",
            "0",
            "--root",
            str(tmp_path / "runs"),
            *extra,
        ]
    )


def _fake_source(tmp_path, agent="pisac-rep-both", task="cartpole-balance", state=None):
    run_dir = tmp_path / "fake_source"
    run_dir.mkdir()
    (run_dir / "config.json").write_text(
        json.dumps({"config": {"agent": agent, "task": task, "seed": 0}})
    )
    if state is not None:
        save_checkpoint(
            run_dir / "checkpoint", {"agent": state, "loop": {"env_steps": 1000}}, np.zeros(1)
        )
    return run_dir


@pytest.mark.parametrize(
    ("source_kind", "message"),
    [
        ("missing", "no run record there"),
        ("sac", "its agent sac has no representation of the observation alone"),
        ("walker", r"transfer needs a task of the same domain \(walker-\*\)"),
        ("no_checkpoint", "the source has no checkpoint"),
        ("other_sizes", r"forward_head\.net\.4\.weight: source \(40, 128\), here \(50, 128\)"),
    ],
)
def test_a_bad_source_is_refused_before_anything_is_written(tmp_path, capsys, source_kind, message):
    if source_kind == "missing":
        source = tmp_path / "nothing"
    elif source_kind == "sac":
        source = _fake_source(tmp_path, agent="sac")
    elif source_kind == "walker":
        source = _fake_source(tmp_path, task="walker-walk")
    elif source_kind == "no_checkpoint":
        source = _fake_source(tmp_path)
    else:
        other = make_agent("pisac-rep-both", *_spaces(), device="cpu", z_dim=40)
        source = _fake_source(tmp_path, state=other.state_dict())
    # The env is the real one (cartpole-swingup renders nothing before the checks).
    assert _train_cli(tmp_path, source) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert "Traceback" not in err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("*.json"))


def test_a_target_that_cannot_load_a_representation_is_refused(tmp_path, capsys, source):
    assert _train_cli(tmp_path, source, agent="sac") == 2
    assert "agent sac cannot start from a frozen representation" in capsys.readouterr().err


def test_frozen_false_beside_a_source_is_refused(tmp_path, capsys, source):
    assert _train_cli(tmp_path, source, "--agent-config", "frozen_representation=false") == 2
    assert "drop frozen_representation=false" in capsys.readouterr().err


def test_leaderboard_entries_of_transfer_runs_name_the_source(source, target, tmp_path):
    # The target's record, as a finished on-protocol run at 100k: the leaderboard reads only records.
    run_dir = tmp_path / "runs" / "swingup"
    shutil.copytree(target, run_dir, ignore=shutil.ignore_patterns("checkpoint"))
    config = json.loads((run_dir / "config.json").read_text())
    config["off_protocol_reasons"] = []
    config["resolved"]["eval_episodes"] = 10
    (run_dir / "config.json").write_text(json.dumps(config))
    summary = json.loads((run_dir / "summary.json").read_text())
    summary.update(status="finished", milestones={"100000": 321.0})
    (run_dir / "summary.json").write_text(json.dumps(summary))
    evals = json.loads((run_dir / "evals.json").read_text())
    evals.append({"env_steps": 100_000, "returns": [321.0], "mean_return": 321.0, "milestone": True})
    (run_dir / "evals.json").write_text(json.dumps(evals))
    board = tmp_path / "transfer.json"
    assert (
        main(["leaderboard", "build", str(run_dir), "-o", str(board), "--protocol", "representation"])
        == 0
    )
    (entry,) = json.loads(board.read_text())["entries"]
    assert entry["agent"]["config"] == {"batch_size": 4}
    assert entry["agent"]["init_representation"] == {
        "agent": "pisac-rep-both",
        "task": "cartpole-balance",
        "agent_config": {"batch_size": 4},
        "frozen": FROZEN,
    }
    (run,) = entry["provenance"]["runs"]
    assert run["init_representation"] == {
        "run_dir": str(source),
        "seed": 0,
        "env_steps": 1000,
        "agent_state_sha256": state_sha256(_agent_state(source)["agent"]),
    }
    assert main(["leaderboard", "validate", str(board)]) == 0


def test_the_report_keeps_a_transfer_run_apart_from_its_agents_other_runs(source, target):
    from pisac_bench.harness.report.runs import load_runs
    from pisac_bench.harness.report.tables import milestone_rows

    runs = load_runs([source, target])
    labels = sorted(r.agent for r in runs)
    assert labels == [
        "pisac-rep-both",
        "pisac-rep-both on pisac-rep-both's cartpole-balance representation (frozen)",
    ]
    assert len(milestone_rows(runs)) == 2
