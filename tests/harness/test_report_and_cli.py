"""``pisac-bench train``, ``sweep`` and ``report`` as a user runs them."""

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pisac_bench.cli import main
from pisac_bench.harness.evaluation.baselines import random_policy_returns
from pisac_bench.harness.report.curves import learning_curve_figure, plot_learning_curves
from pisac_bench.harness.report.references import ReferenceScore
from pisac_bench.harness.report.runs import load_runs
from pisac_bench.harness.report.tables import format_report, milestone_rows
from pisac_bench.harness.run import setup
from tests.fakes import make_fake_env

ROOT = Path(__file__).resolve().parents[2]
AGENT = "tests.agents.custom_agents:RandomStateAgent"
FAST = [
    "--env-steps", "100k", "--initial-collect-agent-steps", "24990", "--eval-every-env-steps", "50000",
    "--eval-episodes", "2", "--progress", "off",
]  # fmt: skip


SWEEP = ["sweep", "--agents", AGENT, "--tasks", "cartpole-swingup", "--seeds", "0", "1"]


@pytest.fixture(scope="module")
def sweep_root(tmp_path_factory):
    """Seed 0 trained by ``train``, then a ``sweep`` of seeds 0 and 1 (which skips seed 0 as
    finished, trains seed 1 and ends with the report); the root and the sweep's stdout.

    The commands as a user runs them, on the fake envs (the harness's default env factory
    replaced in this process, where the sweep's one worker trains); the report's random-policy
    baseline is measured on the real env.
    """
    root = tmp_path_factory.mktemp("runs")
    train = ["train", "--agent", AGENT, "--task", "cartpole-swingup", "--seed", "0"]
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(setup, "default_env_factory", lambda: make_fake_env)
        assert main([*train, "--root", str(root), *FAST]) == 0
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main([*SWEEP, "--root", str(root), *FAST[:-2]]) == 0
    return root, out.getvalue()


@pytest.fixture(scope="module")
def runs_root(sweep_root):
    return sweep_root[0]


def test_train_writes_the_default_run_dir(runs_root, capsys):
    run_dir = runs_root / "tests.agents.custom_agents_RandomStateAgent" / "cartpole-swingup" / "seed_0"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "finished" and set(summary["milestones"]) == {"100000"}


def test_report_table_and_curves(runs_root, tmp_path):
    runs = load_runs([runs_root])
    (row,) = milestone_rows(runs)
    cell = row["100000"]
    assert cell["n"] == 2 and set(cell["scores"]) == {0, 1}
    assert cell["std"] == pytest.approx(np.std(list(cell["scores"].values()), ddof=1))
    text = format_report(runs)
    assert "| cartpole-swingup |" in text and "816 ± 72" in text and "(n=2)" in text
    away = (cell["mean"] - 816) / 72  # the paper's PI-SAC at 100k env steps, in its std
    assert f"816 ± 72 ({away:+.2f} std)" in text
    assert "(off-protocol)" in text  # 2 evaluation episodes, not 10
    (png,) = plot_learning_curves(runs, tmp_path)
    assert png.name == "cartpole-swingup.png" and png.stat().st_size > 10_000
    plain = png.read_bytes()
    (png,) = plot_learning_curves(runs, tmp_path, {"cartpole-swingup": [300.0, 320.0]})
    assert png.read_bytes() != plain  # the random policy's line is drawn
    assert "| 310 ± 14 (2 episodes) |" in format_report(runs, {"cartpole-swingup": [300.0, 320.0]})


def test_curves_keep_the_legend_and_the_reported_scores_apart(runs_root):
    import matplotlib.pyplot as plt

    runs = load_runs([runs_root])
    references = [
        ReferenceScore("DrQ", 100_000, 759.0, 92.0, "pisac-paper"),
        ReferenceScore("DrQ", 100_000, 773.0, 72.0, "drq-dreamer-bench", 2),
        ReferenceScore("DrQ-v2", 100_000, 626.0, 268.0, "drqv2-curves", 2),
        ReferenceScore("DrQ-v2", 500_000, 846.0, 18.0, "drqv2-curves", 2),  # curves stop at 100k
    ]
    fig = learning_curve_figure(
        "cartpole-swingup",
        {runs[0].agent: runs},
        {"cartpole-swingup": [300.0]},
        {"cartpole-swingup": references},
    )
    try:
        (ax,) = fig.axes
        fig.canvas.draw()
        assert ax.get_legend().get_window_extent().y1 <= ax.get_window_extent().y0  # below the axes
        x = {c.get_label(): float(c.lines[0].get_xdata()[0]) for c in ax.containers}
        assert x == {
            "paper PI-SAC": 100_000.0,
            "DrQ (pisac-paper): reported at 100k": 98_500.0,  # 1.5% of the 100k x range apart
            "DrQ (drq-dreamer-bench; action repeat 2): reported at 100k": 101_500.0,
            "DrQ-v2 (drqv2-curves; action repeat 2): reported at 100k": 97_000.0,
        }
        assert len(ax.get_legend().get_texts()) == 6  # the curve, the random policy and the four above
    finally:
        plt.close(fig)


