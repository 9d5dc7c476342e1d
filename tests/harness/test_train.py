"""The train loop: counts, schedule, record files, failure paths (on the fake env of tests/fakes.py)."""

import functools
import json

import numpy as np
import pytest

from pisac_bench.harness.records.run_record import RunRecord, RunRecordError
from pisac_bench.harness.run.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from pisac_bench.harness.run.train import TrainingFailed
from pisac_bench.harness.run.train import train as train_on
from tests.fakes import make_fake_env, small_run_config

M = "tests.agents.custom_agents"
train = functools.partial(train_on, env_factory=make_fake_env)


def _config(agent=f"{M}:CountingPretrainAgent", **kw):
    """:func:`small_run_config` with ``agent`` at seed 0: 100 random agent steps, then the
    protocol's 2 updates per agent step at batch 8; a checkpoint every 2000 env steps."""
    base = dict(
        agent=agent,
        seed=0,
        initial_collect_agent_steps=100,
        updates_per_agent_step=None,
        eval_workers=None,
        checkpoint_every_env_steps=2000,
        agent_config={"batch_size": 8},
        device=None,
    )
    return small_run_config(**{**base, **kw})


@pytest.fixture
def seen(monkeypatch):
    """Holds the run's agent (key "agent") once the run closes."""
    from pisac_bench.harness.run.setup import Run

    holder = {}
    original_close = Run.close

    def spy_close(self):
        holder["agent"] = self.built.agent
        original_close(self)

    monkeypatch.setattr(Run, "close", spy_close)
    return holder


def test_loop_counts_schedule_and_record(tmp_path, seen):
    summary = train(_config(), tmp_path / "run")
    agent = seen["agent"]
    # cartpole-swingup: action repeat 4, 2 updates per agent step, eval every 1000 env steps.
    assert summary["status"] == "finished"
    assert summary["env_steps"] == 4000 and summary["agent_steps"] == 1000
    assert agent.pretrained == 7
    assert agent.updates == summary["updates"] == (1000 - 100) * 2
    assert agent.acts == 1000 - 100  # the collection uses random actions, not the agent
    record = RunRecord(tmp_path / "run")
    evals = record.evals()
    assert [e["env_steps"] for e in evals] == [0, 1000, 2000, 3000, 4000]
    assert [e["agent_steps"] for e in evals] == [0, 250, 500, 750, 1000]
    assert all(len(e["returns"]) == 2 and e["mean_return"] == np.mean(e["returns"]) for e in evals)
    assert not any(e["milestone"] for e in evals)
    config = record.config()
    assert config["resolved"]["action_repeat"] == 4 and config["resolved"]["updates_per_agent_step"] == 2
    assert config["protocol"]["version"] == "1.0" and len(config["protocol"]["hash"]) == 16
    assert "eval_episodes 2 != protocol 10" in config["off_protocol_reasons"]
    assert config["versions"]["torch"] and config["device"] == "cpu"
    metrics = record.metrics()
    assert metrics[-1]["updates"] == 1800 and metrics[-1]["pretrain_updates"] == 7
    assert (tmp_path / "run" / "checkpoint" / "manifest.json").exists()
    # A finished run is left alone.
    before = record.summary_path.read_text()
    assert train(_config(), tmp_path / "run")["status"] == "finished"
    assert record.summary_path.read_text() == before


def test_pretrain_override_is_counted_and_marked_off_protocol(tmp_path, seen):
    train(_config(budget_env_steps=1000, pretrain_updates=3), tmp_path / "run")
    assert seen["agent"].pretrained == 3
    config = RunRecord(tmp_path / "run").config()
    assert config["resolved"]["pretrain_updates"] == 3
    assert "pretrain_updates 3 != agent's 7" in config["off_protocol_reasons"]
    with pytest.raises(ValueError, match="pretrain_updates must be an int >= 0"):
        train(_config(pretrain_updates=-1), tmp_path / "other")


