"""The reference leaderboard against its sources; aggregates against rliable and by hand."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics

from pisac_bench.cli import main
from pisac_bench.leaderboards.aggregate import (
    aggregate_intervals,
    aggregate_point,
    model_index,
    probability_of_improvement,
    score_matrices,
)
from pisac_bench.leaderboards.compare import compare, format_comparison
from pisac_bench.leaderboards.render import render_markdown
from pisac_bench.leaderboards.validate import load_leaderboard

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "leaderboards" / "reference.json"
#: A copy of shared/reference/published_scores.json (facts from the papers' tables).
PUBLISHED = ROOT / "leaderboards" / "sources" / "published_scores.json"
SHARED = ROOT.parent / "shared" / "reference"


@pytest.fixture(scope="module")
def reference():
    return load_leaderboard(REFERENCE)


def _cells(markdown, budget_name):
    """{(row label, task): cell text} of one budget's table."""
    section = markdown.split(f"## {budget_name} env steps")[1].split("\n## ")[0]
    lines = [line for line in section.splitlines() if line.startswith("|")]
    tasks = [c.strip() for c in lines[0].strip("|").split("|")][1:]
    out = {}
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        for task, cell in zip(tasks, cells[1:], strict=True):
            out[(cells[0], task)] = cell
    return out


def test_reference_validates_by_cli(capsys):
    assert main(["leaderboard", "validate", str(REFERENCE)]) == 0
    assert "valid (" in capsys.readouterr().out


def test_render_gives_table_1_exactly(reference):
    """PI-SAC's Table 1 (PI-SAC, CURL, DrQ, SLAC) as printed, from the published file."""
    published = json.loads(PUBLISHED.read_text())
    markdown = render_markdown(reference)
    checked = 0
    for block in published["entries"]:
        if block["source"] != "pisac-paper":
            continue
        cells = _cells(markdown, f"{block['env_steps'] // 1000}k")
        for task, score in block["scores"].items():
            cell = cells[(f"{block['agent']} [pisac-paper]", task)]
            assert re.match(rf"^{score['mean']} ± {score['std']}( \(\d+\))?$", cell), (
                block["agent"],
                task,
                cell,
            )
            checked += 1
    assert {b["agent"] for b in published["entries"] if b["source"] == "pisac-paper"} == {
        "PI-SAC", "CURL", "DrQ", "SLAC"
    }  # fmt: skip
    assert checked == 9 + 4 + 6 + 3 + 9 + 4 + 6 + 3


def test_every_published_entry_is_in_the_reference(reference):
    published = json.loads(PUBLISHED.read_text())
    index = {
        (e["agent"]["name"], e["provenance"]["source"], e["task"], e["budget_env_steps"]): e
        for e in reference["entries"]
    }
    for block in published["entries"]:
        for task, score in block["scores"].items():
            entry = index[(block["agent"], block["source"], task, block["env_steps"])]
            assert (entry["mean"], entry["std"]) == (score["mean"], score["std"])
            assert entry["provenance"]["citation"] == published["sources"][block["source"]]
    # Both "State SAC" sets, each with its own source.
    assert index[("State SAC", "curl-icml", "cheetah-run", 100_000)]["mean"] == 616
    assert index[("SAC State", "drq-iclr", "cheetah-run", 100_000)]["mean"] == 228


@pytest.mark.skipif(not SHARED.exists(), reason=f"the source files are not here ({SHARED})")
def test_reference_is_rebuilt_from_its_sources(tmp_path):
    assert (
        main(["leaderboard", "reference", "--source", str(SHARED), "-o", str(tmp_path / "r.json")]) == 0
    )
    assert json.loads((tmp_path / "r.json").read_text()) == json.loads(REFERENCE.read_text())


@pytest.mark.skipif(not SHARED.exists(), reason=f"the source files are not here ({SHARED})")
def test_drq_planet_entry_against_the_csv(reference):
    """Per-seed scores: the nearest evaluation at or before 100k env steps, straight from the CSV."""
    import csv

    rows = [
        r
        for r in csv.DictReader((SHARED / "drq_dmc_planet_bench.csv").open())
        if r["env"] == "cartpole_swingup"
    ]
    expected = {}
    for r in rows:
        step, seed = int(r["step"]), int(r["seed"])
        if step <= 100_000 and step >= expected.get(seed, (-1, 0))[0]:
            expected[seed] = (step, float(r["episode_reward"]))
    (entry,) = [
        e
        for e in reference["entries"]
        if e["provenance"]["source"] == "drq-planet-bench"
        and e["task"] == "cartpole-swingup"
        and e["budget_env_steps"] == 100_000
    ]
    got = {s["seed"]: (s["evaluated_env_steps"], s["score"]) for s in entry["scores"]}
    assert got == expected and {v[0] for v in got.values()} == {96_000}
    assert entry["std"] == pytest.approx(np.std([v[1] for v in expected.values()], ddof=1))


def test_aggregates_by_hand():
    m = np.array([[0.0, 1.0], [0.2, 0.9], [0.4, 0.5], [0.6, 0.1]])
    point = aggregate_point(m)
    # IQM: the middle 50% of the 8 scores (0.2, 0.4, 0.5, 0.6) -> 0.425.
    assert point["IQM"] == pytest.approx(0.425)
    assert point["Mean"] == pytest.approx(3.7 / 8)
    # Median of the task means (0.3, 0.625).
    assert point["Median"] == pytest.approx((0.3 + 0.625) / 2)
    # Optimality gap: mean of max(1 - s, 0).
    assert point["Optimality gap"] == pytest.approx(np.mean(1 - m))
    # P(X > Y) on one task: pairs (1, 0) >, (1, 3) <, (2, 0) >, (2, 3) <, ties count half.
    poi = probability_of_improvement(np.array([[1.0], [2.0]]), np.array([[0.0], [3.0]]), reps=200)
    assert poi.point == pytest.approx(0.5)
    tie = probability_of_improvement(np.array([[1.0], [1.0]]), np.array([[1.0], [0.0]]), reps=200)
    assert tie.point == pytest.approx((0.5 + 1 + 0.5 + 1) / 4)


