"""Faults of a real machine on ``pisac-bench train``: a full disk, a read-only store, a refused write.

Judged against an uninterrupted run of the same command: after the fault the record is what it was
before the failed write, the command exits 4 with the path and the errno's meaning and no
traceback, and once the fault is gone the same command ends byte-identical to the uninterrupted run.
The filesystems are real: small tmpfs mounts (root only; skipped with the reason elsewhere).
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pisac_bench.harness.records import storage
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.records.storage import StorageError, check_free_space, storage_error
from pisac_bench.harness.run.checkpoint import has_checkpoint, load_checkpoint
from pisac_bench.harness.run.train import train
from tests.fakes import make_fake_env, small_run_config

ROOT = Path(__file__).resolve().parents[2]

#: A real state-SAC run of 4 episodes on cartpole-swingup, checkpointed every 2 episodes.
TRAIN = ["train", "--agent", "state-sac", "--task", "cartpole-swingup", "--env-steps", "4000"]
TRAIN += ["--initial-collect-agent-steps", "300", "--eval-episodes", "1", "--eval-workers", "0"]
TRAIN += ["--checkpoint-every-env-steps", "2000", "--agent-config", "batch_size=8"]
TRAIN += ["--progress", "off", "--torch-threads", "1"]


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "pisac_bench.cli", *args]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout)


def _popen(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "pisac_bench.cli", *args]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory) -> Path:
    """The uninterrupted run of :data:`TRAIN`."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    done = _cli(*TRAIN, "--run-dir", str(run_dir))
    assert done.returncode == 0, done.stderr
    return run_dir


def _mount_tmpfs(path: Path, size: str) -> None:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")


@pytest.fixture
def tmpfs(tmp_path):
    """A function that mounts a tmpfs of a size at a new directory (all unmounted afterwards)."""
    mounted: list[Path] = []

    def mount(size: str) -> Path:
        path = tmp_path / f"mnt{len(mounted)}"
        _mount_tmpfs(path, size)
        mounted.append(path)
        return path

    yield mount
    for path in reversed(mounted):
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def _fill(directory: Path) -> Path:
    """Write zeros into ``directory/filler`` until its filesystem is full; returns the file."""
    filler = directory / "filler"
    with filler.open("wb", buffering=0) as handle:
        for block in (b"\0" * (1 << 20), b"\0" * 4096):
            try:
                while True:
                    handle.write(block)
            except OSError as error:
                assert error.errno == errno.ENOSPC
    return filler


def _assert_clean_refusal(done: subprocess.CompletedProcess, code: int, *phrases: str) -> None:
    assert done.returncode == code, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    for phrase in phrases:
        assert phrase in done.stderr, done.stderr


def _assert_prefix_of(run_dir: Path, reference: Path) -> None:
    """Every record file parses and holds a prefix of the uninterrupted run's."""
    evals, ref_evals = RunRecord(run_dir).evals(), RunRecord(reference).evals()
    assert evals and evals == ref_evals[: len(evals)]
    metrics, ref_metrics = RunRecord(run_dir).metrics(), RunRecord(reference).metrics()
    assert metrics == ref_metrics[: len(metrics)]
    assert RunRecord(run_dir).status() == "running"
    assert not list(run_dir.glob(".*.tmp")) and not (run_dir / "checkpoint.tmp").exists()


@pytest.mark.slow
def test_a_full_disk_mid_run_is_a_refusal_and_the_same_command_then_finishes_identically(
    tmpfs, reference_run
):
    mnt = tmpfs("64m")
    run_dir = mnt / "run"
    proc = _popen(*TRAIN, "--run-dir", str(run_dir))
    deadline = time.monotonic() + 120
    while not has_checkpoint(run_dir / "checkpoint"):  # the first checkpoint, at 2000 env steps
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[1]
        time.sleep(0.01)
    filler = _fill(mnt)
    _, err = proc.communicate(timeout=120)
    done = subprocess.CompletedProcess(proc.args, proc.returncode, "", err)
    _assert_clean_refusal(done, 4, "No space left on device (ENOSPC)", str(run_dir), "free space")
    _assert_prefix_of(run_dir, reference_run)
    load_checkpoint(run_dir / "checkpoint")  # the last checkpoint is whole
    filler.unlink()
    again = _cli(*TRAIN, "--run-dir", str(run_dir))
    assert again.returncode == 0, again.stderr
    for name in ("evals.json", "metrics.jsonl"):
        assert (run_dir / name).read_bytes() == (reference_run / name).read_bytes(), name


