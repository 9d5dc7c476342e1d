"""Replay sampling overlapped with the update: the next batch is drawn while the agent trains.

Within a run of consecutive updates (an agent step's ``updates_per_agent_step``, or the whole
pre-training) the replay buffer does not change, so drawing batch ``k + 1`` while update ``k`` runs
gives exactly the batches, in the same order, that sampling in series gives: the buffer's generator
makes the same draws in the same order. Across agent steps nothing is drawn ahead (the next step adds
a transition first). On a GPU this hides the gather and the host-to-device copy behind the update.
"""

from __future__ import annotations

import concurrent.futures
from collections.abc import Iterator
from typing import Any

from pisac_bench.replay import Batch

__all__ = ["BatchPrefetcher"]


class BatchPrefetcher:
    """Draws ``buffer.sample(batch_size, window, device)`` one batch ahead, in a worker thread.

    Example:
        >>> import numpy as np
        >>> from pisac_bench.replay import ReplayBuffer
        >>> buffer = ReplayBuffer((3,), np.float32, 1, 100, seed=0)
        >>> buffer.add_reset(np.zeros(3, np.float32))
        >>> for t in range(10):
        ...     buffer.add_step(np.zeros(1), 1.0, False, np.full(3, t, np.float32))
        >>> prefetcher = BatchPrefetcher(buffer, batch_size=4, window_agent_steps=2, device="cpu")
        >>> [tuple(b.obs.shape) for b in prefetcher.batches(3)]
        [(4, 2, 3), (4, 2, 3), (4, 2, 3)]
        >>> prefetcher.close()
    """

    def __init__(
        self, buffer: Any, batch_size: int, window_agent_steps: int, device: str, enabled: bool = True
    ) -> None:
        self.buffer, self.batch_size, self.window, self.device = (
            buffer,
            batch_size,
            window_agent_steps,
            device,
        )
        self.enabled = enabled
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None

    def _sample(self) -> Batch:
        return self.buffer.sample(self.batch_size, self.window, device=self.device)

    def batches(self, count: int) -> Iterator[Batch]:
        """``count`` batches for consecutive updates, during which the buffer must not change."""
        if not self.enabled or count <= 1:
            for _ in range(count):
                yield self._sample()
            return
        if self._pool is None:
            self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="replay-prefetch")
        pending = self._pool.submit(self._sample)
        for index in range(count):
            batch = pending.result()
            if index + 1 < count:
                pending = self._pool.submit(self._sample)
            yield batch

    def close(self) -> None:
        """Stop the worker thread."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