def test_milestone_is_marked(tmp_path):
    config = _config(
        budget_env_steps=100_000, eval_every_env_steps=50_000, initial_collect_agent_steps=24_990
    )
    summary = train(config, tmp_path / "run")
    evals = RunRecord(tmp_path / "run").evals()
    assert [e["env_steps"] for e in evals] == [0, 50_000, 100_000]
    assert [e["milestone"] for e in evals] == [False, False, True]
    assert summary["milestones"] == {"100000": evals[-1]["mean_return"]}


@pytest.mark.parametrize(
    ("agent", "message"),
    [
        ("NaNActionAgent", "non-finite action"),
        ("WrongShapeAgent", r"action of shape \(3,\)"),
        ("RaisingAgent", "update raised KeyError"),
        ("NaNAfterAgent", "non-finite training metrics"),
        ("UnsaveableStateAgent", "state_dict returned state that a checkpoint cannot hold"),
        ("GeneratorStateAgent", "checkpoint cannot hold: it cannot be read back"),
    ],
)
def test_broken_agent_fails_the_run_with_its_reason(tmp_path, agent, message):
    run_dir = tmp_path / "run"
    with pytest.raises(TrainingFailed, match=message):
        train(_config(agent=f"{M}:{agent}", metrics_every_updates=10), run_dir)
    record = RunRecord(run_dir)
    summary = record.summary()
    assert summary["status"] == "failed" and "agent error" in summary["reason"]
    assert "Traceback (most recent call last)" in (run_dir / "traceback.txt").read_text()
    if agent in ("RaisingAgent", "NaNAfterAgent", "UnsaveableStateAgent", "GeneratorStateAgent"):
        # (the others fail in the first evaluation; a state at the first checkpoint, after some)
        assert record.evals()[0]["env_steps"] == 0, "what was written before the failure is kept"
    if "State" in agent:  # refused before a checkpoint is written
        assert not (run_dir / "checkpoint").exists() and not (run_dir / "checkpoint.tmp").exists()
    assert record.config()["identity"]["agent"] == f"{M}:{agent}"


