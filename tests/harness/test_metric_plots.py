"""Training-metric curves: which windows and metrics are plotted, and the report's files."""

import functools
import json

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.report.metric_plots import metric_curve, plot_training_metrics
from pisac_bench.harness.report.runs import load_runs
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train as train_on
from tests.fakes import make_fake_env

train = functools.partial(train_on, env_factory=make_fake_env)
STATE = RunConfig(
    agent="state-sac",
    task="cartpole-swingup",
    seed=0,
    budget_env_steps=2000,
    initial_collect_agent_steps=100,
    updates_per_agent_step=1,
    eval_episodes=1,
    eval_workers=0,
    metrics_every_updates=50,
    agent_config={"batch_size": 8},
)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for seed in (0, 1):
        train(RunConfig(**{**STATE.__dict__, "seed": seed}), root / f"seed_{seed}")
    return root


def test_metric_curve_keeps_training_windows_of_the_metric():
    lines = [
        {"updates": 0, "pretrain_updates": 100, "env_steps": 4000, "ceb/I_YZ_y0_nats": 4.0},
        {"updates": 0, "pretrain_updates": 200, "env_steps": 4000, "ceb/I_YZ_y0_nats": 4.5},
        {"updates": 100, "pretrain_updates": 200, "env_steps": 4200, "ceb/I_YZ_y0_nats": 4.6},
        {"updates": 200, "pretrain_updates": 200, "env_steps": 4400, "loss/critic": 1.0},
        {"updates": 300, "pretrain_updates": 200, "env_steps": 4600, "ceb/I_YZ_y0_nats": 4.8},
    ]
    assert metric_curve(lines, "ceb/I_YZ_y0_nats") == ([4200, 4600], [4.6, 4.8])
    assert metric_curve(lines, "loss/critic") == ([4400], [1.0])
    assert metric_curve(lines, "train/entropy") == ([], [])


def test_plot_training_metrics_of_state_sac_runs(root, tmp_path):
    runs = load_runs([root])
    ((path, names),) = plot_training_metrics(runs, tmp_path)
    assert path.name == "cartpole-swingup-training.png" and path.stat().st_size > 20_000
    assert names == ["loss/critic", "loss/actor", "train/alpha", "train/entropy", "train/q1"]
    steps, values = metric_curve(RunRecord(root / "seed_0").metrics(), "loss/critic")
    # 500 agent steps (action repeat 4), 400 of them training with 1 update: windows of 50 updates
    # end every 200 env steps after the 400 of the collection
    assert steps == list(range(600, 2001, 200)) and all(v == v for v in values)


def test_a_failed_run_and_a_run_without_metrics_draw_nothing(root, tmp_path):
    runs = load_runs([root])
    for run in runs:
        run.status = "failed"
    assert plot_training_metrics(runs, tmp_path) == []


def test_report_cli_writes_the_training_metrics(root, tmp_path, capsys):
    assert main(["report", str(root), "--out", str(tmp_path), "--random-episodes", "0"]) == 0
    out = capsys.readouterr().out
    assert f"training metrics: {tmp_path / 'cartpole-swingup-training.png'}" in out
    assert json.loads((root / "seed_0" / "summary.json").read_text())["status"] == "finished"
