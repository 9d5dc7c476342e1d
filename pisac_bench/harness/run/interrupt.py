"""Ctrl-C during a run: the first stops it at its episode end, checkpointed; the second at once.

After the second, the run continues later from its last checkpoint, as after a crash. A run checkpoints every ``checkpoint_every_env_steps`` (10k by default: an hour of a pixel run on a
CPU), so an immediate stop can lose a lot of training; a stop at the episode end loses none. The
handler is installed only in the main thread and only where SIGINT still has Python's default
handler, so a caller's own handling (Ray, a notebook, a sweep) is left alone. SIGTERM is not caught
here: a sweep's pool stops its workers with it, and a scheduler that sends it expects a prompt exit.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["RunInterrupted", "StopRequest", "sigint_stops_at_once", "stop_at_episode_end_on_sigint"]


class RunInterrupted(KeyboardInterrupt):
    """The run stopped, checkpointed, at an episode end after a Ctrl-C; the message says where."""


class StopRequest:
    """Whether a stop at the next episode end was asked for (by the first Ctrl-C)."""

    def __init__(self) -> None:
        self.requested = False


@contextlib.contextmanager
def _sigint_handled_by(handler: Any) -> Iterator[None]:
    """``handler`` as SIGINT's handler while inside, the previous one restored after."""
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _in_main_thread() -> bool:
    """Signal handlers can only be installed from the main thread."""
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def stop_at_episode_end_on_sigint(request: StopRequest, run_name: str) -> Iterator[None]:
    """While inside: the first SIGINT sets ``request.requested``; the second raises KeyboardInterrupt.

    Outside the main thread, or where SIGINT has a handler other than Python's default, nothing is
    installed (the default behaviour: KeyboardInterrupt at once).
    """
    if not _in_main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if request.requested:
            raise KeyboardInterrupt
        request.requested = True
        print(
            f"\npisac-bench: {run_name}: Ctrl-C: the run stops at the end of this episode, with a "
            "checkpoint (during pre-training: after it); press Ctrl-C again to stop at once and "
            "lose the steps since the last checkpoint",
            file=sys.stderr,
            flush=True,
        )

    with _sigint_handled_by(handler):
        yield


@contextlib.contextmanager
def sigint_stops_at_once() -> Iterator[None]:
    """While inside (main thread): Ctrl-C raises KeyboardInterrupt at once, also inside ``train``.

    For runs whose record is thrown away (``verify``'s rerun in a temporary directory), where a
    checkpoint at the episode end would be kept for nothing.
    """
    if not _in_main_thread():
        yield
        return

    def at_once(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    with _sigint_handled_by(at_once):
        yield
