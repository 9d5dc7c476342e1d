"""The committed per-seed reference curves and how reports draw them.

Oracles: ``leaderboards/reference.json``'s per-seed entries, built from the same published files by
another path (``pisac-bench leaderboard reference``): every seed's score there is the committed
curve's point at its evaluated env steps, bit for bit; the committed state-SAC records for the
export filters; and hand-computed bands.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from pisac_bench.cli import main
from pisac_bench.harness.report.curves import learning_curve_figure
from pisac_bench.harness.report.reference_curves import curve_bands
from pisac_bench.harness.report.runs import load_runs
from pisac_bench.leaderboards.curves import curves_from_records, read_curves, select_curves

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "leaderboards" / "sources" / "reference_curves.csv"
#: The reference entries' sources, and the agent the curves file names each by.
AGENT_OF_SOURCE = {
    "drq-planet-bench": "DrQ (PlaNet action repeats)",
    "drq-dreamer-bench": "DrQ (action repeat 2)",
    "drqv2-curves": "DrQ-v2",
}
PLANET_TASKS = (
    "cartpole-swingup",
    "reacher-easy",
    "ball_in_cup-catch",
    "finger-spin",
    "cheetah-run",
    "walker-walk",
)


def test_the_committed_curves_hold_every_per_seed_reference_score():
    curves = read_curves(COMMITTED)
    board = json.loads((ROOT / "leaderboards" / "reference.json").read_text())
    compared = 0
    for entry in board["entries"]:
        source = entry["provenance"].get("source")
        if source not in AGENT_OF_SOURCE or entry["task"] not in PLANET_TASKS or not entry.get("scores"):
            continue
        for score in entry["scores"]:
            at = score.get("evaluated_env_steps", entry["budget_env_steps"])
            point = curves[(AGENT_OF_SOURCE[source], entry["task"], score["seed"])][at]
            assert point == score["score"], (source, entry["task"], score["seed"], at)
            compared += 1
    # 3 sources x 6 tasks x their seeds (10; DrQ-v2 8-10), at 100k and at 500k
    assert compared == 354
    assert {key[1] for key in curves} == set(PLANET_TASKS)
    assert max(s for curve in curves.values() for s in curve) <= 500_000


def test_the_export_filters_select_agents_tasks_and_env_steps(tmp_path):
    records = ROOT / "results" / "state-sac" / "state-sac"
    out = tmp_path / "curves.csv"
    argv = ["leaderboard", "export", "--curves", str(records), "--tasks", "reacher-easy"]
    assert main([*argv, "--max-env-steps", "20k", "-o", str(out)]) == 0
    full = curves_from_records([records])
    expected = {
        key: {s: v for s, v in curve.items() if s <= 20_000}
        for key, curve in full.items()
        if key[1] == "reacher-easy"
    }
    assert read_curves(out) == expected and len(expected) >= 3
    assert main([*argv, "--agent", "DrQ", "-o", str(tmp_path / "none.csv")]) == 2
    assert not (tmp_path / "none.csv").exists()
    with pytest.raises(ValueError, match="no curve of task 'reacher-eas'; the curves have: "):
        select_curves(full, tasks=["reacher-eas"])


def test_the_bands_are_mean_lowest_and_highest_seed_on_the_common_points():
    curves = read_curves(COMMITTED)
    (band,) = curve_bands(curves, "cartpole-swingup", 100_000, agents=["DrQ-v2"])
    seeds = {k: v for k, v in curves.items() if k[0] == "DrQ-v2" and k[1] == "cartpole-swingup"}
    steps = sorted(set.intersection(*(set(s for s in c if s <= 100_000) for c in seeds.values())))
    values = np.array([[float(np.mean(c[s])) for s in steps] for c in seeds.values()])
    assert band.seeds == len(seeds) == 10 and band.env_steps.tolist() == steps
    assert np.array_equal(band.mean, values.mean(0)) and np.array_equal(band.high, values.max(0))
    assert np.array_equal(band.low, values.min(0)) and steps[-1] == 100_000


def test_a_report_draws_them_up_to_where_its_runs_reach(tmp_path, capsys):
    runs = load_runs([ROOT / "results" / "state-sac" / "state-sac" / "cartpole-swingup" / "seed_0"])
    short = [dataclasses.replace(runs[0], evals=runs[0].evals[:41])]  # to 40k env steps
    fig = learning_curve_figure(
        "cartpole-swingup", {"state-sac": short}, reference_curves=read_curves(COMMITTED)
    )
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "DrQ-v2 (10 seeds: mean, lowest to highest)" in labels
    assert "DrQ (PlaNet action repeats) (10 seeds: mean, lowest to highest)" in labels
    reference_lines = [line for line in ax.get_lines() if "lowest to highest" in str(line.get_label())]
    assert len(reference_lines) == 3
    assert max(float(np.max(line.get_xdata())) for line in reference_lines) <= 40_000
    import matplotlib.pyplot as plt

    plt.close(fig)
    out = tmp_path / "report"
    argv = ["report", str(ROOT / "results" / "state-sac" / "state-sac" / "cartpole-swingup")]
    argv += ["--random-episodes", "0", "--reference-curves", str(COMMITTED), "--out", str(out)]
    assert main([*argv, "--reference-curve-agents", "DrQ-v2"]) == 0
    assert (out / "cartpole-swingup.png").stat().st_size > 0
    assert main([*argv, "--reference-curve-agents", "DrQv2"]) == 2
    assert "no curve of agent 'DrQv2'" in capsys.readouterr().err
