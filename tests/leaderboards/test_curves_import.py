"""Curves in the long CSV format: export from records and reference files, import as run records.

Oracles: the committed state-SAC records (results/state-sac) and the measured leaderboard built
from them (leaderboards/measured.json): exported and imported again, every episode return is the
record's bit for bit and the imported entry's scores are the measured entry's; reference files
written here in DrQ's and DrQ-v2's own column layouts.
"""

import json
from pathlib import Path

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.records.run_record import RunRecord, RunRecordError
from pisac_bench.harness.report.runs import load_runs
from pisac_bench.leaderboards.aggregate import agent_label
from pisac_bench.leaderboards.build import empty_leaderboard, measured_entries, merge_entries
from pisac_bench.leaderboards.curves import (
    CURVE_COLUMNS,
    CurvesError,
    curves_from_records,
    curves_from_reference,
    import_curves,
    read_curves,
    write_curves,
)
from pisac_bench.leaderboards.validate import load_leaderboard, validate_data

ROOT = Path(__file__).resolve().parents[2]
RECORDS = ROOT / "results" / "state-sac" / "state-sac" / "cartpole-swingup"
PROVENANCE = {
    "source": "results/state-sac of pisac-bench",
    "code": "https://example.org/pisac-bench@0123abc",
    "hardware": "2 cores of an Intel Xeon",
    "protocol_statement": "action repeat 8, 10 deterministic episodes every 1000 env steps",
}


def _seed_dirs():
    return sorted(p for p in RECORDS.iterdir() if p.name.startswith("seed_"))


def test_export_then_import_gives_the_records_and_the_measured_scores_back(tmp_path):
    csv_path = tmp_path / "curves.csv"
    assert main(["leaderboard", "export", "--curves", str(RECORDS), "-o", str(csv_path)]) == 0
    assert csv_path.read_text().splitlines()[0] == ",".join(CURVE_COLUMNS)
    written = import_curves(csv_path, tmp_path / "imported", PROVENANCE)
    assert len(written) == len(_seed_dirs())
    for original in _seed_dirs():
        imported = RunRecord(tmp_path / "imported" / "state-sac" / "cartpole-swingup" / original.name)
        assert [e["returns"] for e in imported.evals()] == [
            e["returns"] for e in RunRecord(original).evals()
        ]
        assert imported.summary()["status"] == "finished"
        origin = imported.config()["origin"]
        assert (
            origin["kind"] == "imported"
            and origin["protocol_statement"] == PROVENANCE["protocol_statement"]
        )
    entries, refused = measured_entries([tmp_path / "imported"])
    assert refused == {}
    measured = load_leaderboard(ROOT / "leaderboards" / "measured.json")
    (expected,) = [
        e
        for e in measured["entries"]
        if e["agent"]["name"] == "state-sac"
        and e["task"] == "cartpole-swingup"
        and e["budget_env_steps"] == 100_000
    ]
    (entry,) = [e for e in entries if e["budget_env_steps"] == 100_000]
    assert entry["scores"] == expected["scores"] and entry["mean"] == expected["mean"]
    provenance = entry["provenance"]
    assert provenance["kind"] == "imported"
    assert {k: provenance[k] for k in PROVENANCE} == PROVENANCE
    assert entry["agent"]["source"] == PROVENANCE["code"]
    assert agent_label(entry) == "state-sac (imported)"
    board = merge_entries(empty_leaderboard(), entries)
    assert validate_data(board) == []
    # The same row beside the measured one: both in one file, told apart.
    both = merge_entries(json.loads(json.dumps(measured)), entries)
    assert validate_data(both) == []
    assert load_runs([tmp_path / "imported"])[0].agent == "state-sac (imported)"


def test_the_validator_refuses_an_imported_entry_without_its_protocol_statement(tmp_path):
    csv_path = tmp_path / "curves.csv"
    write_curves(curves_from_records([RECORDS / "seed_0"]), csv_path)
    import_curves(csv_path, tmp_path / "imported", PROVENANCE)
    entries, _ = measured_entries([tmp_path / "imported"])
    board = merge_entries(empty_leaderboard(), entries)
    del board["entries"][0]["provenance"]["protocol_statement"]
    assert any("protocol_statement" in str(p) for p in validate_data(board))