def test_aggregates_equal_rliable_directly(reference):
    matrices = score_matrices(
        reference["entries"],
        100_000,
        agents=["DrQ [drq-planet-bench]", "DrQ [drq-dreamer-bench]"],
    )
    ours = aggregate_intervals(matrices, reps=500, seed=3)

    def direct(x):
        return np.array(
            [
                metrics.aggregate_iqm(x),
                metrics.aggregate_mean(x),
                metrics.aggregate_median(x),
                metrics.aggregate_optimality_gap(x),
            ]
        )

    np.random.seed(3)  # rliable's bootstrap draws from NumPy's global generator
    with pytest.warns(FutureWarning):
        points, intervals = rly.get_interval_estimates(
            {a: m.scores for a, m in matrices.items()},
            direct,
            reps=500,
            random_state=np.random.RandomState(3),
        )
    for agent, estimate in ours.items():
        for i, name in enumerate(["IQM", "Mean", "Median", "Optimality gap"]):
            assert estimate[name].point == points[agent][i]
            assert (estimate[name].low, estimate[name].high) == tuple(intervals[agent][:, i])


def test_intervals_are_reproducible(reference):
    matrices = score_matrices(reference["entries"], 100_000, agents=["DrQ [drq-planet-bench]"])
    first, second = (aggregate_intervals(matrices, reps=300, seed=5) for _ in range(2))
    assert first == second


def test_iqm_of_drq_planet_per_seed_scores_at_100k(reference, capsys):
    matrices = score_matrices(reference["entries"], 100_000, agents=["DrQ [drq-planet-bench]"])
    m = matrices["DrQ [drq-planet-bench]"]
    assert m.scores.shape == (10, 6) and m.note == ""
    iqm = aggregate_intervals(matrices, reps=2000)["DrQ [drq-planet-bench]"]["IQM"]
    # Against a direct computation: scipy's 25% trimmed mean of the 60 normalized scores.
    from scipy.stats import trim_mean

    assert iqm.point == pytest.approx(trim_mean(m.scores.reshape(-1), 0.25))
    assert iqm.low < iqm.point < iqm.high
    print(
        f"IQM of DrQ's per-seed PlaNet scores at 100k: {iqm.point:.4f} [{iqm.low:.4f}, {iqm.high:.4f}]"
    )
    assert main(["leaderboard", "aggregate", str(REFERENCE), "--agents", "DrQ [drq-planet-bench]"]) == 0
    out = capsys.readouterr().out
    assert f"| DrQ [drq-planet-bench] | 10 | {iqm.point:.3f} [" in out


def test_compare_with_a_reported_baseline_states_the_caveat(reference):
    (result,) = [
        r
        for r in compare(reference, "DrQ [drq-planet-bench]", "PI-SAC")
        if r.budget_env_steps == 100_000
    ]
    assert result.baseline == "PI-SAC [pisac-paper]" and result.iqm_difference is None
    row = next(r for r in result.rows if r["task"] == "cheetah-run")
    assert row["difference"] == pytest.approx(row["agent_mean"] - 460)
    text = format_comparison([result])
    assert "known only by published mean ± std" in text


def test_a_comparison_row_without_a_std_shows_the_mean_alone():
    from pisac_bench.leaderboards.compare import Comparison

    row = {"task": "ball_in_cup-catch", "agent_mean": 978.6, "agent_std": None}
    row |= {"baseline_mean": 979.0, "baseline_std": 6.0, "difference": -0.4}
    text = format_comparison([Comparison("ours", "DrQ", 500_000, [row])])
    assert "| ball_in_cup-catch | 978.6 | 979 ± 6 | -0.4 |" in text
    assert "± -" not in text


def test_compare_two_per_seed_agents(reference):
    results = compare(reference, "DrQ-v2 [drqv2-curves]", "DrQ [drq-dreamer-bench]", reps=300)
    r = next(r for r in results if r.budget_env_steps == 100_000)
    assert len(r.rows) == 9 and r.iqm_difference is not None
    assert 0.0 <= r.probability_of_improvement.point <= 1.0
    assert r.iqm_difference.low <= r.iqm_difference.point <= r.iqm_difference.high


def test_model_index_and_rliable_export(reference, tmp_path):
    index = model_index(reference, "PI-SAC [pisac-paper]")
    results = index["model-index"][0]["results"]
    assert len(results) == 13
    cheetah = next(
        r for r in results if r["dataset"]["name"] == "dm_control cheetah-run (100000 env steps)"
    )
    assert cheetah["metrics"][0]["value"] == "460.00 +/- 93.00"
    out = tmp_path / "matrices.json"
    assert main(["leaderboard", "export", str(REFERENCE), "--agent", "DrQ-v2", "-o", str(out)]) == 0
    exported = json.loads(out.read_text())
    assert np.array(exported["100000"]["DrQ-v2 [drqv2-curves]"]["scores"]).shape[1] == 9


@pytest.mark.parametrize("path", sorted((ROOT / "leaderboards").glob("*.json")), ids=lambda p: p.name)
def test_every_committed_leaderboard_validates(path):
    data = load_leaderboard(path)
    assert data["entries"]
