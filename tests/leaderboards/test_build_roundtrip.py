"""Build from run records -> validate -> render (Markdown, HTML in Chromium) -> compare.

The records are two real runs' committed records (``results/state-sac``: state SAC on
cartpole-swingup, seeds 0 and 1, trained by ``train`` on the protocol to 100k env steps, 101
evaluations of 10 episodes), copied; the leaderboard reads only the records. Refusals use short
off-protocol runs on the fake env of tests/fakes.py.
``test_committed_records_rebuild_the_measured_leaderboards`` rebuilds the committed boards from all
the committed records.
"""

import dataclasses
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from pisac_bench.leaderboards.build import BuildRefused, measured_entries
from pisac_bench.leaderboards.validate import load_leaderboard
from tests.fakes import make_fake_env

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "leaderboards" / "reference.json"
AGENT = "tests.agents.custom_agents:RandomStateAgent"
COMMITTED = ROOT / "results" / "state-sac" / "state-sac" / "cartpole-swingup"
SEEDS = (0, 1)
LABEL = "state-sac-two-seeds"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for seed in SEEDS:
        shutil.copytree(
            COMMITTED / f"seed_{seed}", root / "state-sac" / "cartpole-swingup" / f"seed_{seed}"
        )
    return root


@pytest.fixture(scope="module")
def board(runs, tmp_path_factory):
    out = tmp_path_factory.mktemp("board") / "measured.json"
    assert main(["leaderboard", "build", str(runs), "-o", str(out), "--agent-name", LABEL]) == 0
    return out


def test_build_validate(board, runs):
    data = load_leaderboard(board)
    (entry,) = data["entries"]
    assert entry["agent"]["name"] == LABEL and entry["n_seeds"] == 2
    assert entry["task"] == "cartpole-swingup" and entry["budget_env_steps"] == 100_000
    for score in entry["scores"]:
        summary = RunRecord(runs / "state-sac" / "cartpole-swingup" / f"seed_{score['seed']}").summary()
        assert score["score"] == summary["milestones"]["100000"]
    assert entry["provenance"]["kind"] == "measured" and len(entry["provenance"]["runs"]) == 2
    assert main(["leaderboard", "validate", str(board)]) == 0


def test_render_markdown(board, capsys):
    assert main(["leaderboard", "render", str(board)]) == 0
    out = capsys.readouterr().out
    entry = load_leaderboard(board)["entries"][0]
    assert re.search(rf"\| {LABEL} \| {entry['mean']:.1f} ± {entry['std']:.1f} \(2\) \|", out), out
    assert "Per-seed" not in out
    # --per-seed adds each seed's score, equal to its run's 100k milestone.
    assert main(["leaderboard", "render", str(board), "--per-seed"]) == 0
    out = capsys.readouterr().out
    seeds = " | ".join(f"{s['score']:.1f}" for s in sorted(entry["scores"], key=lambda s: s["seed"]))
    assert "| seed 0 | seed 1 |" in out and f"| {LABEL} | cartpole-swingup | 100k | {seeds} |" in out


def test_compare_against_pisac(board, capsys):
    # The measured entries beside the reference ones (--with), then the comparison.
    assert main(["leaderboard", "compare", str(board), "--with", str(REFERENCE), "--agent", LABEL]) == 0
    out = capsys.readouterr().out
    assert f"## {LABEL} vs PI-SAC [pisac-paper] at 100k env steps" in out
    assert "| cartpole-swingup |" in out and "known only by published mean ± std" in out
    assert main(["leaderboard", "render", str(board), "--with", str(REFERENCE)]) == 0
    out = capsys.readouterr().out
    assert f"| {LABEL} | " in out and "| State SAC [curl-icml] | 835 ± 22 |" in out


def test_merge_refuses_duplicates_and_keeps_the_file(board, runs, capsys):
    before = board.read_bytes()
    assert main(["leaderboard", "build", str(runs), "-o", str(board), "--agent-name", LABEL]) == 2
    assert "already holds" in capsys.readouterr().err
    assert board.read_bytes() == before
    # With --replace the rebuilt entry takes the old one's place.
    copy = board.with_name("replaced.json")
    shutil.copy(board, copy)
    assert (
        main(["leaderboard", "build", str(runs), "-o", str(copy), "--agent-name", LABEL, "--replace"])
        == 0
    )
    assert load_leaderboard(copy)["entries"] == load_leaderboard(board)["entries"]


def test_merge_refuses_another_protocol(board, runs, tmp_path, capsys):
    other = tmp_path / "other.json"
    data = json.loads(board.read_text())
    data["protocol"]["hash"] = "0123456789abcdef"
    for entry in data["entries"]:
        entry["provenance"]["protocol_hash"] = "0123456789abcdef"
    other.write_text(json.dumps(data))
    before = other.read_bytes()
    assert main(["leaderboard", "build", str(runs), "-o", str(other), "--agent-name", "x"]) == 2
    assert "protocols cannot be mixed" in capsys.readouterr().err
    assert other.read_bytes() == before


def _short(tmp_path, name, **kw):
    config = RunConfig(
        agent=AGENT, task="cartpole-swingup", seed=0, budget_env_steps=2000, eval_episodes=2, **kw
    )
    return train(config, tmp_path / name, progress=False, env_factory=make_fake_env)