def test_an_import_without_provenance_or_into_a_taken_directory_writes_nothing(tmp_path, capsys):
    csv_path = tmp_path / "curves.csv"
    write_curves(curves_from_records([RECORDS / "seed_0", RECORDS / "seed_1"]), csv_path)
    root = tmp_path / "imported"
    with pytest.raises(CurvesError, match="give --protocol-statement"):
        import_curves(csv_path, root, {**PROVENANCE, "protocol_statement": " "})
    assert not root.exists()
    command = [
        "import",
        str(csv_path),
        "--root",
        str(root),
        "--source",
        "s",
        "--code",
        "c",
        "--hardware",
        "h",
    ]
    assert main(command) == 2
    assert "give --protocol-statement" in capsys.readouterr().err and not root.exists()
    import_curves(csv_path, root / "a", PROVENANCE)
    (root / "b" / "state-sac" / "cartpole-swingup" / "seed_1").mkdir(parents=True)
    taken = root / "b" / "state-sac" / "cartpole-swingup" / "seed_1"
    (taken / "config.json").write_text(
        (root / "a" / "state-sac" / "cartpole-swingup" / "seed_1" / "config.json").read_text()
    )
    with pytest.raises(RunRecordError, match="already hold run records"):
        import_curves(csv_path, root / "b", PROVENANCE)
    assert not (root / "b" / "state-sac" / "cartpole-swingup" / "seed_0").exists()


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ("agent,task,seed,env_steps,return\n", "no column episode"),
        ("agent,task,seed,env_steps,episode,return\nx,cheetah_run,0,0,0,1\n", r":2: task 'cheetah_run'"),
        ("agent,task,seed,env_steps,episode,return\nx,cheetah-run,-1,0,0,1\n", r":2: seed '-1'"),
        (
            "agent,task,seed,env_steps,episode,return\nx,cheetah-run,0,0,0,1001\n",
            r":2: return '1001' is outside",
        ),
        (
            "agent,task,seed,env_steps,episode,return\nx,cheetah-run,0,0,0,1\nx,cheetah-run,0,0,0,2\n",
            ":3: episode 0 .* given twice",
        ),
        (
            "agent,task,seed,env_steps,episode,return\nx,cheetah-run,0,0,0,1\nx,cheetah-run,0,0,mean,2\n",
            "both episode rows and a mean row",
        ),
        (
            "agent,task,seed,env_steps,episode,return\nx,cheetah-run,0,0,0,1\nx,cheetah-run,0,0,2,2\n",
            r"episodes \[0, 2\]",
        ),
        ("agent,task,seed,env_steps,episode,return\n", "no rows"),
        (b"\xff\xfeagent,task", r"bad.csv is not UTF-8 text .*save it as a UTF-8 CSV file"),
    ],
)
def test_a_bad_curves_file_is_refused_with_its_line(tmp_path, rows, message):
    path = tmp_path / "bad.csv"
    path.write_bytes(rows if isinstance(rows, bytes) else rows.encode())
    with pytest.raises(CurvesError, match=message):
        read_curves(path)


def test_reference_curves_are_exported_from_the_files_own_layouts(tmp_path):
    (tmp_path / "drqv2_curves").mkdir()
    (tmp_path / "drq_dmc_planet_bench.csv").write_text(
        "env,seed,step,episode_reward\ncheetah_run,1,100000,412.5\nquadruped_walk,1,100000,3.0\n"
    )
    (tmp_path / "drq_dmc_dreamer_bench.csv").write_text(
        "env,seed,step,episode_reward\nwalker_walk,2,0,30.25\n"
    )
    (tmp_path / "drqv2_curves" / "dmc_cup_catch.csv").write_text(
        "task,seed,frame,episode_reward\ncup_catch,3,100000,901.0\ncup_catch,3,200000,950.5\n"
    )
    curves = curves_from_reference(tmp_path)
    assert curves == {
        ("DrQ (PlaNet action repeats)", "cheetah-run", 1): {100000: 412.5},
        ("DrQ (action repeat 2)", "walker-walk", 2): {0: 30.25},
        ("DrQ-v2", "ball_in_cup-catch", 3): {100000: 901.0, 200000: 950.5},
    }
    out = tmp_path / "curves.csv"
    assert main(["leaderboard", "export", "--reference-dir", str(tmp_path), "-o", str(out)]) == 0
    assert "DrQ-v2,ball_in_cup-catch,3,200000,mean,950.5" in out.read_text()
    assert read_curves(out) == curves
    import_curves(out, tmp_path / "imported", PROVENANCE)
    (entry,) = measured_entries([tmp_path / "imported" / "DrQ-v2"])[0]
    assert entry["scores"] == [{"seed": 3, "score": 901.0}] and entry["evaluation"]["episodes"] is None
    evals = RunRecord(tmp_path / "imported" / "DrQ-v2" / "ball_in_cup-catch" / "seed_3").evals()
    assert evals[0]["mean_only"] is True and evals[0]["returns"] == [901.0]
