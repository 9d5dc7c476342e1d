"""scripts/sac_terms.py against hand-computed rows of a small run record, raw dm_control's action
spec for the entropy target, and its refusal of a folder without SAC's terms."""

import json
import math
from pathlib import Path

from dm_control import suite

from tests.scripts import load_script, run_script


def _script():
    return load_script("sac_terms")


def _window(updates: int, env_steps: int, critic: float, q1: float, alpha: float, entropy: float):
    return {
        "updates": updates, "agent_steps": env_steps // 4, "env_steps": env_steps,
        "loss/critic": critic, "train/q1": q1, "train/alpha": alpha, "train/entropy": entropy,
    }  # fmt: skip


def _run_dir(tmp_path: Path, agent_config: dict | None = None, name: str = "run") -> Path:
    run = tmp_path / name
    run.mkdir()
    config = {"agent": "sac", "task": "ball_in_cup-catch", "seed": 3, "agent_config": agent_config or {}}
    (run / "config.json").write_text(json.dumps({"config": config}))
    evals = [
        {"env_steps": s, "returns": [r, r], "mean_return": r}
        for s, r in ((0, 1.0), (1000, 2.0), (2000, 30.0))
    ]
    (run / "evals.json").write_text(json.dumps(evals))
    lines = [
        {"updates": 0, "pretrain_updates": 100, "env_steps": 1000, "loss/critic": 99.0},
        _window(100, 1200, 4.0, 20.0, 0.5, 1.5),
        _window(200, 1800, 9.0, 60.0, 0.25, -0.5),
        _window(300, 2200, 16.0, 80.0, 0.125, -1.25),
    ]
    (run / "metrics.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    return run


def test_rows_are_the_last_window_before_each_env_step_with_the_hand_computed_terms(tmp_path):
    module = _script()
    action_dims = suite.load("ball_in_cup", "catch").action_spec().shape[0]
    target = -action_dims / 2
    rows = module.rows(_run_dir(tmp_path), [500, 1000, 2000, 2200, 5000])
    # 500 and 1000: no training window yet; 5000: past the run's last window and evaluation.
    assert [row[1:4] for row in rows] == [["2000", "1800", "200"], ["2200", "2200", "300"]]
    assert rows[0][4] == "30.0" and rows[1][4] == "-"  # no evaluation at 2200 env steps
    assert rows[0][5:10] == ["9", "3.00", "60", f"{3 / 60:.3f}", "0.250"]
    assert rows[0][10] == f"{-0.5 - target:+.2f}"
    assert rows[1][5:8] == ["16", "4.00", "80"] and rows[1][8] == f"{math.sqrt(16) / 80:.3f}"
    own_target = module.rows(_run_dir(tmp_path, {"target_entropy": -2.0}, name="own"), [2000])
    assert own_target[0][10] == "+1.50"  # -0.5 against the run's own target of -2


def test_the_command_prints_a_markdown_table_and_refuses_a_run_without_the_terms(tmp_path):
    run = _run_dir(tmp_path)
    done = run_script("sac_terms", str(run), "--at", "2000")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("| run | env steps |") and len(lines) == 3
    assert lines[2].startswith("| sac ball_in_cup-catch seed 3 | 2000 | 1800 | 200 | 30.0 | 9 | 3.00 |")
    (run / "metrics.jsonl").write_text(
        json.dumps({"updates": 5, "env_steps": 100, "loss/critic": 1.0}) + "\n"
    )
    done = run_script("sac_terms", str(run))
    assert done.returncode == 2
    assert "has no training window with ['loss/critic', 'train/q1'" in done.stderr
    assert "Traceback" not in done.stderr


def test_the_scripts_doctests():
    import doctest

    result = doctest.testmod(_script())
    assert result.attempted == 3 and result.failed == 0