def test_run_dir_of_another_run_is_refused_untouched(tmp_path):
    run_dir = tmp_path / "run"
    train(_config(budget_env_steps=2000), run_dir)
    files = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    with pytest.raises(
        RunRecordError,
        match="holds another run.*task: directory has 'cartpole-swingup', asked 'reacher-easy'",
    ):
        train(_config(task="reacher-easy", budget_env_steps=2000), run_dir)
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == files


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_damaged_checkpoint_is_a_clear_error(tmp_path, damage):
    run_dir = tmp_path / "run"
    config = _config(budget_env_steps=4000)
    train(dataclass_replace(config, budget_env_steps=2000), run_dir)
    target = run_dir / "checkpoint" / ("state.pt" if damage != "delete" else "frames.npy")
    evals_before = (run_dir / "evals.json").read_text()
    if damage == "flip":
        data = bytearray(target.read_bytes())
        data[len(data) // 2] ^= 0xFF
        target.write_bytes(bytes(data))
    elif damage == "truncate":
        target.write_bytes(target.read_bytes()[:100])
    else:
        target.unlink()
    expected = {"flip": "corrupt", "truncate": "truncated", "delete": "missing"}[damage]
    files = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    with pytest.raises(CheckpointError, match=expected) as error:
        train(config, run_dir)  # extending the finished run needs its checkpoint
    assert "to restart the run from scratch" in str(error.value)
    # The record is left as it was: the finished run stays finished, its files byte for byte.
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == files
    assert RunRecord(run_dir).status() == "finished"
    assert (run_dir / "evals.json").read_text() == evals_before


def dataclass_replace(config, **kw):
    import dataclasses

    return dataclasses.replace(config, **kw)


def test_budget_can_be_extended(tmp_path):
    # Windows of 300 updates: the 2000-env-step run ends 200 updates into one, which it writes
    # early; the extension takes that window back from the checkpoint.
    run_dir, whole_dir = tmp_path / "run", tmp_path / "whole"
    train(_config(budget_env_steps=2000, metrics_every_updates=300), run_dir)
    assert RunRecord(run_dir).metrics()[-1]["updates"] == 800
    summary = train(_config(budget_env_steps=4000, metrics_every_updates=300), run_dir)
    assert summary["env_steps"] == 4000
    assert [e["env_steps"] for e in RunRecord(run_dir).evals()] == [0, 1000, 2000, 3000, 4000]
    assert json.loads((run_dir / "config.json").read_text())["config"]["budget_env_steps"] == 4000
    whole = train(_config(budget_env_steps=4000, metrics_every_updates=300), whole_dir)
    assert summary["agent_state_sha256"] == whole["agent_state_sha256"]
    assert RunRecord(run_dir).metrics() == RunRecord(whole_dir).metrics()


def test_resuming_with_another_thread_count_warns(tmp_path, capsys):
    run_dir = tmp_path / "run"
    train(_config(budget_env_steps=2000, torch_threads=1), run_dir)
    train(_config(budget_env_steps=3000, torch_threads=1), run_dir)
    assert "torch thread" not in capsys.readouterr().err
    summary = train(_config(budget_env_steps=4000, torch_threads=2), run_dir)
    err = capsys.readouterr().err
    assert "trained with 1 torch thread(s) and continues with 2" in err
    assert "--torch-threads 1" in err
    assert summary["status"] == "finished" and summary["env_steps"] == 4000


def test_a_runs_thread_count_holds_for_the_run_only(tmp_path):
    import torch

    before = torch.get_num_threads()
    wanted = 2 if before == 1 else 1
    summary = train(_config(budget_env_steps=1000, torch_threads=wanted), tmp_path / "run")
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    assert recorded["torch_threads"] == wanted, "the run trained with its own count"
    assert summary["status"] == "finished"
    assert torch.get_num_threads() == before, "and the caller got its count back"


def test_a_finished_run_without_its_checkpoint_is_extended_from_scratch(tmp_path, capsys):
    import shutil

    from pisac_bench.harness.records.run_record import find_runs

    run_dir = tmp_path / "run"
    train(_config(budget_env_steps=2000), run_dir)
    earlier = RunRecord(run_dir).evals()
    shutil.rmtree(RunRecord(run_dir).checkpoint_dir)  # e.g. the 500k sweep on a fresh machine
    summary = train(_config(budget_env_steps=4000), run_dir)
    assert summary["status"] == "finished" and summary["env_steps"] == 4000
    assert "finished at 2000 env steps without a final checkpoint" in capsys.readouterr().err
    evals = RunRecord(run_dir).evals()
    assert [e["env_steps"] for e in evals] == [0, 1000, 2000, 3000, 4000]
    assert evals[:3] == earlier  # the seeded rerun repeats the earlier evaluations
    (kept,) = [p for p in run_dir.iterdir() if p.name.startswith("superseded-")]
    assert RunRecord(kept).evals() == earlier and RunRecord(kept).status() == "finished"
    assert find_runs([tmp_path]) == [run_dir]


def test_bad_config_writes_nothing(tmp_path):
    with pytest.raises(ValueError, match="unknown task"):
        train(_config(task="cheetah-sprint"), tmp_path / "run")
    with pytest.raises(ValueError, match="unknown agent"):
        train(_config(agent="pi-sac"), tmp_path / "run")
    with pytest.raises(ValueError, match="eval_episodes must be"):
        train(_config(eval_episodes=0), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"eval_episodes": 0}, "eval_episodes must be"),
        ({"budget_env_steps": 0}, "budget_env_steps must be"),
        ({"env_overrides": {"frame_stack": 4}}, "frame_stack"),
        ({"video_env_steps": (1500,)}, "not evaluation points"),
        ({"agent": "sac", "agent_config": {"batchsize": 8}}, "unknown SACConfig options"),
        ({"agent": "pisac", "agent_config": {"beta": "high"}}, "refused its options"),
        ({"init_representation": "runs/x", "agent": "sac"}, "cannot start from a frozen"),
    ],
)
def test_bad_input_builds_no_env(tmp_path, changes, message):
    """Refused before any env (MuJoCo, a renderer) exists: the factory is never called."""
    built = []

    def counting_factory(*args, **kwargs):
        built.append(args)
        return make_fake_env(*args, **kwargs)

    with pytest.raises(ValueError, match=message):
        train_on(_config(**changes), tmp_path / "run", env_factory=counting_factory)
    assert built == [] and not (tmp_path / "run").exists()


