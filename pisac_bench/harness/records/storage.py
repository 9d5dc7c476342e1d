"""What a refused write means: the storage errors of a real machine as clear refusals.

A full disk (``ENOSPC``), a full quota (``EDQUOT``), a read-only mount (``EROFS``), a missing
permission (``EACCES``, ``EPERM``) or a failing device (``EIO``) at any write of a run record, a
checkpoint, a report or a leaderboard becomes a :class:`StorageError`: it names the path, the
errno's meaning and what to do, and the command ends with exit status 4 (``pisac-bench`` prints
the message, never a traceback). Every writer of the package writes to a temporary file and renames
it into place (:func:`pisac_bench.harness.records.run_record.atomic_write_text`, the checkpoint's
``checkpoint.tmp/``), so a refused write leaves the file it would have replaced as it was.

Where a refusal can be known before anything starts, :func:`check_writable` (a probe file in the
target directory, or in its nearest existing parent) and :func:`check_free_space` (against an
estimate of what the run will write first) refuse it up front.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "STORAGE_ERRNOS",
    "StorageError",
    "atomic_write_bytes",
    "atomic_write_text",
    "file_sha256",
    "save_figure",
    "check_free_space",
    "check_writable",
    "directory_error",
    "storage_error",
    "writing",
]

#: The errnos that are the storage's refusal (not a bug of the caller), and what to do about each.
STORAGE_ERRNOS: dict[int, str] = {
    errno.ENOSPC: "free space on that filesystem (or move the run root to a larger one), then run "
    "the same command again",
    errno.EDQUOT: "free space within your quota (or ask for a larger one), then run the same "
    "command again",
    errno.EROFS: "the filesystem is mounted read-only: choose a writable directory (--root, "
    "--run-dir or --out), or remount it read-write",
    errno.EACCES: "you may not write there: fix the directory's permissions or owner, or choose "
    "another directory",
    errno.EPERM: "the operation is not permitted there: fix the directory's permissions or owner, "
    "or choose another directory",
    errno.EIO: "the device reported an I/O error: check the disk (dmesg), copy the record to "
    "healthy storage, and run the command there",
}


#: Why a directory cannot be made where the storage refused nothing (a file, or the filesystem, is
#: in the way), and what to do.
NOT_A_DIRECTORY: dict[int, str] = {
    errno.EEXIST: "a file stands at that path, where a directory is needed: give a directory "
    "(--root, --run-dir, --out) that is one or does not exist yet",
    errno.ENOTDIR: "a part of the path is a file, not a directory: give a directory (--root, "
    "--run-dir, --out) whose parents are directories",
    errno.ENOENT: "a directory of the path cannot be made there (a filesystem that makes none, "
    "such as /proc, or a parent removed meanwhile): choose a directory on a writable filesystem",
}


class StorageError(OSError):
    """The storage refused a write: ``path``, the errno's meaning, and what to do.

    An :class:`OSError` (its ``errno``, ``strerror`` and ``filename`` are set), so code that handles
    OSError still does; ``pisac-bench`` prints :meth:`message` and exits with status 4.
    """

    def __init__(self, code: int, path: str | Path, doing: str, advice: str | None = None) -> None:
        super().__init__(code, os.strerror(code), str(path))
        self.path, self.doing = str(path), doing
        self.advice = advice or STORAGE_ERRNOS.get(code, "check the storage, then run it again")

    def message(self) -> str:
        """``writing PATH: No space left on device (ENOSPC); free space ...``."""
        name = errno.errorcode.get(self.errno or 0, str(self.errno))
        return f"{self.doing} {self.path}: {self.strerror} ({name}); {self.advice}"

    def __str__(self) -> str:
        return self.message()

    def __reduce__(self) -> tuple[Any, ...]:  # across processes (a sweep's pool, Ray) intact
        return (type(self), (self.errno, self.path, self.doing, self.advice))


def storage_error(error: OSError, path: str | Path, doing: str) -> OSError:
    """``error`` as a :class:`StorageError` at ``path`` if its errno is a storage refusal; else itself.

    ``path`` is used where the error names no file of its own (a failed ``write`` names none).

    >>> str(storage_error(OSError(errno.ENOSPC, "No space left on device"), "/r/evals.json", "writing"))[:57]
    'writing /r/evals.json: No space left on device (ENOSPC); '
    >>> storage_error(FileNotFoundError(errno.ENOENT, "gone"), "/r", "reading").errno == errno.ENOENT
    True
    """
    if isinstance(error, StorageError) or error.errno not in STORAGE_ERRNOS:
        return error
    return StorageError(error.errno, error.filename or path, doing)


def directory_error(
    error: OSError, path: str | Path, doing: str = "cannot create the directory"
) -> OSError:
    """``error`` of making the directory ``path``, as a :class:`StorageError` where it can be.

    A file or the filesystem in the way (:data:`NOT_A_DIRECTORY`), or a storage refusal
    (:func:`storage_error`); any other error is returned as it is.

    >>> str(directory_error(FileExistsError(errno.EEXIST, "File exists", "runs"), "runs/x"))[:60]
    'cannot create the directory runs: File exists (EEXIST); a fi'
    """
    code = error.errno or 0
    if isinstance(error, StorageError) or code not in NOT_A_DIRECTORY:
        return storage_error(error, path, doing)
    return StorageError(code, error.filename or path, doing, NOT_A_DIRECTORY[code])


@contextlib.contextmanager
def writing(path: str | Path, doing: str = "writing") -> Iterator[None]:
    """Turn a storage refusal inside the block into a :class:`StorageError` naming ``path``."""
    try:
        yield
    except OSError as error:
        converted = storage_error(error, path, doing)
        if converted is error:
            raise
        raise converted from error


def file_sha256(path: Path) -> str:
    """The sha256 (hex) of a file, read in 4 MB blocks."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old or the new file, never a part.

    A temporary file in the same directory, flushed to the disk, then renamed over ``path``.

    Raises:
        StorageError: the storage refused the write (full, read-only, ...); ``path`` is as it was.
    """
    path = Path(path)
    with writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as handle:
                os.fchmod(handle.fileno(), 0o644)  # mkstemp's 0600 would hide it from a team's readers
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


def save_figure(fig: Any, path: str | Path, **savefig_kwargs: Any) -> None:
    """A matplotlib figure to ``path`` (PNG), written atomically like every other output."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", **savefig_kwargs)
    atomic_write_bytes(path, buffer.getvalue())


