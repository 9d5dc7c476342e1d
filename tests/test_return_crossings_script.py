"""scripts/return_crossings.py against hand-computed crossings: a committed run record (its
evaluations carry their updates) and a small long CSV whose updates follow its training rule."""

import subprocess

from tests.scripts import load_script, run_script


def _run(*args: str) -> subprocess.CompletedProcess:
    return run_script("return_crossings", *args)


def test_a_records_crossing_and_the_point_before_it():
    done = _run("--return", "700", "results/pixels-cpu/pisac/cartpole-swingup/seed_0")
    assert done.returncode == 0, done.stderr
    # evals.json: 36k env steps 612.6 (16000 updates), 37k 702.7 (16500 updates)
    assert (
        "| 37,000 env steps, 16,500 updates (702.7) | 36,000 env steps, 16,000 updates (612.6) |"
        in done.stdout
    )


def test_a_csvs_updates_follow_its_training_rule(tmp_path):
    rows = ["step,episode_reward,env,seed"]
    rows += ["0,10,cartpole,1", "40000,650,cartpole,1", "40000,770,cartpole,1", "80000,720,cartpole,1"]
    rows += ["0,10,cartpole,2", "40000,699,cartpole,2", "80000,100,other,2"]
    curves = tmp_path / "curves.csv"
    curves.write_text("\n".join(rows) + "\n")
    done = _run(
        "--return", "700", "--curves", str(curves), "--name", "ref", "--where", "env=cartpole",
        "--action-repeat", "2", "--seed-agent-steps", "2000", "--updates-per-agent-step", "0.5",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    # seed 1 at 40k: mean of 650 and 770 = 710; updates (40000 / 2 - 2000) * 0.5 = 9000
    assert (
        "| ref | 1 | 40,000 env steps, 9,000 updates (710.0) | 0 env steps, 0 updates (10.0) |"
        in done.stdout
    )
    # seed 2 never reaches 700 (its 80k row is another env's)
    assert "| ref | 2 | - | 40,000 env steps, 9,000 updates (699.0) |" in done.stdout


def test_a_directory_without_evaluations_is_refused(tmp_path):
    done = _run("--return", "700", str(tmp_path))
    assert done.returncode == 2 and "no evals.json" in done.stderr and "Traceback" not in done.stderr


def test_the_scripts_doctests():
    import doctest

    result = doctest.testmod(load_script("return_crossings"))
    assert result.attempted >= 4 and result.failed == 0
