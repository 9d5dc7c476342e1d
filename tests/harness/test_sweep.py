"""Sweeps: the local pool runs a grid; re-running skips finished runs; the Ray backend.

The runs use the fake env of tests/fakes.py, but for the kill test (the CLI, real envs).
"""

import functools
from pathlib import Path

import pytest

from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.sweep import default_run_dir, plan_sweep
from pisac_bench.harness.run.sweep import run_sweep as run_sweep_on
from tests.fakes import make_fake_env

run_sweep = functools.partial(run_sweep_on, env_factory=make_fake_env)

AGENT = "tests.agents.custom_agents:CountingPretrainAgent"
TEMPLATE = RunConfig(
    agent=AGENT,
    task="cartpole-swingup",
    budget_env_steps=2000,
    initial_collect_agent_steps=100,
    eval_episodes=1,
    agent_config={"batch_size": 8},
)


def _plan(root):
    return plan_sweep([AGENT], ["cartpole-swingup", "reacher-easy"], [0, 1], TEMPLATE, root)


def test_local_sweep_and_rerun_after_interruption(tmp_path):
    plan = _plan(tmp_path)
    assert len(plan) == 4
    # An "interrupted" sweep: only the first two runs completed.
    first = run_sweep(plan[:2], backend="local", workers=2)
    assert sorted(r.outcome for r in first) == ["finished", "finished"]
    results = run_sweep(plan, backend="local", workers=2)
    outcomes = {(r.task, r.seed): r.outcome for r in results}
    assert outcomes == {
        ("cartpole-swingup", 0): "skipped",
        ("cartpole-swingup", 1): "skipped",
        ("reacher-easy", 0): "finished",
        ("reacher-easy", 1): "finished",
    }
    for _, run_dir in plan:
        assert RunRecord(run_dir).status() == "finished"
        assert run_dir.parts[-3:-1] == (AGENT.replace(":", "_"), run_dir.parts[-2])


def test_a_run_extended_to_a_larger_budget_is_reported_as_stopped_or_finished(tmp_path):
    import dataclasses

    def sweep(**changes):
        template = dataclasses.replace(TEMPLATE, **changes)
        (result,) = run_sweep(plan_sweep([AGENT], ["cartpole-swingup"], [0], template, tmp_path))
        return result

    first = sweep(budget_env_steps=1000)
    assert first.outcome == "finished" and first.detail == ""  # no milestone below 100k
    # Extended to 3000 env steps, stopped by the limit after one episode (1000 env steps).
    stopped = sweep(budget_env_steps=3000, max_wall_s=1e-3)
    assert stopped.outcome == "stopped" and "wall-time limit" in stopped.detail
    assert RunRecord(stopped.run_dir).summary()["env_steps"] == 2000
    extended = sweep(budget_env_steps=3000)
    assert extended.outcome == "finished"
    assert RunRecord(extended.run_dir).summary()["env_steps"] == 3000
    assert sweep(budget_env_steps=3000).outcome == "skipped"


def test_a_grid_with_a_run_that_cannot_start_is_refused_before_any_run(tmp_path):
    with pytest.raises(ValueError) as refused:
        plan_sweep(
            [AGENT, "no-such-agent"],
            ["cartpole-swingup", "no-such-task"],
            [0, -1, 0],
            TEMPLATE,
            tmp_path,
        )
    text = str(refused.value)
    # 2 agents x 2 tasks x 3 seeds: only AGENT on cartpole-swingup seed 0 (once) can start.
    assert text.startswith("the sweep was not started: 11 of its 12 runs cannot start")
    assert "no-such-agent cartpole-swingup seed 0, no-such-agent cartpole-swingup seed -1" in text
    assert "unknown agent 'no-such-agent'" in text and "unknown task 'no-such-task'" in text
    assert f"{AGENT} cartpole-swingup seed -1: seeds must be non-negative ints, got -1" in text
    assert f"{AGENT} cartpole-swingup seed 0: given twice (" in text
    assert not any(tmp_path.iterdir())  # nothing written
    import dataclasses

    typo = dataclasses.replace(TEMPLATE, agent_config={"batch_sise": 8})
    with pytest.raises(ValueError, match="unknown .*options \\['batch_sise'\\]"):
        plan_sweep(["state-sac"], ["cartpole-swingup"], [0], typo, tmp_path)