def test_video_is_the_first_evaluation_episode(tmp_path):
    cv2 = pytest.importorskip("cv2", reason="evaluation videos need opencv-python-headless")
    train(_config(budget_env_steps=2000, video_env_steps=(2000,)), tmp_path / "run")
    evals = RunRecord(tmp_path / "run").evals()
    assert "video" not in evals[1] and evals[2]["video"] == "videos/eval_00002000_env_steps.mp4"
    capture = cv2.VideoCapture(str(tmp_path / "run" / evals[2]["video"]))
    frames = 0
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        assert frame.shape == (240, 320, 3) and frame.std() > 0
        frames += 1
    assert frames == 1000 // 4 + 1  # the reset, then one frame per agent step
    # The video's episode is the evaluation's first (same seed, deterministic policy).
    assert evals[2]["video_return"] == pytest.approx(evals[2]["returns"][0], abs=1e-9)


def test_video_points_must_be_evaluation_points(tmp_path):
    with pytest.raises(ValueError, match=r"video_env_steps \[1500\] are not evaluation points"):
        train(_config(budget_env_steps=2000, video_env_steps=(1500,)), tmp_path / "run")


def test_tensorboard_logs_evaluations(tmp_path):
    pytest.importorskip("tensorboard", reason="TensorBoard logging needs the tensorboard package")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train(_config(budget_env_steps=1000, tensorboard=True), tmp_path / "run")
    events = EventAccumulator(str(tmp_path / "run" / "tensorboard"))
    events.Reload()
    evals = RunRecord(tmp_path / "run").evals()
    logged = [(e.step, e.value) for e in events.Scalars("eval/mean_return")]
    assert logged == [(e["env_steps"], pytest.approx(e["mean_return"], rel=1e-6)) for e in evals]


def test_wall_time_limit_stops_checkpointed_and_the_rerun_continues(tmp_path):
    # Windows of 250 updates and pre-training steps: the stop (300 updates and 7 pre-training
    # steps, at 1000 env steps) falls inside the second one.
    windows = {"metrics_every_updates": 250}
    expected = train(_config(**windows), tmp_path / "whole")
    stopped = train(_config(max_wall_s=1e-3, **windows), tmp_path / "cut")
    assert stopped["status"] == "running" and "wall-time limit" in stopped["reason"]
    assert stopped["env_steps"] == 1000  # the first episode end (1000 env steps)
    assert "agent_state_sha256" not in stopped
    lines = RunRecord(tmp_path / "cut").metrics()
    assert [m["updates"] + m["pretrain_updates"] for m in lines] == [250]
    resumed = train(_config(**windows), tmp_path / "cut")
    assert resumed["status"] == "finished"
    assert RunRecord(tmp_path / "cut").evals() == RunRecord(tmp_path / "whole").evals()
    assert resumed["agent_state_sha256"] == expected["agent_state_sha256"]
    assert RunRecord(tmp_path / "cut").metrics() == RunRecord(tmp_path / "whole").metrics()
    with pytest.raises(ValueError, match="max_wall_s must be > 0"):
        train(_config(max_wall_s=0), tmp_path / "bad")


def _collection_of_one_episode(**kw):
    """The collection ends with the first episode (250 agent steps, 1000 env steps, an evaluation
    point), as on every row of the protocol's table; then 250 pre-training steps."""
    return _config(initial_collect_agent_steps=250, pretrain_updates=250, **kw)


