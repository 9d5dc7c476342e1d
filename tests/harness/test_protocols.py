"""Runs under a protocol variant: resolved settings, records, identity, and leaderboards of their own."""

import json

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.run.config import RunConfig, resolve_run
from pisac_bench.harness.run.train import train
from pisac_bench.tasks import protocol_hash
from tests.fakes import make_fake_env, short_representation_run

AGENT = "tests.agents.custom_agents:RandomStateAgent"


def test_resolve_run_takes_the_variants_values():
    config = RunConfig("pisac", "cartpole-swingup", protocol="representation")
    run = resolve_run(config, "pixels", (), 2, 0)
    assert (run.initial_collect_agent_steps, run.pretrain_updates, run.off_protocol_reasons) == (
        1000,
        0,
        (),
    )
    # The variant's collection holds outside the table too; the task's other settings must be given.
    off = resolve_run(
        RunConfig(
            "pisac",
            "cartpole-balance",
            protocol="representation",
            updates_per_agent_step=2,
            eval_every_env_steps=1000,
        ),
        "pixels",
        ("task cartpole-balance is not a benchmark task",),
        2,
        0,
    )
    assert off.initial_collect_agent_steps == 1000


def test_identity_keeps_older_records_and_names_a_variant():
    assert "protocol" not in RunConfig("sac", "cartpole-swingup").identity()
    assert "init_representation" not in RunConfig("sac", "cartpole-swingup").identity()
    assert (
        RunConfig("sac", "cartpole-swingup", protocol="representation").identity()["protocol"]
        == "representation"
    )


def test_a_pisac_agent_asks_no_pretraining_under_the_variant(tmp_path):
    config = short_representation_run("pisac-rep-both", "cartpole-swingup")
    summary = train(config, tmp_path / "run", progress=False, env_factory=make_fake_env)
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["protocol"] == {
        "version": "1.0",
        "hash": protocol_hash("representation"),
        "name": "representation",
    }
    assert saved["resolved"]["action_repeat"] == 2 and saved["resolved"]["pretrain_updates"] == 0
    assert saved["identity"]["protocol"] == "representation"
    assert summary["status"] == "finished" and summary["updates"] == 10


@pytest.fixture(scope="module")
def variant_runs(tmp_path_factory):
    """A finished 100k run of a random agent under the representation protocol (fake env; about
    30 s, so the test that builds from it is behind the slow marker)."""
    root = tmp_path_factory.mktemp("variant")
    for seed in (0,):
        config = RunConfig(
            AGENT, "cartpole-swingup", seed=seed, protocol="representation", torch_threads=1
        )
        assert (
            train(config, root / f"seed_{seed}", progress=False, env_factory=make_fake_env)["status"]
            == "finished"
        )
    return root


@pytest.mark.slow
def test_a_variants_runs_build_only_a_leaderboard_of_their_own(variant_runs, tmp_path, capsys):
    main_board = tmp_path / "main.json"
    assert main(["leaderboard", "build", str(variant_runs), "-o", str(main_board)]) == 2
    err = capsys.readouterr().err
    assert "is not this leaderboard's pisac" in err and "--protocol representation" in err
    assert not main_board.exists()

    board = tmp_path / "representation.json"
    assert (
        main(
            ["leaderboard", "build", str(variant_runs), "-o", str(board), "--protocol", "representation"]
        )
        == 0
    )
    data = json.loads(board.read_text())
    assert data["protocol"]["name"] == "representation"
    (entry,) = data["entries"]
    assert (
        entry["provenance"]["protocol_hash"]
        == protocol_hash("representation")
        == data["protocol"]["hash"]
    )
    assert entry["evaluation"]["action_repeat"] == 2 and entry["n_seeds"] == 1
    assert main(["leaderboard", "validate", str(board)]) == 0
    before = board.read_bytes()
    # A file keeps its protocol: building into it under another is refused, and nothing changes.
    assert (
        main(["leaderboard", "build", str(variant_runs), "-o", str(board), "--protocol", "pisac"]) == 2
    )
    assert "a leaderboard of protocol representation, not pisac" in capsys.readouterr().err
    assert board.read_bytes() == before


def test_an_unknown_protocol_is_refused(tmp_path, capsys):
    assert (
        main(
            [
                "train",
                "--agent",
                "sac",
                "--task",
                "cartpole-swingup",
                "--protocol",
                "dreamer",
                "--root",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "unknown protocol 'dreamer'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_the_report_names_the_variant_and_its_baselines(tmp_path):
    from pisac_bench.harness.evaluation.baselines import random_policy_returns
    from pisac_bench.harness.report.curves import plot_learning_curves
    from pisac_bench.harness.report.runs import load_runs
    from pisac_bench.harness.report.tables import format_report

    config = RunConfig(
        AGENT,
        "cartpole-swingup",
        protocol="representation",
        budget_env_steps=3000,
        eval_every_env_steps=1000,
        eval_episodes=1,
    )
    train(config, tmp_path / "variant", progress=False, env_factory=make_fake_env)
    main_config = RunConfig(
        AGENT, "cartpole-swingup", budget_env_steps=9000, eval_every_env_steps=1000, eval_episodes=1
    )
    train(main_config, tmp_path / "main", progress=False, env_factory=make_fake_env)
    runs = load_runs([tmp_path])
    label = "cartpole-swingup (representation protocol)"
    assert sorted(r.task_label for r in runs) == ["cartpole-swingup", label]
    text = format_report(runs, {label: [1.0], "cartpole-swingup": [2.0]})
    (variant_row,) = [line for line in text.splitlines() if label in line]
    (main_row,) = [line for line in text.splitlines() if "| cartpole-swingup |" in line]
    # The variant has no Table 1 score; the main protocol's row keeps the paper's 816 ± 72.
    assert (
        variant_row.endswith("| - | - | 1 |") and "816 ± 72" in main_row and main_row.endswith("| 2 |")
    )
    names = sorted(p.name for p in plot_learning_curves(runs, tmp_path / "plots"))
    assert names == ["cartpole-swingup-representation.png", "cartpole-swingup.png"]
    # The variant's random policy acts at action repeat 2: other returns than at the main protocol's 4.
    assert random_policy_returns(
        "cartpole-swingup", 1, protocol="representation"
    ) != random_policy_returns("cartpole-swingup", 1)