def test_the_cli_refuses_a_bad_grid_with_nothing_written(tmp_path, capsys):
    from pisac_bench.cli import main

    root = tmp_path / "runs"
    argv = ["sweep", "--agents", "state-sac", "sca", "--tasks", "cartpole-swingup", "--seeds", "0"]
    assert main([*argv, "--env-steps", "9k", "--root", str(root)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pisac-bench: error: the sweep was not started: 1 of its 2 runs cannot start")
    assert "sca cartpole-swingup seed 0: unknown agent 'sca'" in err and "Traceback" not in err
    assert not root.exists()
    assert main([*argv[:3], *argv[4:], "--env-steps", "9k", "--root", str(root), "--workers", "0"]) == 2
    out, err = capsys.readouterr()
    assert (
        out == ""
        and err == "pisac-bench: error: --workers must be 1 or more (runs in parallel), got 0\n"
    )
    # A count the run's check refuses is named by the option the user typed, not the field.
    assert main([*argv[:3], *argv[4:], "--eval-episodes", "0", "--root", str(root)]) == 2
    err = capsys.readouterr().err
    assert "state-sac cartpole-swingup seed 0: --eval-episodes must be an int >= 1, got 0" in err
    assert not root.exists()
    assert not root.exists()


def test_failed_run_is_reported_not_raised(tmp_path):
    plan = plan_sweep(
        ["tests.agents.custom_agents:NaNActionAgent"], ["cartpole-swingup"], [0], TEMPLATE, tmp_path
    )
    (result,) = run_sweep(plan)
    assert result.outcome == "failed" and "non-finite action" in result.detail


def test_sweep_runs_write_progress_lines(tmp_path, capsys):
    plan = _plan(tmp_path)
    run_sweep(plan[:2])  # one worker: in this process (pool workers: see the kill test below)
    err = capsys.readouterr().err
    for seed in (0, 1):
        assert f"{AGENT} cartpole-swingup seed {seed}: 0/2,000 env steps (0%), eval return" in err
        assert f"{AGENT} cartpole-swingup seed {seed}: 2,000/2,000 env steps (100%)" in err
    run_sweep(plan[2:3], progress="off")
    assert " env steps (" not in capsys.readouterr().err
    with pytest.raises(ValueError, match="'lines' or 'off'"):
        run_sweep(plan, progress="bar")


@pytest.mark.slow
def test_ray_backend_runs_the_same_grid(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'pisac-bench[ray]')")
    root = str(Path(__file__).resolve().parents[2])  # so Ray's workers import the test agents
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        ignore_reinit_error=True,
        runtime_env={"env_vars": {"PYTHONPATH": root, "MUJOCO_GL": "egl"}},
    )
    try:
        results = run_sweep(_plan(tmp_path), backend="ray")
    finally:
        ray.shutdown()
    assert sorted(r.outcome for r in results) == ["finished"] * 4
    again = run_sweep(_plan(tmp_path), backend="local")
    assert sorted(r.outcome for r in again) == ["skipped"] * 4


def test_unknown_backend(tmp_path):
    with pytest.raises(ValueError, match="backend must be"):
        run_sweep(_plan(tmp_path), backend="slurm")


def test_a_run_stopped_at_its_wall_time_limit_is_reported_as_stopped(tmp_path):
    import dataclasses

    template = dataclasses.replace(TEMPLATE, max_wall_s=1e-3)
    plan = plan_sweep([AGENT], ["cartpole-swingup"], [0], template, tmp_path)
    (result,) = run_sweep(plan, backend="local", workers=1)
    assert result.outcome == "stopped" and "wall-time limit" in result.detail


@pytest.mark.slow  # a sweep's CLI in a subprocess, started and killed (10 s)
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_killing_a_sweep_stops_its_worker_processes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    repo = Path(__file__).resolve().parents[2]
    agent = "tests.agents.custom_agents:RandomStateAgent"
    command = [
        sys.executable, "-m", "pisac_bench.cli", "sweep",
        "--agents", agent,
        "--tasks", "cartpole-swingup", "--seeds", "0", "1", "--env-steps", "1000000",
        "--initial-collect-agent-steps", "100", "--eval-episodes", "1",
        "--workers", "2", "--no-report", "--root", str(tmp_path),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(repo)}
    sweep = subprocess.Popen(command, cwd=repo, env=env, stderr=subprocess.PIPE, text=True)
    evaluated = [  # the evaluation at 0 env steps is saved
        default_run_dir(tmp_path, agent, "cartpole-swingup", seed) / "evals.json" for seed in (0, 1)
    ]
    deadline = time.monotonic() + 120
    while not all(s.exists() for s in evaluated):
        assert sweep.poll() is None, sweep.communicate()[1]
        assert time.monotonic() < deadline, "the runs did not start"
        time.sleep(0.2)
    descendants = _descendants(sweep.pid)
    assert len(descendants) >= 2  # the forkserver and the workers
    sweep.send_signal(signal.SIGTERM)
    _, stderr = sweep.communicate(timeout=60)
    assert sweep.returncode == 130 and "run the same command again" in stderr
    for seed in (0, 1):  # each worker wrote its progress line
        assert f"{agent} cartpole-swingup seed {seed}: 0/1,000,000 env steps (0%)" in stderr
    deadline = time.monotonic() + 30
    while (alive := [p for p in descendants if Path(f"/proc/{p}").exists()]) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.2)
    assert not alive, f"worker processes {alive} outlived the sweep"


def _descendants(pid):
    """The pids of every process below ``pid`` (from /proc)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found