def test_a_stop_inside_the_pretraining_is_checkpointed_and_the_reruns_finish_it_exactly(tmp_path):
    expected = train(_collection_of_one_episode(), tmp_path / "whole")
    whole = RunRecord(tmp_path / "whole")
    run_dir = tmp_path / "cut"
    stops = []
    for _ in range(4):  # 1e-3 s: each rerun makes one chunk of PRETRAIN_CHUNK_UPDATES, then stops
        stopped = train(_collection_of_one_episode(max_wall_s=1e-3), run_dir)
        assert stopped["status"] == "running" and stopped["env_steps"] == 1000
        state, _ = load_checkpoint(run_dir / "checkpoint")
        stops.append((state["loop"]["pretrain_updates"], stopped["reason"]))
    assert [done for done, _ in stops] == [0, 100, 200, 250]
    assert (
        "wall-time limit of 0.001 s during the pre-training (0 of 250 steps done) at 1000" in stops[0][1]
    )
    assert "(the next chunk of pre-training steps would end past the limit; checkpointed)" in stops[0][1]
    assert "(200 of 250 steps done)" in stops[2][1]
    assert "at 1000 env steps" in stops[3][1] and "the next episode would end" in stops[3][1]
    # The evaluation at the collection's end follows its pre-training, as in the run that never stopped.
    assert [e["env_steps"] for e in RunRecord(run_dir).evals()] == [0, 1000]
    assert RunRecord(run_dir).evals() == whole.evals()[:2]
    finished = train(_collection_of_one_episode(), run_dir)
    assert finished["agent_state_sha256"] == expected["agent_state_sha256"]
    assert RunRecord(run_dir).evals() == whole.evals()
    assert RunRecord(run_dir).metrics() == whole.metrics()


def test_a_rerun_after_a_kill_past_the_pretrainings_evaluation_does_not_evaluate_twice(tmp_path):
    """Killed after the pre-training's evaluation was written, before the next checkpoint: the
    checkpoint from inside the pre-training is the last, and its rerun makes that evaluation again."""
    import shutil

    expected = train(_collection_of_one_episode(), tmp_path / "whole")
    run_dir = tmp_path / "run"
    train(_collection_of_one_episode(max_wall_s=1e-3), run_dir)  # stops before the first chunk
    inside = tmp_path / "checkpoint-inside-pretraining"
    shutil.copytree(run_dir / "checkpoint", inside)
    for _ in range(3):
        train(_collection_of_one_episode(max_wall_s=1e-3), run_dir)
    assert [e["env_steps"] for e in RunRecord(run_dir).evals()] == [0, 1000]
    shutil.rmtree(run_dir / "checkpoint")
    shutil.copytree(inside, run_dir / "checkpoint")  # what the kill leaves: the older checkpoint
    finished = train(_collection_of_one_episode(), run_dir)
    assert finished["agent_state_sha256"] == expected["agent_state_sha256"]
    assert RunRecord(run_dir).evals() == RunRecord(tmp_path / "whole").evals()


def test_ctrl_c_inside_the_pretraining_stops_at_the_next_chunk(tmp_path, monkeypatch):
    from pisac_bench.harness.run import train as train_module
    from pisac_bench.harness.run.interrupt import RunInterrupted

    original = train_module._Session.updates

    def updates_then_ctrl_c(self, count, pretrain):
        original(self, count, pretrain)
        if pretrain:
            self.stop.requested = True  # what the first SIGINT's handler sets

    monkeypatch.setattr(train_module._Session, "updates", updates_then_ctrl_c)
    with pytest.raises(RunInterrupted, match=r"after Ctrl-C during the pre-training \(100 of 250 steps"):
        train(_collection_of_one_episode(), tmp_path / "run")
    assert RunRecord(tmp_path / "run").status() == "running"
    assert load_checkpoint(tmp_path / "run" / "checkpoint")[0]["loop"]["pretrain_updates"] == 100
    monkeypatch.undo()
    expected = train(_collection_of_one_episode(), tmp_path / "whole")
    assert (
        train(_collection_of_one_episode(), tmp_path / "run")["agent_state_sha256"]
        == (expected["agent_state_sha256"])
    )


def test_a_long_pretraining_prints_a_progress_line_every_1000_steps(tmp_path, capsys):
    config = _config(initial_collect_agent_steps=250, pretrain_updates=2500, budget_env_steps=2000)
    train(config, tmp_path / "run", progress="lines")
    lines = [line for line in capsys.readouterr().err.splitlines() if "pre-training" in line]
    shown = [line.split("pre-training ")[1].split(" steps")[0] for line in lines]
    assert shown == ["1,000/2,500", "2,000/2,500", "2,500/2,500"]
    assert lines[0].startswith(f"{M}:CountingPretrainAgent cartpole-swingup seed 0: pre-training")
    assert " s a step, about " in lines[0] and lines[-1].endswith("about 0 min left")


