"""A run whose record lives in an object store: trained in node-local staging, pushed as it goes.

Layout under the run's URI (``s3://bucket/runs/AGENT/TASK/seed_N``)::

    config.json evals.json metrics.jsonl summary.json traceback.txt   the record, as on a disk
    checkpoints/gen-000003/{state.pt,frames.npy,manifest.json}          a checkpoint's objects
    checkpoints/commit-000003.json                                      its commit (written last)
    attempts/<UTC start>-<host>-<pid>.json                              one per attempt: how it ended,
                                                                        and each checkpoint's upload s

How an attempt runs (:func:`train_remote`):
1. the staging directory (``$PISAC_BENCH_STAGING`` or ``~/.cache/pisac-bench/staging``, one
   directory per run URI) is rebuilt from the store: the small files, and the checkpoint of the
   newest commit whose objects match their sha256 (a commit that does not is skipped, with a
   warning, for the one before);
2. the run trains there as a local run does (:func:`pisac_bench.harness.run.train.train`), and every
   record file it writes is pushed whole: config.json at the start, evals.json after every
   evaluation, metrics.jsonl and summary.json at each checkpoint and at the end;
3. a checkpoint is uploaded as the next generation's objects and committed by a create-only write of
   its commit file. Object stores have no rename, so the commit is what makes a generation exist; a
   crash before it leaves the previous commit the newest. It is also the fence: two attempts of one
   run (a zombie that lost its node's network and a retry elsewhere) both resume from commit ``g``
   and race for ``g + 1``; the one that loses stops as superseded (:class:`RunSuperseded`) and
   writes nothing more.

A retried task on any node therefore resumes from the newest verified commit, and on CPU with the
same torch threads its evaluations equal an uninterrupted run's (the resume rule of a local run).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pisac_bench.harness.records.storage import file_sha256
from pisac_bench.harness.records.store import RemoteStore, is_remote

__all__ = [
    "CHECKPOINT_FILES",
    "RECORD_FILES",
    "RemoteSink",
    "RunSuperseded",
    "local_view",
    "pull_record",
    "staging_dir",
]

#: The record's small files, pushed whole whenever the run writes them.
RECORD_FILES = ("config.json", "evals.json", "metrics.jsonl", "summary.json", "traceback.txt")
#: A checkpoint's files (:mod:`pisac_bench.harness.run.checkpoint`).
CHECKPOINT_FILES = ("state.pt", "frames.npy", "manifest.json")


class RunSuperseded(RuntimeError):
    """Another attempt of this run committed the generation this one was about to commit."""


def staging_dir(uri: str) -> Path:
    """The node-local directory where the run of ``uri`` trains (one per run URI)."""
    base = Path(os.environ.get("PISAC_BENCH_STAGING") or Path.home() / ".cache/pisac-bench/staging")
    digest = hashlib.sha256(uri.rstrip("/").encode()).hexdigest()[:16]
    return base / f"{uri.rstrip('/').rsplit('/', 1)[-1]}-{digest}"


def _commits(store: RemoteStore) -> list[int]:
    """The committed generations, newest first."""
    gens = []
    for key in store.list_files("checkpoints"):
        name = key.rsplit("/", 1)[-1]
        if name.startswith("commit-") and name.endswith(".json"):
            gens.append(int(name[len("commit-") : -len(".json")]))
    return sorted(gens, reverse=True)


def _pull_checkpoint(store: RemoteStore, checkpoint_dir: Path) -> int:
    """Download the newest commit whose objects verify into ``checkpoint_dir``; its generation (0: none)."""
    for gen in _commits(store):
        raw = store.read_bytes(f"checkpoints/commit-{gen:06d}.json")
        try:
            commit = json.loads(raw or b"")
            files = commit["files"]
        except (ValueError, KeyError, TypeError):
            print(
                f"warning: {store.uri}: commit {gen} is unreadable; using the one before",
                file=sys.stderr,
            )
            continue
        tmp = checkpoint_dir.with_name(checkpoint_dir.name + ".pull")
        shutil.rmtree(tmp, ignore_errors=True)
        bad = None
        for name in CHECKPOINT_FILES:
            key = f"checkpoints/gen-{gen:06d}/{name}"
            try:
                store.get_file(key, tmp / name)
            except FileNotFoundError:
                bad = f"{key} is missing"
                break
            if file_sha256(tmp / name) != files.get(name):
                bad = f"{key} does not match its commit's sha256"
                break
        if bad is not None:
            print(f"warning: {store.uri}: {bad}; using the commit before", file=sys.stderr)
            shutil.rmtree(tmp, ignore_errors=True)
            continue
        shutil.rmtree(checkpoint_dir, ignore_errors=True)
        tmp.rename(checkpoint_dir)
        return gen
    return 0


def pull_record(store: RemoteStore, local: Path, *, checkpoint: bool) -> int:
    """Rebuild ``local`` from the store: the record files (and the newest verified checkpoint).

    Returns the checkpoint's generation (0: none, or not asked for).
    """
    shutil.rmtree(local, ignore_errors=True)
    local.mkdir(parents=True)
    for key in store.list_files():
        name = key.rsplit("/", 1)[-1]
        if name in RECORD_FILES and not key.startswith(("checkpoints/", "attempts/")):
            store.get_file(key, local / key)
    return _pull_checkpoint(store, local / "checkpoint") if checkpoint else 0


@contextmanager
def local_view(path: str | Path) -> Iterator[Path]:
    """A local path to read ``path``'s records from: itself, or a copy of a store's record files.

    For the readers (``report``, ``verify``, ``track``, ``leaderboard build``): the record files
    (no checkpoints) under a URI are downloaded, byte for byte, into a temporary directory.
    """
    if not is_remote(path):
        from pisac_bench.harness.records.store import local_path

        yield local_path(path)
        return
    with tempfile.TemporaryDirectory(prefix="pisac-bench-view-") as tmp:
        store = RemoteStore(str(path))
        local = Path(tmp) / str(path).rstrip("/").rsplit("/", 1)[-1]
        pull_record(store, local, checkpoint=False)
        if not any(local.iterdir()):
            raise ValueError(f"{path} holds no run records")
        yield local


class RemoteSink:
    """Pushes a staged run's record files and checkpoints to its store (see the module docstring)."""

    def __init__(self, store: RemoteStore, staging: Path, generation: int) -> None:
        self.store, self.staging, self.generation = store, staging, generation
        self.superseded = False
        self.upload_s: list[float] = []
        started = time.time()
        self.attempt = {
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "started_unix_s": started,
            "from_generation": generation,
            "ended": None,
        }
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(started))
        self._attempt_key = f"attempts/{stamp}-{self.attempt['host']}-{self.attempt['pid']}.json"
        self.end_attempt(None)

    def end_attempt(self, how: str | None) -> None:
        """Record this attempt (``how`` it ended: finished, stopped, failed, superseded, ...)."""
        self.attempt["ended"] = how
        if how is not None:
            self.attempt["ended_unix_s"] = time.time()
        self.store.write_bytes(self._attempt_key, json.dumps(self.attempt).encode())

    def pushed(self, path: Path) -> None:
        """The run wrote ``path`` (a record file in staging): push it whole."""
        if self.superseded:
            return
        self.store.write_bytes(path.name, path.read_bytes())

    def push_checkpoint(self, checkpoint_dir: Path) -> None:
        """Upload the checkpoint as the next generation and commit it.

        Raises:
            RunSuperseded: another attempt committed that generation first.
        """
        if self.superseded:
            raise RunSuperseded(f"{self.store.uri}: this attempt was superseded")
        started = time.perf_counter()
        gen = self.generation + 1
        files = {}
        for name in CHECKPOINT_FILES:
            self.store.put_file(checkpoint_dir / name, f"checkpoints/gen-{gen:06d}/{name}")
            files[name] = file_sha256(checkpoint_dir / name)
        commit = {"generation": gen, "files": files, "attempt": self.attempt, "unix_s": time.time()}
        if not self.store.create_bytes(
            f"checkpoints/commit-{gen:06d}.json", json.dumps(commit).encode()
        ):
            self.superseded = True
            raise RunSuperseded(
                f"{self.store.uri}: another attempt of this run committed checkpoint generation "
                f"{gen} first; this one ({self.attempt['host']}, pid {self.attempt['pid']}) stops "
                "and writes nothing more"
            )
        self.generation = gen
        self.upload_s.append(round(time.perf_counter() - started, 3))
        self.attempt["checkpoint_upload_s"] = self.upload_s
        if gen > 2:  # keep the two newest generations: a commit that fails to verify has one before
            self.store.delete(f"checkpoints/gen-{gen - 2:06d}")


def train_remote(config: Any, uri: str, **train_kwargs: Any) -> Any:
    """:func:`pisac_bench.harness.run.train.train` of a run whose record lives at ``uri``."""
    from pisac_bench.harness.run.train import train

    store = RemoteStore(uri)
    staging = staging_dir(uri)
    generation = pull_record(store, staging, checkpoint=True)
    sink = RemoteSink(store, staging, generation)
    how = "failed"
    try:
        summary = train(config, staging, sink=sink, **train_kwargs)
        how = str(summary.get("status"))
        if how == "running":
            how = "stopped"
        return summary
    except RunSuperseded:
        how = "superseded"
        raise
    except KeyboardInterrupt:
        how = "interrupted"
        raise
    finally:
        sink.end_attempt(how)  # the attempt's own object: a superseded attempt says so there
