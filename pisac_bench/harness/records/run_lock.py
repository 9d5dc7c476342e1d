"""One run directory, one owner: the lock a training process holds on its run directory.

``train`` (and every sweep worker, which trains through it) takes :func:`own_run_dir` before it
builds anything or writes any file of the run; a second process asking for the same directory is
refused at once with :class:`RunDirBusy`, naming the owner's pid, host and start time. ``verify``
re-runs in a temporary directory and ``report`` only reads, so neither needs the lock.

How: ``RUN_DIR/run.lock`` is opened and locked with ``flock(LOCK_EX | LOCK_NB)``, held open for as
long as the run trains, and the owner writes its pid, host and start time into it. The kernel
drops the lock when the owner's process ends in any way (exit, an exception, ``kill -9``), so a
lock left by a dead process never blocks a resume: the file stays, the lock does not. On release
the file is removed. A process that locked a file another one had just removed checks that the
path still names the file it locked, and tries again if not.

Filesystems (what is assumed):
- local disks, tmpfs: ``flock`` as above.
- NFS: Linux turns ``flock`` on NFS into an NFS lock of the whole file (NLM for v3, the protocol's
  own locks for v4), so two nodes exclude each other. The lock of a node that died or lost the
  network is released by the server when the node's lease runs out (NFSv4: 90 s by default); with
  NFSv3 a dead client's lock is held until that client reboots or the lock is cleared on the server
  (``sm-notify``), so use NFSv4 for clusters.
- filesystems without locks (``flock`` fails with ENOLCK or EOPNOTSUPP, as on some FUSE mounts):
  the lock file's contents decide: a live process of the same host named there holds the directory;
  any other (a dead pid, another host) is taken over with a warning, since nothing can tell whether
  a process on another host is alive.
- object stores (``s3://``) have no files to lock: their commit files are the fence.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pisac_bench.harness.records.storage import directory_error, writing

__all__ = ["LOCK_NAME", "RunDirBusy", "lock_owner", "own_run_dir"]

LOCK_NAME = "run.lock"
_NO_LOCKS = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS)


class RunDirBusy(RuntimeError):
    """Another live process owns the run directory (``owner``: its pid, host, start time)."""

    def __init__(self, run_dir: Path, owner: dict[str, Any]) -> None:
        self.run_dir, self.owner = run_dir, owner
        started = owner.get("started_unix_s")
        when = (
            time.strftime(" since %Y-%m-%d %H:%M:%S UTC", time.gmtime(started))
            if isinstance(started, (int, float))
            else ""
        )
        who = f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')}{when}"
        super().__init__(
            f"{run_dir} is being trained by another process ({who}); wait for it to end, or stop "
            f"it (kill {owner.get('pid', 'PID')} on {owner.get('host', 'its host')}: it stops at "
            "once and the next train continues from its last checkpoint), or train into another "
            "--run-dir"
        )


def lock_owner(run_dir: str | Path) -> dict[str, Any]:
    """What the lock file of ``run_dir`` says of its owner (empty when unreadable or absent)."""
    try:
        owner = json.loads((Path(run_dir) / LOCK_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return owner if isinstance(owner, dict) else {}


def _pid_alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _write_owner(fd: int) -> None:
    owner = {"pid": os.getpid(), "host": socket.gethostname(), "started_unix_s": time.time()}
    os.ftruncate(fd, 0)
    os.pwrite(fd, (json.dumps(owner) + "\n").encode(), 0)
    os.fsync(fd)


def _lock_or_busy(fd: int, run_dir: Path) -> bool:
    """Lock ``fd``; False if the filesystem has no locks. Raises RunDirBusy if another holds it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise RunDirBusy(run_dir, lock_owner(run_dir)) from None
    except OSError as error:
        if error.errno in _NO_LOCKS:
            return False
        raise
    return True


def _make_run_dir(run_dir: Path) -> None:
    """``mkdir -p run_dir``; a refusal is a :class:`StorageError` naming the path and what to do."""
    with writing(run_dir / LOCK_NAME, "cannot take the run directory's lock:"):
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise directory_error(error, run_dir, "cannot create the run directory at") from error


@contextlib.contextmanager
def own_run_dir(run_dir: str | Path) -> Iterator[Path]:
    """Hold ``run_dir``'s lock for the block (creating the directory); yields the lock file's path.

    The directories this call created (the run directory and its missing parents) that are still
    empty when the block ends are removed, so a run refused before its first file leaves nothing.

    Raises:
        RunDirBusy: a live process owns the directory.
        StorageError: the directory or its lock file cannot be created (read-only, full, ...).
    """
    run_dir = Path(run_dir)
    created = [d for d in (run_dir, *run_dir.parents) if not d.exists()]  # deepest first
    path = run_dir / LOCK_NAME
    _make_run_dir(run_dir)
    fd, held = -1, False
    try:
        while True:
            with writing(path, "cannot take the run directory's lock:"):
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            locked = _lock_or_busy(fd, run_dir)
            if not locked:
                owner = lock_owner(run_dir)
                if owner.get("host") == socket.gethostname() and owner.get("pid") != os.getpid():
                    if _pid_alive(owner.get("pid")):
                        raise RunDirBusy(run_dir, owner)
                elif owner:
                    print(
                        f"warning: {run_dir}'s filesystem has no file locks; taking over the run "
                        f"directory from pid {owner.get('pid')} on {owner.get('host')}, whose "
                        "state cannot be checked from here",
                        file=sys.stderr,
                    )
            try:  # the file locked must still be the one at the path (not one just removed)
                same = os.path.samestat(os.fstat(fd), os.stat(path))
            except FileNotFoundError:
                same = False
            if same:
                held = True
                break
            os.close(fd)
            fd = -1
        with writing(path, "cannot take the run directory's lock:"):
            _write_owner(fd)
        yield path
    finally:
        if held:  # only the owner removes the file: a refused process leaves it be
            with contextlib.suppress(OSError):
                path.unlink()
        if fd >= 0:
            os.close(fd)
        for directory in created:  # only those the run left empty: it wrote nothing
            try:
                directory.rmdir()
            except OSError:
                break