def test_report_cli(runs_root, tmp_path, capsys):
    assert main(["report", str(runs_root), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "paper PI-SAC 100k" in out and (tmp_path / "report.md").exists()
    assert (tmp_path / "cartpole-swingup.png").exists()
    # The random policy's baseline column: 10 measured episodes.
    floor = np.asarray(random_policy_returns("cartpole-swingup", 10))
    assert "| random policy |" in out.splitlines()[0]
    assert f"| {floor.mean():.0f} ± {floor.std(ddof=1):.0f} (10 episodes) |" in out
    assert main(["report", str(runs_root), "--random-episodes", "0"]) == 0
    assert "random policy" not in capsys.readouterr().out
    assert main(["report", str(runs_root), "--random-episodes", "-1"]) == 2
    assert main(["report", str(tmp_path / "nothing")]) == 2


def test_a_closed_pipe_loses_no_report_file(runs_root, tmp_path, monkeypatch):
    """``pisac-bench report ... | head`` closes stdout early: the files are written before output."""

    with open(tmp_path / "stdout", "w") as stand_in:  # the fd that main points at /dev/null

        class ClosedPipe(io.TextIOBase):
            def write(self, text):
                raise BrokenPipeError(32, "Broken pipe")

            def fileno(self):
                return stand_in.fileno()

        monkeypatch.setattr(sys, "stdout", ClosedPipe())
        code = main(["report", str(runs_root), "--out", str(tmp_path), "--random-episodes", "0"])
    assert code == 141
    assert "| cartpole-swingup |" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "cartpole-swingup.png").stat().st_size > 10_000


def test_sweep_cli_skips_finished_runs_and_ends_with_the_report(sweep_root, capsys):
    root, out = sweep_root
    assert "2 of 2 runs done (1 skipped as finished)" in out and "(n=2)" in out
    assert (root / "report" / "report.md").read_text().strip() in out
    assert (root / "report" / "cartpole-swingup.png").exists()
    # Re-running skips both runs; --no-report leaves the report out.
    assert main([*SWEEP, "--root", str(root), *FAST[:-2], "--no-report"]) == 0
    out = capsys.readouterr().out
    assert "2 of 2 runs done (2 skipped as finished)" in out and "(n=2)" not in out


def test_train_exit_codes(tmp_path):
    def run(*args):
        cmd = [sys.executable, "-m", "pisac_bench.cli", "train", "--root", str(tmp_path), *args]
        return subprocess.run(
            cmd, capture_output=True, text=True, cwd=ROOT, env={**_env(), "PYTHONPATH": str(ROOT)}
        )

    failed = run(
        "--agent",
        "tests.agents.custom_agents:NaNActionAgent",
        "--task",
        "cartpole-swingup",
        "--eval-episodes",
        "1",
        "--env-steps",
        "2000",
        "--initial-collect-agent-steps",
        "100",
    )
    assert failed.returncode == 1 and "non-finite action" in failed.stderr
    bad = run("--agent", "state-sac", "--task", "cheetah-runn")
    assert bad.returncode == 2 and "did you mean 'cheetah-run'" in bad.stderr
    bad_steps = run("--agent", "state-sac", "--task", "cheetah-run", "--env-steps", "lots")
    assert bad_steps.returncode == 2 and "cannot read 'lots' as env steps" in bad_steps.stderr


def _env():
    import os

    return dict(os.environ)


def test_report_shows_reported_scores_of_a_reference_leaderboard(runs_root, tmp_path, capsys):
    reference = ROOT / "leaderboards" / "reference.json"
    entries = json.loads(reference.read_text())["entries"]
    drq = [e for e in entries if e["agent"]["name"] == "DrQ" and e["task"] == "cartpole-swingup"]
    out = tmp_path / "report"
    args = [
        "report",
        str(runs_root),
        "--out",
        str(out),
        "--random-episodes",
        "0",
        "--references",
        str(reference),
    ]
    assert main(args) == 0
    text = (out / "report.md").read_text()
    (line,) = [line for line in text.splitlines() if line.startswith("- cartpole-swingup:")]
    for e in sorted(drq, key=lambda e: e["budget_env_steps"]):
        std = "" if e["std"] is None else f" ± {e['std']:.0f}"
        score = f"DrQ {e['mean']:.0f}{std} at {e['budget_env_steps'] // 1000}k"
        source = e["provenance"]["source"]
        repeat = e["evaluation"].get("action_repeat")
        # Each score names its source, and its action repeat where it is not the protocol's 4.
        notes = source if repeat in (None, 4) else f"{source}; action repeat {repeat}"
        assert f"{score} ({notes})" in line, line
    assert "(drq-dreamer-bench; action repeat 2)" in line and "at 100k (pisac-paper)" in line
    assert "DrQ-v2 " in line
    with_refs = (out / "cartpole-swingup.png").read_bytes()
    assert main(["report", str(runs_root), "--out", str(out), "--random-episodes", "0"]) == 0
    assert (out / "cartpole-swingup.png").read_bytes() != with_refs  # the markers were drawn
    capsys.readouterr()
    assert main([*args, "--reference-agents", "DrQ-v9"]) == 2
    assert "no reference entries of ['DrQ-v9']" in capsys.readouterr().err
