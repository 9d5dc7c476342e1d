"""Where run records live: a local directory, or a URI of a shared store.

A run root (``--root``, ``--run-dir``, a path given to ``report``, ``verify``, ``track`` or
``leaderboard build``) is one of
- a path, or a ``file://`` URI (an NFS mount, a local disk): the files are written in place, each
  atomically (a temporary file and a rename, :mod:`pisac_bench.harness.records.storage`); no dependency;
- the URI of an object store, ``s3://bucket/prefix``, ``gs://bucket/prefix`` (any fsspec protocol):
  read and written through fsspec (``pip install 'pisac-bench[remote]'``: s3fs, gcsfs). The
  standard variables configure it, ``AWS_ENDPOINT_URL`` included, so MinIO or any S3-compatible
  store needs no code.

:class:`RemoteStore` is the small interface the harness uses of an object store: whole-object reads
and writes (an object store's PUT is atomic), a create-only write (S3 ``If-None-Match: *``, s3fs's
``mode="xb"``) that is the commit and the fence of :mod:`pisac_bench.harness.run.remote_run`, listing,
and file transfers. Transient errors are retried.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import urlparse

__all__ = ["RemoteStore", "is_remote", "join_root", "local_path"]

_T = TypeVar("_T")
#: Tries of a store call that failed with a transient error (a dropped connection, a timeout, a 5xx).
STORE_TRIES = 4


def is_remote(root: str | Path) -> bool:
    """Whether ``root`` is an object store's URI (not a path or a ``file://`` URI).

    >>> is_remote("s3://bucket/runs"), is_remote("runs"), is_remote("file:///mnt/nfs/runs")
    (True, False, False)
    """
    text = str(root)
    return "://" in text and not text.startswith("file://")


def local_path(root: str | Path) -> Path:
    """The path of a local root (``file:///mnt/x`` -> ``/mnt/x``).

    >>> str(local_path("file:///mnt/nfs/runs")), str(local_path("runs/a"))
    ('/mnt/nfs/runs', 'runs/a')
    """
    text = str(root)
    if text.startswith("file://"):
        return Path(urlparse(text).path)
    if is_remote(text):
        raise ValueError(f"{text} is a store's URI, not a local path")
    return Path(text)


def join_root(root: str | Path, *parts: str) -> str | Path:
    """``root/part/...``: a URI stays a URI, a path a path.

    >>> join_root("s3://b/runs/", "sac", "seed_0")
    's3://b/runs/sac/seed_0'
    >>> str(join_root("file:///mnt/runs", "sac"))
    '/mnt/runs/sac'
    """
    if is_remote(root):
        return "/".join([str(root).rstrip("/"), *parts])
    return local_path(root).joinpath(*parts)


def _transient(error: BaseException) -> bool:
    """Whether a store error is worth another try (network, timeouts, throttling, 5xx)."""
    if isinstance(error, (ConnectionError, TimeoutError)):
        return True
    text = f"{type(error).__name__} {error}"
    return any(
        word in text
        for word in ("Timeout", "Connection", "Throttl", "SlowDown", "InternalError", "503", "500")
    )


class RemoteStore:
    """An object store under a URI prefix, through fsspec; keys are ``/``-separated, relative."""

    def __init__(self, uri: str) -> None:
        try:
            import fsspec
        except ImportError:
            raise ValueError(
                f"{uri}: a store's URI needs fsspec and its protocol's package: pip install "
                "'pisac-bench[remote]'"
            ) from None
        try:
            self.fs, self.base = fsspec.core.url_to_fs(uri)
        except (ImportError, ValueError) as error:
            raise ValueError(
                f"{uri}: cannot open this store ({error}); pip install 'pisac-bench[remote]' for "
                "s3:// and gs://"
            ) from None
        self.uri = uri.rstrip("/")
        self.base = self.base.rstrip("/")

    def key(self, rel: str) -> str:
        """The store path of ``rel`` (relative to the prefix)."""
        return f"{self.base}/{rel}" if rel else self.base

    def _call(self, call: Callable[[], _T]) -> _T:
        """``call()``, tried again after a transient error (:data:`STORE_TRIES` tries in all)."""
        for attempt in range(STORE_TRIES):
            try:
                return call()
            except (FileNotFoundError, FileExistsError):
                raise
            except Exception as error:
                if attempt == STORE_TRIES - 1 or not _transient(error):
                    raise
                time.sleep(0.5 * 2**attempt)
        raise AssertionError("unreachable")

    def read_bytes(self, rel: str) -> bytes | None:
        """The object ``rel``, or None if there is none."""
        try:
            return self._call(lambda: self.fs.cat_file(self.key(rel)))
        except FileNotFoundError:
            return None

    def write_bytes(self, rel: str, data: bytes) -> None:
        """Write ``rel`` whole (an object store's PUT replaces an object atomically)."""
        self._call(lambda: self.fs.pipe_file(self.key(rel), data))

    def create_bytes(self, rel: str, data: bytes) -> bool:
        """Create ``rel`` only if it does not exist; False if it does (someone else created it)."""

        def create() -> bool:
            with self.fs.open(self.key(rel), "xb") as handle:
                handle.write(data)
            return True

        try:
            return self._call(create)
        except FileExistsError:
            return False

    def list_files(self, rel: str = "") -> list[str]:
        """Every object under ``rel``, as keys relative to the prefix (sorted)."""
        self.fs.invalidate_cache()
        try:
            found = self._call(lambda: self.fs.find(self.key(rel)))
        except FileNotFoundError:
            return []
        prefix = self.base + "/"
        return sorted(p[len(prefix) :] for p in found if p.startswith(prefix))

    def put_file(self, local: Path, rel: str) -> None:
        """Upload ``local`` to ``rel``."""
        self._call(lambda: self.fs.put_file(str(local), self.key(rel)))

    def get_file(self, rel: str, local: Path) -> None:
        """Download ``rel`` to ``local`` (its directory is created)."""
        local.parent.mkdir(parents=True, exist_ok=True)
        self._call(lambda: self.fs.get_file(self.key(rel), str(local)))

    def delete(self, rel: str) -> None:
        """Remove the objects under ``rel`` (none: nothing happens)."""
        try:
            self._call(lambda: self.fs.rm(self.key(rel), recursive=True))
        except FileNotFoundError:
            pass

    def describe(self) -> dict[str, Any]:
        """For records: the URI and the filesystem class."""
        return {"uri": self.uri, "filesystem": type(self.fs).__name__}