def test_too_little_space_for_the_first_checkpoint_is_refused_before_anything_starts(tmpfs):
    mnt = tmpfs("2m")  # a state-SAC checkpoint takes about 5 MB
    run_dir = mnt / "run"
    done = _cli(*TRAIN, "--run-dir", str(run_dir))
    _assert_clean_refusal(done, 4, "not starting: too little space in", "next checkpoint")
    assert not run_dir.exists()


@pytest.mark.slow
def test_a_read_only_store_serves_its_records_and_refuses_new_writes_up_front(tmpfs, tmp_path):
    mnt = tmpfs("64m")
    finished = mnt / "state-sac" / "cartpole-swingup" / "seed_0"
    done = _cli(*TRAIN, "--run-dir", str(finished))
    assert done.returncode == 0, done.stderr
    subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
    before = {p: p.read_bytes() for p in finished.iterdir() if p.is_file()}

    same = _cli(*TRAIN, "--run-dir", str(finished))  # the finished run: nothing to write
    assert same.returncode == 0 and "finished at 4000 env steps" in same.stdout, same.stderr
    fresh = _cli(*TRAIN, "--run-dir", str(mnt / "other"))
    _assert_clean_refusal(fresh, 4, "Read-only file system (EROFS)", str(mnt / "other"))
    report = _cli("report", str(mnt), "--random-episodes", "0")
    assert report.returncode == 0 and "state-sac" in report.stdout, report.stderr
    report_out = _cli("report", str(mnt), "--random-episodes", "0", "--out", str(mnt / "report"))
    _assert_clean_refusal(report_out, 4, "Read-only file system (EROFS)", str(mnt))
    board = _cli("leaderboard", "build", str(mnt), "-o", str(mnt / "board.json"), "--skip-refused")
    assert board.returncode in (2, 4), board.stderr  # no milestone at 4000 env steps: 2, first
    assert {p: p.read_bytes() for p in finished.iterdir() if p.is_file()} == before


#: The fake-env run of the injected faults, and its uninterrupted record.
FAULT_RUN = small_run_config(budget_env_steps=3000, checkpoint_every_env_steps=1000)


@pytest.fixture(scope="module")
def fault_reference(tmp_path_factory) -> RunRecord:
    run_dir = tmp_path_factory.mktemp("fault-reference") / "run"
    train(FAULT_RUN, run_dir, progress=False, env_factory=make_fake_env)
    return RunRecord(run_dir)


@pytest.mark.parametrize(
    "code",
    [  # the same path for each errno (10-20 s each): one in the default suite, the others slow
        pytest.param(errno.EACCES, marks=pytest.mark.slow),
        pytest.param(errno.EDQUOT, marks=pytest.mark.slow),
        errno.EIO,
    ],
)
def test_a_refused_record_write_leaves_the_record_as_it_was(
    tmp_path, monkeypatch, code, fault_reference
):
    """Injected at the third write of evals.json (root bypasses permissions and tmpfs has no
    quota or failing sectors; ENOSPC is the real tmpfs test above): a StorageError naming the file;
    the evaluations written before it are left, no temporary file, the run resumable, its
    traceback beside it."""
    run_dir = tmp_path / "run"
    config = FAULT_RUN
    real_replace, writes = os.replace, []

    def replace(src, dst, *args, **kwargs):
        if Path(dst).name == "evals.json":
            writes.append(dst)
            if len(writes) == 3:
                raise OSError(code, os.strerror(code))
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(storage.os, "replace", replace)
    with pytest.raises(StorageError) as caught:
        train(config, run_dir, progress=False, env_factory=make_fake_env)
    assert caught.value.errno == code and caught.value.path == str(run_dir / "evals.json")
    assert os.strerror(code) in str(caught.value) and errno.errorcode[code] in str(caught.value)
    monkeypatch.setattr(storage.os, "replace", real_replace)
    record = RunRecord(run_dir)
    assert [e["env_steps"] for e in record.evals()] == [0, 1000]
    assert record.status() == "running"
    assert "OSError" in (run_dir / "traceback.txt").read_text()
    assert not list(run_dir.glob(".*.tmp"))
    summary = train(config, run_dir, progress=False, env_factory=make_fake_env)
    assert summary["status"] == "finished"
    for name in ("evals.json", "metrics.jsonl"):
        assert (run_dir / name).read_bytes() == (fault_reference.dir / name).read_bytes()


