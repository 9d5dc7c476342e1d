"""One run directory, one owner: a second train on a directory a live process trains is refused at
once, naming the owner; a lock left by a dead process (kill -9) never blocks the resume."""

from __future__ import annotations

import errno
import fcntl
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pisac_bench.harness.records import run_lock
from pisac_bench.harness.records.run_lock import LOCK_NAME, RunDirBusy, lock_owner, own_run_dir
from pisac_bench.harness.run.train import train
from tests.fakes import make_fake_env, small_run_config

ROOT = Path(__file__).resolve().parents[2]

#: A real state-SAC run long enough to be caught training (100k env steps; stopped by kill).
LONG = ["train", "--agent", "state-sac", "--task", "cartpole-swingup", "--env-steps", "100k"]
LONG += ["--initial-collect-agent-steps", "300", "--eval-episodes", "1", "--eval-workers", "0"]
LONG += ["--checkpoint-every-env-steps", "1000", "--agent-config", "batch_size=8"]
LONG += ["--progress", "off", "--torch-threads", "1"]


def _command(*args: str) -> tuple[list[str], dict[str, str]]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    return [sys.executable, "-m", "pisac_bench.cli", *args], env


@pytest.mark.slow
def test_a_second_process_is_refused_and_a_killed_owner_never_blocks_the_resume(tmp_path):
    run_dir = tmp_path / "run"
    command, env = _command(*LONG, "--run-dir", str(run_dir))
    first = subprocess.Popen(command, env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (run_dir / "checkpoint" / "manifest.json").exists():
            assert first.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        assert lock_owner(run_dir)["pid"] == first.pid
        started = time.monotonic()
        second = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
        refused_after_s = time.monotonic() - started
        assert second.returncode == 5, second.stderr
        assert f"pid {first.pid} on host {socket.gethostname()}" in second.stderr
        assert "Traceback" not in second.stderr
        assert refused_after_s < 30  # before any env or agent is built: only the imports
        assert first.poll() is None  # the owner trains on
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    assert (run_dir / LOCK_NAME).exists()  # left behind by the kill, but not held
    resumed = subprocess.run(
        [*command, "--max-wall-s", "1"], env=env, capture_output=True, text=True, timeout=120
    )
    assert resumed.returncode == 0, resumed.stderr
    assert "stopped" in resumed.stdout or "wall-time" in resumed.stdout
    assert not (run_dir / LOCK_NAME).exists()  # released and removed on a clean exit


def test_the_lock_is_exclusive_within_a_process_and_released_on_exit(tmp_path):
    run_dir = tmp_path / "run"
    with own_run_dir(run_dir) as path:
        assert lock_owner(run_dir)["pid"] == os.getpid()
        with pytest.raises(RunDirBusy, match=f"pid {os.getpid()} on host"), own_run_dir(run_dir):
            pass
        assert path.exists()
    assert not run_dir.exists()  # created for the lock and left empty: removed
    run_dir.mkdir()
    with own_run_dir(run_dir):
        pass
    assert run_dir.is_dir() and not any(run_dir.iterdir())  # an existing directory stays


def test_train_refuses_a_directory_another_owner_holds(tmp_path):
    run_dir = tmp_path / "run"
    with own_run_dir(run_dir), pytest.raises(RunDirBusy):
        train(small_run_config(), run_dir, progress=False, env_factory=make_fake_env)
    assert not (run_dir / "config.json").exists()


def test_without_file_locks_a_live_owner_still_holds_and_a_dead_one_is_taken_over(tmp_path, monkeypatch):
    def no_locks(fd, operation):
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(fcntl, "flock", no_locks)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    host = socket.gethostname()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (run_dir / LOCK_NAME).write_text(f'{{"pid": {sleeper.pid}, "host": "{host}"}}')
        with pytest.raises(RunDirBusy, match=f"pid {sleeper.pid}"), own_run_dir(run_dir):
            pass
    finally:
        sleeper.kill()
        sleeper.wait()
    with own_run_dir(run_dir):  # the same pid, now dead
        assert lock_owner(run_dir)["pid"] == os.getpid()


def test_a_lock_file_removed_under_a_waiting_process_is_not_trusted(tmp_path, monkeypatch):
    """The owner releases (removes the file) between a newcomer's open and its flock: the newcomer
    holds a lock on a file nobody else sees, notices, and locks the file at the path instead."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    real_flock, calls = fcntl.flock, []

    def flock(fd, operation):
        calls.append(fd)
        if len(calls) == 1:
            (run_dir / LOCK_NAME).unlink()  # the old owner's release, in between
        return real_flock(fd, operation)

    monkeypatch.setattr(run_lock.fcntl, "flock", flock)
    with own_run_dir(run_dir) as path:
        assert len(calls) == 2 and path.exists()


@pytest.mark.parametrize(
    ("where", "code", "advice"),
    [
        ("a_file", errno.EEXIST, "a file stands at that path, where a directory is needed"),
        ("a_file/run", errno.ENOTDIR, "a part of the path is a file"),
        ("/proc/pisac-bench-run", errno.ENOENT, "a directory of the path cannot be made there"),
    ],
)
def test_a_run_directory_that_cannot_be_made_is_a_storage_error_with_what_to_do(
    tmp_path, capsys, where, code, advice
):
    from pisac_bench.cli import main
    from pisac_bench.harness.records.storage import StorageError

    if where.startswith("/proc") and os.geteuid() != 0:
        pytest.skip("without root, mkdir in /proc is refused with EACCES before it finds no entry")
    (tmp_path / "a_file").write_text("kept\n")
    run_dir = Path(where) if where.startswith("/") else tmp_path / where
    with pytest.raises(StorageError) as refused, own_run_dir(run_dir):
        pass
    assert refused.value.errno == code and advice in str(refused.value)
    argv = ["train", "--agent", "state-sac", "--task", "cartpole-swingup", "--run-dir", str(run_dir)]
    assert main(argv) == 4
    err = capsys.readouterr().err
    assert err.startswith("pisac-bench: storage error: cannot create the run directory at ")
    assert advice in err and "Traceback" not in err
    assert (tmp_path / "a_file").read_text() == "kept\n"  # nothing lost
    assert not Path("/proc/pisac-bench-run").exists()