def test_unfinished_failed_and_off_protocol_runs_are_refused(tmp_path, runs):
    _short(tmp_path, "off_protocol", initial_collect_agent_steps=100)
    failed = tmp_path / "failed"
    shutil.copytree(
        runs / "state-sac" / "cartpole-swingup" / "seed_0",
        failed,
        ignore=shutil.ignore_patterns("checkpoint"),
    )
    RunRecord(failed).mark_failed("agent error: NaN action")
    running = tmp_path / "running"
    shutil.copytree(failed, running)
    summary = json.loads((running / "summary.json").read_text())
    summary.update(status="running", reason=None)
    (running / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(BuildRefused) as error:
        measured_entries([tmp_path])
    refused = error.value.refused
    assert "off-protocol: " in refused[str(tmp_path / "off_protocol")]
    assert "eval_episodes 2 != protocol 10" in refused[str(tmp_path / "off_protocol")]
    assert refused[str(failed)] == "status 'failed' (agent error: NaN action)"
    assert refused[str(running)] == "status 'running'"
    out = tmp_path / "board.json"
    assert main(["leaderboard", "build", str(tmp_path), "-o", str(out)]) == 2
    assert not out.exists()


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here (.ci/run installs Debian's chromium)")
def test_html_page_in_headless_chromium(board, runs, tmp_path):
    merged = tmp_path / "merged.json"
    data = json.loads(REFERENCE.read_text())
    data["entries"] += load_leaderboard(board)["entries"]
    merged.write_text(json.dumps(data))
    page = tmp_path / "site" / "index.html"
    assert (
        main(
            [
                "leaderboard",
                "render",
                str(merged),
                "--format",
                "html",
                "-o",
                str(page),
                "--runs",
                str(runs),
                "--reps",
                "200",
            ]
        )
        == 0
    )
    pngs = sorted(p.name for p in (tmp_path / "site" / "index_files").iterdir())
    assert {"aggregates_100k.png", "profiles_100k.png", "cartpole-swingup.png"} <= set(pngs)

    def dump(query=""):
        result = subprocess.run(
            [
                CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
                "--virtual-time-budget=5000", "--dump-dom", page.as_uri() + query,
            ],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr[-2000:]
        console = [line for line in result.stderr.splitlines() if ":CONSOLE" in line]
        assert console == [], console
        return result.stdout

    dom = dump()
    table = dom.split('id="table-100000"')[1].split("</table>")[0]
    rows = re.findall(r"<tr>(.*?)</tr>", table)
    labels = [re.findall(r"<td[^>]*>(.*?)</td>", r)[0] for r in rows if "<td" in r]
    assert labels[0] == LABEL and "PI-SAC [pisac-paper]" in labels
    pisac = next(r for r in rows if "PI-SAC [pisac-paper]" in r)
    assert "816 ± 72 (10)" in pisac and "460 ± 93 (10)" in pisac
    # Sorted by a column through the page's own script: cheetah-run descending.
    dom = dump("?sort=cheetah-run&order=descending")
    table = dom.split('id="table-100000"')[1].split("</table>")[0]
    header = re.findall(r"<th[^>]*>(.*?)</th>", table)
    column = header.index("cheetah-run")
    values = []
    for row in re.findall(r"<tr>(.*?)</tr>", table):
        cells = re.findall(r'<td data-sort="([^"]*)"', row)
        if cells:
            values.append(float(cells[column]))
    assert values == sorted(values, reverse=True) and len(values) > 10


def test_runs_with_different_agent_options_need_separate_names(tmp_path):
    for batch_size in (8, 16):
        config = RunConfig(
            agent=AGENT, task="cartpole-swingup", seed=0, budget_env_steps=100_000,
            agent_config={"batch_size": batch_size},
        )  # fmt: skip
        record = RunRecord(tmp_path / f"b{batch_size}")
        record.dir.mkdir()
        # A finished on-protocol record, as train writes it, without running 100k env steps.
        from pisac_bench.tasks import PROTOCOL_VERSION, protocol_hash

        record.write_config(
            {
                "identity": config.identity(),
                "config": dataclasses.asdict(config),
                "resolved": {"eval_episodes": 10, "action_repeat": 4},
                "protocol": {"version": PROTOCOL_VERSION, "hash": protocol_hash()},
                "off_protocol_reasons": [],
                "versions": {"pisac-bench": "0.1.0"},
            }
        )
        record.write_evals(
            [{"env_steps": 100_000, "returns": [1.0], "mean_return": 1.0, "milestone": True}]
        )
        record.write_summary({"status": "finished", "milestones": {"100000": 1.0}})
    with pytest.raises(ValueError, match="different agent options"):
        measured_entries([tmp_path])


@pytest.mark.parametrize(
    ("board_name", "results_name"), [("measured.json", "state-sac"), ("pixels-cpu.json", "pixels-cpu")]
)
def test_committed_records_rebuild_the_measured_leaderboards(tmp_path, board_name, results_name):
    """The committed boards are their records' build, byte for byte: scripts/build_measured.sh's
    from the state-SAC records, and docs/reproducing.md's from the full-protocol pixel runs (an
    unfinished run is skipped, so the board holds the finished ones)."""
    committed = ROOT / "leaderboards" / board_name
    board = tmp_path / board_name
    shutil.copy(committed, board)
    results = ROOT / "results" / results_name
    args = ["leaderboard", "build", str(results), "-o", str(board), "--skip-refused", "--replace"]
    assert main(args) == 0
    assert board.read_bytes() == committed.read_bytes()