def test_a_refused_checkpoint_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    config = FAULT_RUN
    real_save = __import__("numpy").save
    calls = []

    def save(path, *args, **kwargs):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_save(path, *args, **kwargs)

    monkeypatch.setattr("pisac_bench.harness.run.checkpoint.np.save", save)
    with pytest.raises(StorageError, match="writing the checkpoint .*checkpoint.tmp"):
        train(config, run_dir, progress=False, env_factory=make_fake_env)
    monkeypatch.setattr("pisac_bench.harness.run.checkpoint.np.save", real_save)
    assert not (run_dir / "checkpoint.tmp").exists()
    state, _ = load_checkpoint(run_dir / "checkpoint")
    assert state["loop"]["env_steps"] == 1000


def test_storage_errors_name_the_path_and_survive_pickling():
    import pickle

    error = storage_error(OSError(errno.EROFS, "Read-only file system"), "/store/run", "writing")
    assert isinstance(error, StorageError)
    again = pickle.loads(pickle.dumps(error))
    assert str(again) == str(error) and again.errno == errno.EROFS
    other = FileNotFoundError(errno.ENOENT, "gone")
    assert storage_error(other, "/x", "reading") is other
    with pytest.raises(StorageError, match="needs about .* MB for its first checkpoint"):
        check_free_space("/", 2 * 10**9 + shutil.disk_usage("/").free, "its first checkpoint")


def test_the_cli_turns_a_bare_storage_oserror_into_exit_4(monkeypatch, capsys, tmp_path):
    from pisac_bench import cli
    from pisac_bench.cli import environment

    def refuse(args):
        raise OSError(errno.EIO, os.strerror(errno.EIO), str(tmp_path / "x"))

    monkeypatch.setattr(environment, "_cmd_tasks", refuse)
    assert cli.main(["tasks"]) == 4
    err = capsys.readouterr().err
    assert "Input/output error (EIO)" in err and str(tmp_path / "x") in err


@pytest.mark.parametrize("out", ["a_file", "a_file/table.md"])
def test_an_output_at_or_below_a_file_is_exit_4_naming_it_and_the_file_is_kept(tmp_path, capsys, out):
    from pisac_bench import cli

    (tmp_path / "a_file").write_text("kept\n")
    target = str(tmp_path / out)
    board = str(ROOT / "leaderboards" / "measured.json")
    assert cli.main(["leaderboard", "export", board, "--out", f"{target}/rows.csv"]) == 4
    err = capsys.readouterr().err
    code = "EEXIST" if out == "a_file" else "ENOTDIR"
    assert err.startswith(f"pisac-bench: storage error: cannot create the directory {target}: ")
    assert f"({code}); " in err and "Traceback" not in err
    assert (tmp_path / "a_file").read_text() == "kept\n"


def test_a_system_clock_that_jumps_moves_no_wall_time_limit(monkeypatch):
    from pisac_bench.harness.run.progress import RunClock

    clock = RunClock(limit_s=600.0)
    real_time = time.time
    monkeypatch.setattr(time, "time", lambda: real_time() + 86_400.0)  # a day ahead (NTP, a VM)
    assert clock.episode_ended() is False and clock.elapsed_s() < 60