def test_a_checkpoint_without_a_metrics_window_still_resumes(tmp_path):
    """A checkpoint written before checkpoints carried the metrics window (such a run wrote the
    window as a line when it checkpointed) resumes exactly, its windows counted from the stop."""
    windows = {"metrics_every_updates": 250}
    expected = train(_config(**windows), tmp_path / "whole")
    train(_config(max_wall_s=1e-3, **windows), tmp_path / "cut")
    checkpoint = tmp_path / "cut" / "checkpoint"
    state, frames = load_checkpoint(checkpoint)
    assert len(state.pop("metrics_window")) == 57  # 307 updates and pre-training steps, less 250
    save_checkpoint(checkpoint, state, frames)
    resumed = train(_config(**windows), tmp_path / "cut")
    assert resumed["agent_state_sha256"] == expected["agent_state_sha256"]
    assert RunRecord(tmp_path / "cut").evals() == RunRecord(tmp_path / "whole").evals()
    totals = [m["updates"] + m["pretrain_updates"] for m in RunRecord(tmp_path / "cut").metrics()]
    assert totals[:3] == [250, 557, 807]


def test_a_run_without_its_checkpoint_starts_over_and_keeps_the_earlier_record(tmp_path, capsys):
    import shutil

    from pisac_bench.harness.records.run_record import find_runs

    run_dir = tmp_path / "run"
    stopped = train(_config(max_wall_s=1e-3), run_dir)
    assert stopped["status"] == "running"
    earlier = RunRecord(run_dir).evals()
    shutil.rmtree(RunRecord(run_dir).checkpoint_dir)  # e.g. a fresh machine without the checkpoint
    finished = train(_config(), run_dir)
    assert finished["status"] == "finished"
    assert "starts over" in capsys.readouterr().err
    (kept,) = [p for p in run_dir.iterdir() if p.name.startswith("superseded-")]
    assert RunRecord(kept).evals() == earlier and RunRecord(kept).status() == "running"
    assert find_runs([tmp_path]) == [run_dir]  # the superseded try is not read as a run


def test_progress_lines_are_one_per_evaluation(tmp_path, capsys):
    train(_config(), tmp_path / "run", progress="lines")
    lines = [line for line in capsys.readouterr().err.splitlines() if " env steps (" in line]
    evals = RunRecord(tmp_path / "run").evals()
    assert len(lines) == len(evals) == 5
    for line, entry in zip(lines, evals, strict=True):
        assert line.startswith(f"{M}:CountingPretrainAgent cartpole-swingup seed 0: ")
        assert f" {entry['env_steps']:,}/4,000 env steps " in line
        assert f"eval return {entry['mean_return']:.1f}" in line
    # No training before the first evaluation, hence no speed or time left; then both.
    assert "agent steps/s" not in lines[0] and "min left" not in lines[0]
    assert all("training agent steps/s, about " in line for line in lines[1:])
    assert lines[-1].endswith("about 0 min left")
    train(_config(), tmp_path / "quiet", progress="off")
    assert " env steps (" not in capsys.readouterr().err


def test_unknown_progress_mode_writes_nothing(tmp_path):
    with pytest.raises(ValueError, match="progress must be one of"):
        train(_config(), tmp_path / "run", progress="verbose")
    assert not (tmp_path / "run").exists()


def test_a_run_is_not_continued_on_another_device_type(tmp_path):
    """A checkpoint's random generators belong to its device type: another one is refused, the
    record untouched (here the record claims CUDA; on a GPU machine the same holds the other way)."""
    run_dir = tmp_path / "run"
    stopped = train(_config(max_wall_s=1e-3), run_dir)
    assert stopped["status"] == "running"
    config = json.loads((run_dir / "config.json").read_text())
    config["device"] = "cuda:0"
    (run_dir / "config.json").write_text(json.dumps(config))
    files = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    with pytest.raises(
        RunRecordError, match=r"trained on cuda:0; it continues only there.*--device cuda:0"
    ):
        train(_config(), run_dir)
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == files
