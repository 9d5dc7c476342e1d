"""Damaged record files are named with their line; published numbers come from their source.

A torn metrics line past the checkpoint is rewound on resume (the resumed run then equals an
uninterrupted one); one that may lie before it is refused with the two ways on. A summary.json
whose milestone disagrees with evals.json's episode returns is refused by report and leaderboard
build, naming both values; each measured entry carries the sha256 of its record files, and
``leaderboard validate --records`` recomputes them. A damaged field of an evals.json entry is named,
with its entry and env steps, by resume, report, verify and leaderboard build alike.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.records.run_record import RunRecord, RunRecordError
from pisac_bench.harness.run.train import train
from pisac_bench.leaderboards.build import measured_entries, record_hashes
from tests.fakes import make_fake_env, small_run_config

ROOT = Path(__file__).resolve().parents[2]
#: A committed finished state-SAC record at 100k env steps, and the leaderboard built from them.
COMMITTED_RUNS = ROOT / "results" / "state-sac"
COMMITTED_RUN = COMMITTED_RUNS / "state-sac" / "cartpole-swingup" / "seed_0"
COMMITTED_BOARD = ROOT / "leaderboards" / "measured.json"


def _stopped_run(tmp_path: Path, budget: int = 2000) -> tuple[Path, object]:
    """A fake run trained to ``budget`` env steps (finished there, with a checkpoint), and the
    config that extends it to 3000."""
    run_dir = tmp_path / "run"
    train(small_run_config(budget_env_steps=budget), run_dir, progress=False, env_factory=make_fake_env)
    return run_dir, small_run_config(budget_env_steps=3000)


def test_a_torn_line_is_named_with_its_file_and_line(tmp_path):
    run_dir, _ = _stopped_run(tmp_path)
    path = run_dir / "metrics.jsonl"
    lines = path.read_text().splitlines()
    lines[1] = lines[1][: len(lines[1]) // 2]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RunRecordError, match=rf"{path}, line 2, is damaged \(not JSON"):
        RunRecord(run_dir).metrics()


def test_a_torn_tail_past_the_checkpoint_is_rewound_and_the_resume_is_exact(tmp_path, capsys):
    run_dir, extended = _stopped_run(tmp_path)
    path = run_dir / "metrics.jsonl"
    with path.open("a") as handle:  # a line written after the checkpoint, cut by a crash
        handle.write('{"updates": 99999, "pretrain_updates": 0, "agent_st')
    n = len(path.read_text().splitlines())
    train(extended, run_dir, progress=False, env_factory=make_fake_env)
    err = capsys.readouterr().err
    assert f"{path}, line {n}, is damaged" in err and "is rewound with what follows" in err
    reference = tmp_path / "reference"
    train(small_run_config(budget_env_steps=2000), reference, progress=False, env_factory=make_fake_env)
    train(extended, reference, progress=False, env_factory=make_fake_env)
    assert path.read_bytes() == (reference / "metrics.jsonl").read_bytes()
    assert (run_dir / "evals.json").read_bytes() == (reference / "evals.json").read_bytes()


def test_a_torn_line_before_the_checkpoint_is_refused_with_the_two_ways_on(tmp_path):
    run_dir, extended = _stopped_run(tmp_path)
    path = run_dir / "metrics.jsonl"
    lines = path.read_text().splitlines()
    # 250 updates in windows of 100: the checkpoint carries the last 50 (written early as the last
    # line at the run's end); the line before them, the 200th update's, is one it needs.
    assert [m["updates"] for m in map(json.loads, lines)] == [100, 200, 250]
    lines[-2] = lines[-2][:-20]
    path.write_text("\n".join(lines) + "\n")
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    with pytest.raises(RunRecordError, match="restore the file from a copy") as caught:
        train(extended, run_dir, progress=False, env_factory=make_fake_env)
    message = str(caught.value)
    n = len(lines) - 1
    assert f"line {n}, is damaged" in message and f"head -n {n - 1} {path}" in message
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before


def test_a_torn_last_window_of_a_finished_run_is_computed_again(tmp_path, capsys):
    """The last line of a finished run whose checkpoint carries that window is recomputable."""
    run_dir, extended = _stopped_run(tmp_path)
    path = run_dir / "metrics.jsonl"
    text = path.read_text()
    path.write_text(text[: len(text) - 20])
    train(extended, run_dir, progress=False, env_factory=make_fake_env)
    assert "is rewound with what follows" in capsys.readouterr().err
    reference = tmp_path / "reference"
    train(extended, reference, progress=False, env_factory=make_fake_env)
    assert path.read_bytes() == (reference / "metrics.jsonl").read_bytes()


def _copy_committed(tmp_path: Path) -> Path:
    root = tmp_path / "records"
    target = root / "state-sac" / "cartpole-swingup" / "seed_0"
    shutil.copytree(COMMITTED_RUN, target, ignore=shutil.ignore_patterns("checkpoint*"))
    return root


def test_an_edited_summary_score_is_refused_by_build_and_report_naming_both(tmp_path, capsys):
    root = _copy_committed(tmp_path)
    run_dir = root / "state-sac" / "cartpole-swingup" / "seed_0"
    summary = json.loads((run_dir / "summary.json").read_text())
    true_score = summary["milestones"]["100000"]
    summary["milestones"]["100000"] = true_score + 123
    (run_dir / "summary.json").write_text(json.dumps(summary))
    _, refused = measured_entries([root], skip_refused=True)
    (reason,) = refused.values()
    assert str(true_score + 123) in reason and str(true_score) in reason
    board = tmp_path / "board.json"
    assert main(["leaderboard", "build", str(root), "-o", str(board)]) == 2
    assert not board.exists()
    assert main(["report", str(root), "--random-episodes", "0"]) == 2
    err = capsys.readouterr().err
    assert f"gives {true_score + 123} at 100000 env steps" in err and str(true_score) in err


@pytest.mark.parametrize(
    ("name", "text", "said"),
    [
        ("config.json", '"a string"', "it holds str JSON where an object ({...}) belongs"),
        ("summary.json", "[]", "it holds list JSON where an object ({...}) belongs"),
        ("evals.json", '{"env_steps": 0}', "it holds dict JSON where a list ([...]) belongs"),
        (
            "evals.json",
            '[{"env_steps": 0}, 7]',
            "its item 1 is int JSON where an object ({...}) belongs",
        ),
    ],
)
def test_a_record_file_of_the_wrong_json_shape_is_named_by_every_reader(
    tmp_path, capsys, name, text, said
):
    root = _copy_committed(tmp_path)
    run_dir = root / "state-sac" / "cartpole-swingup" / "seed_0"
    (run_dir / name).write_text(text)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    resume = ["train", "--agent", "state-sac", "--task", "cartpole-swingup", "--run-dir", str(run_dir)]
    for argv in (resume, ["report", str(run_dir), "--random-episodes", "0"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert (
            err
            == f"pisac-bench: error: {run_dir / name} is damaged: {said}; restore it from a copy, or set the run directory aside and train the run again\n"
        )
    assert main(["leaderboard", "build", str(root), "-o", str(tmp_path / "board.json")]) == 2
    assert said in capsys.readouterr().err and not (tmp_path / "board.json").exists()
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before  # nothing written


def _set(entry: dict, key: str, value: object) -> None:
    entry[key] = value


def _set_return(entry: dict, index: int, value: object) -> None:
    entry["returns"][index] = value


@pytest.mark.parametrize(
    ("entry", "edit", "said"),
    [
        (3, lambda e: _set(e, "env_steps", "3000"), "env_steps is '3000', not a whole number >= 0"),
        (
            3,
            lambda e: _set(e, "env_steps", 1000),
            "its env_steps do not follow the entry before's (2000)",
        ),
        (5, lambda e: _set_return(e, 2, None), "episode 2's return is None, not a finite number"),
        (5, lambda e: e.pop("returns"), "returns is None, not a list of episode returns"),
        (7, lambda e: _set(e, "mean_return", "high"), "mean_return is 'high', not a finite number"),
        (7, lambda e: _set(e, "updates", -1), "updates is -1, not a whole number >= 0"),
    ],
)
def test_a_damaged_evaluation_entry_is_named_by_every_reader(tmp_path, capsys, entry, edit, said):
    root = _copy_committed(tmp_path)
    run_dir = root / "state-sac" / "cartpole-swingup" / "seed_0"
    evals = json.loads((run_dir / "evals.json").read_text())
    edit(evals[entry])
    (run_dir / "evals.json").write_text(json.dumps(evals))
    where = f"its entry {entry} (the evaluation at {evals[entry]['env_steps']!r} env steps): {said}"
    _every_reader_refuses(root, run_dir / "evals.json", where, capsys)


def _every_reader_refuses(root: Path, damaged: Path, said: str, capsys) -> None:
    """Resume, report and verify exit 2 with ``damaged``'s message, build refuses; nothing written."""
    run_dir = damaged.parent
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    expected = (
        f"pisac-bench: error: {damaged} is damaged: {said}; restore it from a copy, or set the run "
        "directory aside and train the run again\n"
    )
    resume = ["train", "--agent", "state-sac", "--task", "cartpole-swingup", "--run-dir", str(run_dir)]
    report = ["report", str(run_dir), "--random-episodes", "0"]
    for argv in (resume, report, ["verify", str(run_dir), "--env-steps", "1000"]):
        assert main(argv) == 2
        assert capsys.readouterr().err == expected
    board = root.parent / "board.json"
    assert main(["leaderboard", "build", str(root), "-o", str(board)]) == 2
    assert said in capsys.readouterr().err and not board.exists()
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before  # nothing written


