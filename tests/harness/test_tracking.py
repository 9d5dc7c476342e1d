"""metric_tracking against hand-computed values, and the track command on two fake runs."""

import math

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.report.tracking import metric_tracking
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from tests.fakes import make_fake_env


def _line(pretrain, updates, **metrics):
    return {
        "pretrain_updates": pretrain,
        "updates": updates,
        "agent_steps": 0,
        "env_steps": 1000 + updates,
        **metrics,
    }


def test_windows_are_matched_by_both_counters_and_compared_by_hand():
    a = [
        _line(100, 0, loss=1.0),
        _line(200, 0, loss=2.0),
        _line(200, 100, loss=4.0, q=1.0),
        _line(200, 200, loss=5.0),
    ]
    b = [
        _line(100, 0, loss=1.5),
        _line(200, 0, loss=1.0),
        _line(200, 100, loss=4.0, q=2.0),
        _line(200, 300, loss=9.0),
    ]
    loss, q = metric_tracking(a, b)
    # loss: windows (100,0), (200,0), (200,100); |a-b| = 0.5, 1.0, 0.0; mean|a| = 7/3.
    assert (loss.metric, loss.windows) == ("loss", 3)
    assert loss.mean_a == pytest.approx(7 / 3) and loss.mean_b == pytest.approx(6.5 / 3)
    assert loss.max_abs_diff == 1.0 and loss.relative_diff == pytest.approx(0.5 / (7 / 3))
    # r of (1, 2, 4) against (1.5, 1, 4), by hand: means 7/3 and 6.5/3.
    da, db = [x - 7 / 3 for x in (1, 2, 4)], [y - 6.5 / 3 for y in (1.5, 1, 4)]
    r = sum(x * y for x, y in zip(da, db, strict=True)) / math.sqrt(
        sum(x * x for x in da) * sum(y * y for y in db)
    )
    assert loss.correlation == pytest.approx(r)
    assert (q.windows, q.max_abs_diff, q.correlation) == (1, 1.0, None)


def test_the_env_step_limit_and_no_common_window():
    a = [_line(0, u, loss=float(u)) for u in (100, 200, 300)]
    (row,) = metric_tracking(a, a, up_to_env_steps=1200)
    assert row.windows == 2 and row.max_abs_diff == 0.0 and row.correlation is None
    with pytest.raises(ValueError, match="no metrics window in common"):
        metric_tracking(a, [_line(0, 150, loss=1.0)])


def test_track_compares_two_runs(tmp_path, capsys):
    config = RunConfig(
        "state-sac",
        "cartpole-swingup",
        budget_env_steps=1000,
        initial_collect_agent_steps=100,
        eval_every_env_steps=1000,
        eval_episodes=1,
        eval_workers=0,
        metrics_every_updates=50,
        agent_config={"batch_size": 16},
        device="cpu",
        torch_threads=1,
    )
    for name in ("a", "b"):
        train(config, tmp_path / name, progress=False, env_factory=make_fake_env)
    assert main(["track", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    # The same seed and settings: every metric identical, r = 1 (150 agent steps of 2 updates: 6
    # windows of 50).
    (row,) = [line for line in out.splitlines() if line.startswith("| loss/critic |")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "6" and cells[2] == cells[3] and cells[4:] == ["0", "0", "1.000"], row
    assert "| 1000 |" in out
    assert main(["track", str(tmp_path / "a"), str(tmp_path / "none")]) == 2
    (tmp_path / "b" / "evals.json").write_text("[1,")  # damaged: refused before any table
    assert main(["track", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and f"{tmp_path / 'b' / 'evals.json'} is damaged" in err
    (tmp_path / "a" / "metrics.jsonl").write_text("")  # a run stopped before its first window
    assert main(["track", str(tmp_path / "a"), str(tmp_path / "b")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and f"{tmp_path / 'a'} has no training metrics (metrics.jsonl is missing" in err