def _existing_parent(path: Path) -> Path:
    """``path`` itself if it is a directory, else its nearest existing parent directory."""
    path = path.absolute()
    while not path.is_dir():
        if path.parent == path:
            break
        path = path.parent
    return path


def check_writable(directory: str | Path, what: str = "run directory") -> None:
    """Refuse up front if ``directory`` (or, not there yet, its nearest parent) takes no new file.

    A probe file is created and removed: permission bits alone do not show a read-only mount or a
    full quota of inodes.

    Raises:
        StorageError: the probe was refused (read-only, no permission, no space...).
    """
    where = _existing_parent(Path(directory))
    try:
        fd, probe = tempfile.mkstemp(dir=where, prefix=".pisac-bench-probe-")
    except OSError as error:
        converted = storage_error(error, where, f"cannot create the {what} {directory}: writing in")
        if converted is error:
            raise
        raise converted from error
    os.close(fd)
    os.unlink(probe)


def check_free_space(directory: str | Path, needed_bytes: int, what: str) -> None:
    """Refuse up front if ``directory``'s filesystem has less than ``needed_bytes`` free.

    ``what`` says what the bytes are for (``"its first checkpoint at 10000 env steps"``).

    Raises:
        StorageError: ``ENOSPC``, with both sizes in the advice.
    """
    where = _existing_parent(Path(directory))
    free = shutil.disk_usage(where).free
    if free < needed_bytes:
        raise StorageError(
            errno.ENOSPC,
            where,
            "not starting: too little space in",
            f"the run needs about {needed_bytes / 1e6:.0f} MB for {what} and {free / 1e6:.0f} MB "
            "are free; free space or choose a run root on a larger filesystem",
        )
