"""One worker pool shared by several point sets in flight at once.

A job bakes its points band by band (a receiver, or a slice of a large
one). Waiting for a band's last chunk before sending the next band's would
leave every other worker idle for up to a chunk's time at every band
change, which on a scene of many small receivers is most of the wall time;
so the job sends the next band's chunks as soon as the band before it has
sent its last (``pipeline/job.py``), and each band's ``PointBaker`` talks to the pool
through its own ``Channel``. A channel's tasks carry its batch number in
the high bits of their ``index``, which every pool echoes in the result
(``tasks.shade_chunk``); results that arrive for another channel are held
for it. Which process bakes a chunk, and when, never changes a result.
"""
from __future__ import annotations

_INDEX_BITS = 32  # a point set has fewer chunks than this


class BatchRouter:
    """Channels over one pool (``process_pool.ProcessPool`` or
    ``dask_pool.DaskPool``: ``submit``, ``poll``, ``workers``)."""

    def __init__(self, pool):
        self.pool = pool
        self._held: dict = {}  # batch -> results that arrived for it
        self._batches = 0

    def channel(self) -> "Channel":
        self._batches += 1
        return Channel(self, self._batches)

    def _submit(self, batch: int, task: dict) -> None:
        index = int(task["index"])
        if not 0 <= index < 1 << _INDEX_BITS:
            raise ValueError(f"chunk index {index} out of range")
        self.pool.submit(dict(task, index=(batch << _INDEX_BITS) | index))

    def _poll(self, batch: int, timeout: float) -> list:
        """The results for ``batch``: those held, else what arrives within
        ``timeout`` (others' results are held for them)."""
        if not self._held.get(batch):
            for res in self.pool.poll(timeout):
                index = int(res["index"])
                res["index"] = index & ((1 << _INDEX_BITS) - 1)
                self._held.setdefault(index >> _INDEX_BITS, []).append(res)
        return self._held.pop(batch, [])


class Channel:
    """A point set's view of the shared pool: ``submit`` and ``poll`` as a
    pool's, for its own tasks only."""

    def __init__(self, router: BatchRouter, batch: int):
        self.router, self.batch = router, batch

    @property
    def workers(self) -> int:
        return self.router.pool.workers

    def submit(self, task: dict) -> None:
        self.router._submit(self.batch, task)

    def poll(self, timeout: float = 0.05) -> list:
        return self.router._poll(self.batch, timeout)
