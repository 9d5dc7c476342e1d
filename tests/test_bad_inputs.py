"""Bad input through the command line, as a user gives it: options, agent options, devices, run
directories, damaged checkpoints, and leaderboard files.

Each case must exit with status 2 (3 for an agent that breaks the contract) and a message on stderr
that names the input and what is wrong, print no traceback, and leave every file that existed before
byte for byte as it was (and create no run directory).
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import pytest

from pisac_bench.cli import main
from pisac_bench.harness.run.checkpoint import save_checkpoint
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from tests.fakes import make_fake_env

AGENT = "tests.agents.custom_agents:RandomStateAgent"
ROOT = Path(__file__).resolve().parents[1]
VALID_BOARD = ROOT / "leaderboards" / "measured.json"


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _run_cli(args, root, capsys, expected_status):
    """Run the CLI; returns stderr after checking the status, no traceback, and no file touched."""
    before = _files(root)
    try:
        status = main(args)
    except SystemExit as exit_:  # argparse's own errors
        status = exit_.code
    err = capsys.readouterr().err
    assert status == expected_status, err
    assert "Traceback" not in err
    assert _files(root) == before, "a file was written, changed or removed"
    return err


def _train(root, *extra, agent="state-sac", task="cartpole-swingup"):
    return ["train", "--agent", agent, "--task", task, "--root", str(root), "--progress", "off", *extra]


TRAIN_OPTIONS = [
    # (id, extra train arguments, exit status, what the message must say)
    ("unknown task", ["--task", "cheetah-sprint"], 2, ["unknown task 'cheetah-sprint'", "did you mean"]),
    ("unknown agent", ["--agent", "pi-sac"], 2, ["unknown agent 'pi-sac'", "did you mean 'pisac'"]),
    ("env steps words", ["--env-steps", "lots"], 2, ["--env-steps", "cannot read 'lots' as env steps"]),
    ("zero env steps", ["--env-steps", "0"], 2, ["--env-steps", "positive whole number"]),
    ("negative env steps", ["--env-steps=-5k"], 2, ["--env-steps", "positive whole number"]),
    ("fractional env steps", ["--env-steps", "2.5"], 2, ["--env-steps", "positive whole number"]),
    ("negative seed", ["--seed", "-1"], 2, ["seeds must be non-negative ints, got -1"]),
    ("zero eval episodes", ["--eval-episodes", "0"], 2, ["--eval-episodes must be an int >= 1, got 0"]),
    (
        "negative eval workers",
        ["--eval-workers", "-1"],
        2,
        ["--eval-workers must be an int >= 0, got -1"],
    ),
    ("fractional eval workers", ["--eval-workers", "2.5"], 2, ["--eval-workers", "invalid int value"]),
    ("zero action repeat", ["--action-repeat", "0"], 2, ["action_repeat must be an int >= 1, got 0"]),
    ("zero eval interval", ["--eval-every-env-steps", "0"], 2, ["--eval-every-env-steps", "positive"]),
    ("zero checkpoint interval", ["--checkpoint-every-env-steps", "0"], 2, ["positive whole number"]),
    ("zero metrics window", ["--metrics-every-updates", "0"], 2, ["--metrics-every-updates must be"]),
    ("tiny replay", ["--replay-capacity", "1"], 2, ["capacity must be >= 2 slots, got 1"]),
    ("negative updates", ["--updates-per-agent-step", "-1"], 2, ["--updates-per-agent-step must be"]),
    (
        "negative collection",
        ["--initial-collect-agent-steps", "-1"],
        2,
        ["--initial-collect-agent-steps must be an int >= 0"],
    ),
    (
        "negative pretraining",
        ["--pretrain-updates", "-1"],
        2,
        ["--pretrain-updates must be an int >= 0"],
    ),
    ("zero wall time", ["--max-wall-s", "0"], 2, ["--max-wall-s must be > 0 seconds"]),
    ("zero torch threads", ["--torch-threads", "0"], 2, ["--torch-threads must be an int >= 1, got 0"]),
    (
        "task off the table",
        ["--task", "finger-turn_easy"],
        2,
        ["no protocol action repeat", "pass --action-repeat N"],
    ),
    (
        "task off the table, its repeat given",
        ["--task", "finger-turn_easy", "--action-repeat", "2"],
        2,
        ["not a benchmark task: give --initial-collect-agent-steps explicitly"],
    ),
    (
        "video off schedule",
        ["--video-env-steps", "1500"],
        2,
        ["video_env_steps [1500]", "evaluation points"],
    ),
    ("progress mode", ["--progress", "verbose"], 2, ["--progress", "invalid choice"]),
    (
        "budget inside the collection",
        ["--env-steps", "4000"],
        2,
        [
            "4,000 env steps ends inside the initial random collection",
            "1,000 agent steps x action repeat 4 = 4,000 env steps",
            "no gradient step",
            "--env-steps above 4,000",
        ],
    ),  # fmt: skip
    (
        "budget at the end of the collection",
        ["--agent", "pisac", "--env-steps", "4000", "--agent-config", "batch_size=2"],
        2,
        ["ends inside the initial random collection", "no gradient step"],
    ),
    ("portable bf16", ["--numerics", "portable", "--agent-config", "bf16=true"], 2, ["bf16=true"]),
    ("unknown device", ["--device", "tpu9"], 2, ["device 'tpu9' is not a torch device", "cpu, cuda"]),
    ("absent GPU", ["--device", "cuda:7"], 2, ["device 'cuda:7'", "use 'cpu'"]),
    ("unknown option", ["--agent-config", "foo=1"], 2, ["unknown SACConfig options ['foo']"]),
    ("not key=value", ["--agent-config", "bf16"], 2, ["--agent-config", "key=value", "'bf16'"]),
    ("bool as maybe", ["--agent-config", "bf16=maybe"], 2, ["bf16='maybe' must be true or false"]),
    (
        "negative batch",
        ["--agent-config", "batch_size=-1"],
        2,
        ["batch_size=-1 must be a whole number >= 1"],
    ),
    (
        "fractional batch",
        ["--agent-config", "batch_size=2.5"],
        2,
        ["batch_size=2.5 must be a whole number"],
    ),
    ("empty hidden", ["--agent-config", "hidden=[]"], 2, ["hidden=[] must be a non-empty list"]),
    ("zero hidden", ["--agent-config", "hidden=[64,0]"], 2, ["hidden=[64, 0]", "whole number >= 1"]),
    ("short bounds", ["--agent-config", "log_std_bounds=[2]"], 2, ["log_std_bounds=[2]", "2 values"]),
    ("reversed bounds", ["--agent-config", "log_std_bounds=[2,-10]"], 2, ["low < high"]),
    ("zero lr", ["--agent-config", "lr=0"], 2, ["lr=0.0 must be in (0, inf]"]),
    ("discount above 1", ["--agent-config", "gamma=1.5"], 2, ["gamma=1.5 must be in (0, 1]"]),
    ("NaN option", ["--agent-config", "tau=NaN"], 2, ["tau=nan must be a finite number"]),
    (
        "pixel setting for states",
        ["--env-overrides", "frame_stack=4"],
        2,
        ["frame_stack apply to pixel"],
    ),
    ("unknown override", ["--env-overrides", "colour=1"], 2, ["colour"]),
    ("not an agent", ["--agent", "tests.agents.custom_agents:not_a_class"], 2, ["is not a class"]),
    ("no module", ["--agent", "tests.no_such:Agent"], 2, ["cannot import module 'tests.no_such'"]),
]

PIXEL_OPTIONS = [
    ("pisac negative beta", ["--agent-config", "beta=-1"], 2, ["beta=-1.0 must be in [0, inf]"]),
    (
        "pisac mvsp without shifts",
        ["--agent-config", "mvsp=true", "augment=false"],
        2,
        ["mvsp needs augment"],
    ),
    ("pisac smoothing above 1", ["--agent-config", "smoothing_weight=2"], 2, ["smoothing_weight=2.0"]),
    (
        "frame stack 0",
        ["--env-overrides", "frame_stack=0"],
        2,
        ["frame_stack must be an int >= 1, got 0"],
    ),
    ("missing camera", ["--env-overrides", "camera_id=99"], 2, ["camera_id 99 does not exist"]),
]


#: Each case with the agent it is given to: state SAC's options, then PI-SAC's.
OPTION_CASES = [("state-sac", *c) for c in TRAIN_OPTIONS] + [("pisac", *c) for c in PIXEL_OPTIONS]


@pytest.mark.parametrize(
    ("agent", "args", "status", "says"),
    [(c[0], *c[2:]) for c in OPTION_CASES],
    ids=[c[1] for c in OPTION_CASES],
)
def test_bad_train_options_are_refused_before_anything_is_written(
    tmp_path, capsys, agent, args, status, says
):
    err = _run_cli(_train(tmp_path, *args, agent=agent), tmp_path, capsys, status)
    for text in says:
        assert text in err, err
    assert list(tmp_path.iterdir()) == [], "no run directory is created"


def test_an_agent_whose_constructor_breaks_is_an_agent_error(tmp_path, capsys):
    err = _run_cli(
        _train(tmp_path, agent="tests.agents.custom_agents:BrokenConstructorAgent"), tmp_path, capsys, 3
    )
    assert "constructing agent" in err and "RuntimeError: out of GPU memory" in err


# ------------------------------------------------------------------ run directories and checkpoints
FINISHED = RunConfig(
    agent=AGENT, task="cartpole-swingup", budget_env_steps=2000, initial_collect_agent_steps=200,
    eval_episodes=2,
)  # fmt: skip


@pytest.fixture
def finished_run(tmp_path):
    """A finished run (fake env) with its final checkpoint; extending it needs the checkpoint."""
    run_dir = tmp_path / "run"
    assert train(FINISHED, run_dir, progress=False, env_factory=make_fake_env)["status"] == "finished"
    return run_dir


def _extend(run_dir):
    return [
        "train", "--agent", AGENT, "--task", "cartpole-swingup", "--run-dir", str(run_dir),
        "--env-steps", "4000", "--initial-collect-agent-steps", "200", "--eval-episodes", "2",
        "--progress", "off",
    ]  # fmt: skip


def _truncate(path):
    path.write_bytes(path.read_bytes()[:100])


def _flip(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _pickle_payload(checkpoint):
    """A state.pt that runs code when unpickled, with a manifest that matches it."""

    class Payload:
        def __reduce__(self):
            return (print, ("PWNED: this code should never run",))

    state = checkpoint / "state.pt"
    state.write_bytes(pickle.dumps({"loop": Payload()}))
    import hashlib

    manifest = json.loads((checkpoint / "manifest.json").read_text())
    manifest["state.pt"] = {
        "bytes": state.stat().st_size,
        "sha256": hashlib.sha256(state.read_bytes()).hexdigest(),
    }
    (checkpoint / "manifest.json").write_text(json.dumps(manifest))


DAMAGES = {
    "truncated state.pt": (lambda c: _truncate(c / "state.pt"), ["state.pt", "truncated or altered"]),
    "flipped byte in frames.npy": (lambda c: _flip(c / "frames.npy"), ["frames.npy", "corrupt"]),
    "garbage manifest.json": (
        lambda c: (c / "manifest.json").write_text("{garbage"),
        ["manifest.json", "unreadable"],
    ),
    "manifest.json not UTF-8": (
        lambda c: (c / "manifest.json").write_bytes(b"\xff\xfe{"),
        ["manifest.json", "unreadable", "can't decode byte 0xff"],
    ),
    "manifest.json a list": (
        lambda c: (c / "manifest.json").write_text("[]"),
        ["manifest.json has no entry for state.pt"],
    ),
    "pickle payload in state.pt": (_pickle_payload, ["cannot be read"]),
    "deleted frames.npy": (lambda c: (c / "frames.npy").unlink(), ["frames.npy", "missing"]),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_damaged_checkpoint_never_changes_its_run(finished_run, capsys, damage):
    damage_fn, says = DAMAGES[damage]
    damage_fn(finished_run / "checkpoint")
    err = _run_cli(_extend(finished_run), finished_run.parent, capsys, 2)
    for text in says:
        assert text in err, err
    assert "PWNED" not in err and "PWNED" not in capsys.readouterr().out
    # Both ways on are named: restart from scratch, or discard the run.
    assert "to restart the run from scratch" in err and "to discard it" in err
    assert json.loads((finished_run / "summary.json").read_text())["status"] == "finished"


def test_a_run_directory_of_another_run_is_refused(finished_run, capsys):
    args = _extend(finished_run)
    args[args.index("cartpole-swingup")] = "reacher-easy"
    err = _run_cli(args, finished_run.parent, capsys, 2)
    assert (
        "holds another run" in err
        and "task: directory has 'cartpole-swingup', asked 'reacher-easy'" in err
    )


@pytest.mark.parametrize("name", ["config.json", "summary.json", "evals.json"])
@pytest.mark.parametrize("damage", [b'{"status": ', b"\xff\xfe\x00 not UTF-8"])
def test_a_damaged_record_file_is_named(finished_run, capsys, name, damage):
    (finished_run / name).write_bytes(damage)
    err = _run_cli(_extend(finished_run), finished_run.parent, capsys, 2)
    assert f"{finished_run / name} is damaged: not readable JSON" in err


def test_a_checkpoint_of_another_shape_is_refused(finished_run, capsys):
    """A checkpoint whose agent state does not fit the agent (another run's files copied in)."""
    checkpoint = finished_run / "checkpoint"
    import numpy as np

    save_checkpoint(checkpoint, {"loop": {"no_such_counter": 1}}, np.zeros(3, np.float32))
    err = _run_cli(_extend(finished_run), finished_run.parent, capsys, 2)
    assert "cannot load the checkpoint's state" in err and "to restart the run from scratch" in err


# --------------------------------------------------------------------------- leaderboard files
def _board(tmp_path, edit):
    data = json.loads(VALID_BOARD.read_text())
    edit(data)
    path = tmp_path / "board.json"
    path.write_text(json.dumps(data))
    return path


def _entry(index=0, **changes):
    def edit(data):
        data["entries"][index].update(changes)

    return edit


BOARDS = {
    "nested 100000 deep": (lambda p: p.write_text("[" * 100_000 + "]" * 100_000), ["nested too deeply"]),
    "nested 40 deep": (lambda p: p.write_text("[" * 40 + "]" * 40), ["nested 40 levels deep"]),
    "over 32 MB": (lambda p: p.write_text(" " * (33 * 1024 * 1024)), ["leaderboard files are at most"]),
    "not UTF-8": (lambda p: p.write_bytes(b"\xff\xfe{}"), ["not UTF-8"]),
}

BOARD_EDITS = {
    "mean above the task's largest return": (
        _entry(mean=5000.0),
        [
            "$.entries[0].mean: 5000.0 is greater than the maximum of 1000",
            "an episode returns between 0 and 1000",
        ],
    ),
    "negative score": (
        lambda d: d["entries"][0]["scores"][0].update(score=-5.0),
        ["$.entries[0].scores[0].score: -5.0 is less than the minimum of 0", "env steps x a reward"],
    ),
    "std larger than any return": (_entry(std=2000.0), ["$.entries[0].std"]),
    "n_seeds against the scores": (_entry(n_seeds=7), ["$.entries[0].n_seeds", "is 7 but there are 5"]),
    "mean against the scores": (_entry(mean=100.0), ["$.entries[0].mean", "per-seed scores' mean"]),
    "unknown field": (_entry(colour="red"), ["$.entries[0]", "Additional properties"]),
    "schema version": (lambda d: d.update(schema_version="9.9"), ["$.schema_version"]),
    "duplicate entry": (lambda d: d["entries"].append(d["entries"][0]), ["duplicate of $.entries[0]"]),
    "unknown task": (_entry(task="cheetah-sprint"), ["$.entries[0].task", "cheetah-sprint"]),
    "budget not a milestone": (_entry(budget_env_steps=123), ["$.entries[0].budget_env_steps"]),
}


@pytest.mark.parametrize("case", list(BOARDS))
def test_a_malformed_leaderboard_file_is_refused(tmp_path, capsys, case):
    write, says = BOARDS[case]
    path = tmp_path / "board.json"
    write(path)
    err = _run_cli(["leaderboard", "validate", str(path)], tmp_path, capsys, 2)
    for text in says:
        assert text in err, err


@pytest.mark.parametrize("case", list(BOARD_EDITS))
def test_an_inconsistent_leaderboard_entry_is_refused(tmp_path, capsys, case):
    edit, says = BOARD_EDITS[case]
    path = _board(tmp_path, edit)
    err = _run_cli(["leaderboard", "validate", str(path)], tmp_path, capsys, 2)
    for text in says:
        assert text in err, err
    # Rendering it is refused the same way, and a build never merges into it.
    _run_cli(["leaderboard", "render", str(path)], tmp_path, capsys, 2)


def test_nan_in_a_leaderboard_is_refused(tmp_path, capsys):
    path = tmp_path / "board.json"
    path.write_text(VALID_BOARD.read_text().replace('"mean": 857.2496480821343', '"mean": NaN', 1))
    err = _run_cli(["leaderboard", "validate", str(path)], tmp_path, capsys, 2)
    assert "NaN is not a number JSON allows" in err