@pytest.mark.parametrize(
    ("key", "value", "said"),
    [
        ("status", 7, "its status is 7, not one of running, finished, failed"),
        ("status", None, "it has no status"),
        ("milestones", [1, 2], "its milestones is [1, 2], not an object of env steps to finite returns"),
        (
            "milestones",
            {"100k": 5.0},
            "its milestones is {'100k': 5.0}, not an object of env steps to finite returns",
        ),
        ("env_steps", 1.5, "its env_steps is 1.5, not a whole number >= 0"),
        (
            "last_eval_mean_return",
            "n/a",
            "its last_eval_mean_return is 'n/a', not a finite number or null",
        ),
    ],
)
def test_a_damaged_summary_field_is_named_by_every_reader(tmp_path, capsys, key, value, said):
    root = _copy_committed(tmp_path)
    run_dir = root / "state-sac" / "cartpole-swingup" / "seed_0"
    summary = json.loads((run_dir / "summary.json").read_text())
    if value is None:
        del summary[key]
    else:
        summary[key] = value
    (run_dir / "summary.json").write_text(json.dumps(summary))
    _every_reader_refuses(root, run_dir / "summary.json", said, capsys)


def test_a_config_whose_identity_is_not_an_object_is_refused_on_resume(tmp_path, capsys):
    root = _copy_committed(tmp_path)
    run_dir = root / "state-sac" / "cartpole-swingup" / "seed_0"
    saved = json.loads((run_dir / "config.json").read_text())
    saved["identity"] = "state-sac"
    (run_dir / "config.json").write_text(json.dumps(saved))
    argv = ["train", "--agent", "state-sac", "--task", "cartpole-swingup", "--run-dir", str(run_dir)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{run_dir / 'config.json'} is damaged: its 'identity' is str, not an object" in err


def test_an_edited_mean_return_is_refused(tmp_path):
    root = _copy_committed(tmp_path)
    run_dir = root / "state-sac" / "cartpole-swingup" / "seed_0"
    evals = json.loads((run_dir / "evals.json").read_text())
    evals[-1]["mean_return"] += 1.0
    (run_dir / "evals.json").write_text(json.dumps(evals))
    with pytest.raises(RunRecordError, match="episode returns average"):
        RunRecord(run_dir).checked_milestones()


def test_entries_carry_their_record_hashes_and_validate_recomputes_them(tmp_path, capsys):
    assert main(["leaderboard", "validate", str(COMMITTED_BOARD), "--records", str(COMMITTED_RUNS)]) == 0
    entry = json.loads(COMMITTED_BOARD.read_text())["entries"][0]
    run = entry["provenance"]["runs"][0]
    assert run["records_sha256"] == record_hashes(COMMITTED_RUNS / run["run_id"])
    root = tmp_path / "records"
    shutil.copytree(COMMITTED_RUNS, root, ignore=shutil.ignore_patterns("checkpoint*"))
    edited = root / run["run_id"] / "evals.json"
    edited.write_text(edited.read_text().replace("\n", "\n ", 1))  # same numbers, other bytes
    capsys.readouterr()
    assert main(["leaderboard", "validate", str(COMMITTED_BOARD), "--records", str(root)]) == 2
    err = capsys.readouterr().err
    assert f"{edited} has sha256" in err and run["records_sha256"]["evals.json"] in err
