"""Bake shading points against lights, one chunk of whole rows at a time.

The sweep order that TDF's coherence follows (paper Section 2.2: "the
previous adjacent pixel") is given by ``prev``: each point's predecessor in
its row, or −1 at the start of a row. Chunks are cut only at row starts, and
every random draw is keyed by the point's ``query_id``, so the result is
bit-identical whatever the chunk size and whichever process bakes a chunk:
chunking bounds memory, lets the UI stay responsive and spreads the work
over worker processes (``process_pool``); it never changes an answer.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..visibility.interface import as_points
from .tasks import make_task, scene_payload, shade_chunk


@dataclass
class PointSet:
    """Shading points in sweep order (rows of texels or pixels)."""

    points: np.ndarray  # (N, 3) world positions, already offset off the surface
    normals: np.ndarray  # (N, 3) unit normals
    query_ids: np.ndarray  # (N,) int64: stable ids keying the random numbers
    prev: np.ndarray  # (N,) int64: previous point of the same row, or −1

    def __post_init__(self):
        self.points = as_points("points", self.points)
        self.normals = as_points("normals", self.normals)
        n = len(self.points)
        self.query_ids = np.asarray(self.query_ids, dtype=np.int64)
        self.prev = np.asarray(self.prev, dtype=np.int64)
        if self.normals.shape != (n, 3) or self.query_ids.shape != (n,) or self.prev.shape != (n,):
            raise ValueError("points, normals, query_ids and prev must all describe the same N points")
        if np.any((self.prev >= np.arange(n)) | (self.prev < -1)):
            raise ValueError("prev must point to an earlier point of the same row, or be -1")

    def __len__(self):
        return len(self.points)


def row_starts(prev: np.ndarray) -> np.ndarray:
    """The indices where a chunk may begin: no point at or after one refers
    back past it (0 included when there are points)."""
    n = len(prev)
    refs = np.where(prev >= 0, prev, np.arange(n))
    reach = np.minimum.accumulate(refs[::-1])[::-1]  # smallest index referenced from i onwards
    return np.flatnonzero(reach == np.arange(n))


def next_cut(starts: np.ndarray, start: int, size: int, n: int) -> int:
    """The end of the chunk from ``start``: the first row start at or past
    ``start + size``, or ``n``."""
    j = np.searchsorted(starts, start + size)
    return int(starts[j]) if j < len(starts) else n


def chunk_bounds(prev: np.ndarray, chunk_points: int) -> list:
    """[(start, stop)] covering all points, cut only where a row starts."""
    n = len(prev)
    if n == 0:
        return []
    if chunk_points < 1:
        raise ValueError(f"chunk_points must be >= 1, got {chunk_points}")
    starts, cuts = row_starts(prev), [0]
    while cuts[-1] < n:
        cuts.append(next_cut(starts, cuts[-1], chunk_points, n))
    return list(zip(cuts[:-1], cuts[1:]))


class WorkSeen:
    """The heaviest tests per point of any chunk back so far, shared by the
    point sets of one job: each cuts its next chunk by it (a chunk's working
    set grows with its tests), so once heavy work has been seen no chunk
    comes large."""

    def __init__(self):
        self.heaviest = None  # tests per point; None: nothing back yet

    def add(self, result: dict) -> None:
        tests = result["tests"]
        if len(tests):
            value = float(tests.sum() / len(tests))
            self.heaviest = value if self.heaviest is None else max(self.heaviest, value)


@dataclass
class PointBakeResult:
    light_names: list
    unshadowed: np.ndarray  # (L, N, 3) per-light irradiance without shadows (Cycles units)
    shadowed: np.ndarray  # (L, N, 3) per-light irradiance with shadows
    tests: np.ndarray  # (N,) visibility tests per point, all lights
    config: np.ndarray  # (N,) uint8 dominant configuration code (configurations.Config)
    config_counts: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)

    def shadow_factor(self, light: int | None = None) -> np.ndarray:
        """Shadowed / unshadowed, radiance-weighted (mean over RGB), for one
        light or all combined. Where no light reaches the point by geometry
        alone the factor is undefined; it is written as 1 (unshadowed), since
        N·L already removes such light in any renderer."""
        if light is None:
            s, u = self.shadowed.sum(axis=(0, 2)), self.unshadowed.sum(axis=(0, 2))
        else:
            s, u = self.shadowed[light].sum(axis=1), self.unshadowed[light].sum(axis=1)
        out = np.ones_like(u)
        lit = u > 0
        out[lit] = np.clip(s[lit] / u[lit], 0.0, 1.0)
        return out

    def irradiance(self) -> np.ndarray:
        """(N, 3) shadowed direct irradiance of all lights, Cycles' bake units."""
        return self.shadowed.sum(axis=0)


class PointBaker:
    """Steps through the chunks of one point set; ``step()`` bakes one chunk
    here, or with a ``pool`` hands every chunk to the worker processes and
    collects what came back."""

    # Tasks a pool's worker should get of a point set cut at once (no
    # ``work``) at least, so its last chunk does not leave the other workers
    # idle for long ...
    TASKS_PER_WORKER = 8
    # ... but no smaller than this: every chunk pays the pipeline's fixed
    # Python cost (about 20 ms measured) and, in a pool, a round trip (~10 ms).
    MIN_TASK_POINTS = 4096
    # ... except in a job's last point set, whose last chunk nothing follows:
    # finer chunks there, so the workers finish together.
    LAST_MIN_TASK_POINTS = 1024
    # Cut as they are sent, the chunks of a job's last point set on a pool
    # are each at most 1 / (this x workers) of the points not yet cut
    # (guided self-scheduling): large first, at the floor by the end.
    TAIL_SHARE = 2
    # Sized by the work seen, a pool's chunks are cut as they are sent, this
    # many per worker ahead: one baking and one queued behind it, so a
    # worker never waits for the next step to get work.
    IN_FLIGHT_PER_WORKER = 2
    # A chunk's working set grows with its visibility tests, not its points
    # (the validation and subdivision arrays are per test: about 50 bytes
    # per test measured on the room, 180 MiB for 4 096 texels at 860 tests
    # each): a chunk is cut to about this many tests when the work per point
    # is known, so a worker's peak memory stays bounded however hard the
    # scene while easy points still go in large, cheap chunks.
    TASK_TESTS = 1 << 22
    POLL_SECONDS = 0.05  # a pooled step waits at most this long: the UI stays live

    def __init__(self, pointset: PointSet, lights, visibility, settings, chunk_points: int = 32768,
                 occluder_bounds=None, pool=None, work: WorkSeen | None = None, last: bool = False):
        """``occluder_bounds``: optional ``occluder_bounds.OccluderBounds``
        over the occluders behind ``visibility`` (fully lit points then cost
        no tests; needed for the C000 blind-spot repair). ``pool``: a
        ``process_pool.ProcessPool`` over the same scene (``tasks.scene_payload``)
        to bake the chunks in, left running for the next point set; None
        bakes in this process. ``work``: the work seen so far (``WorkSeen``,
        which this baker adds its chunks to): each chunk is then cut when it
        is sent, to about ``TASK_TESTS`` tests at the heaviest tests per
        point seen by then (none seen: the smallest), never below
        ``MIN_TASK_POINTS`` (``LAST_MIN_TASK_POINTS`` with ``last``, the
        job's last point set, on a pool) nor above ``chunk_points``; None:
        all chunks of ``chunk_points`` (a pool's share), cut at once. None
        of these changes the answer, only the chunks."""
        if not lights:
            raise ValueError("no lights to bake")
        if chunk_points < 1:
            raise ValueError(f"chunk_points must be >= 1, got {chunk_points}")
        self.pointset = pointset
        self.lights = list(lights)
        self.visibility = visibility
        self.settings = settings
        self.occluder_bounds = occluder_bounds
        self.pool = pool
        n, nl = len(pointset), len(self.lights)
        # The share bound and the finer floor only where nothing follows: a
        # band that is not the job's last has the next one queued behind it.
        workers = pool.workers if pool is not None and last else None
        floor = self.LAST_MIN_TASK_POINTS if last and pool is not None else None
        self._sizing = (n, chunk_points, workers, floor)
        self.work = work
        self._starts = row_starts(pointset.prev)
        self.chunks = []  # [(start, stop)], cut so far
        if work is None:
            self.chunks = chunk_bounds(pointset.prev, self.task_points(n, chunk_points, None, workers, floor))
        self.next_chunk = 0  # chunks before it are merged into the result
        self._merged_points = 0
        self._submitted = 0
        self._arrived = {}  # chunk index -> result waiting for its predecessors
        self._result = PointBakeResult(
            light_names=[l.name for l in self.lights],
            unshadowed=np.zeros((nl, n, 3)),
            shadowed=np.zeros((nl, n, 3)),
            tests=np.zeros(n, dtype=np.int64),
            config=np.zeros(n, dtype=np.uint8),
            config_counts={},
            seconds={"shade": 0.0},
        )

    @classmethod
    def task_points(cls, points: int, chunk_points: int, tests_per_point: float | None = None,
                    workers: int | None = None, min_points: int | None = None) -> int:
        """Points per chunk for ``points`` points: at most ``chunk_points``;
        on ``workers`` processes, no more than an equal share of
        ``TASKS_PER_WORKER`` tasks each; with ``tests_per_point`` known, no
        more than ``TASK_TESTS`` tests; neither bound below ``min_points``
        (default ``MIN_TASK_POINTS``)."""
        floor = cls.MIN_TASK_POINTS if min_points is None else min_points
        bound = chunk_points
        if workers is not None:
            share = -(-points // (workers * cls.TASKS_PER_WORKER))
            bound = min(bound, max(floor, share))
        if tests_per_point is not None and tests_per_point > 0:
            bound = min(bound, max(floor, int(cls.TASK_TESTS / tests_per_point)))
        return bound

    @property
    def done(self) -> bool:
        return self._merged_points >= len(self.pointset)

    @property
    def all_sent(self) -> bool:
        """Every point is in a chunk sent to the pool."""
        return self._submitted == len(self.chunks) and (not self.chunks or self.chunks[-1][1] >= len(self.pointset))

    @property
    def progress(self) -> float:
        n = len(self.pointset)
        return 1.0 if not n else self._merged_points / n

    def task(self, index: int) -> dict:
        """The self-contained task of chunk ``index`` (``tasks.make_task``)."""
        start, stop = self.chunks[index]
        ps = self.pointset
        prev = ps.prev[start:stop]
        return make_task(index, ps.points[start:stop], ps.normals[start:stop], ps.query_ids[start:stop],
                         np.where(prev >= 0, prev - start, -1))

    def _cut(self) -> bool:
        """Cut the next chunk if points are left (sized by the work known
        now); False when every point is in a chunk."""
        n, chunk_points, workers, floor = self._sizing
        start = self.chunks[-1][1] if self.chunks else 0
        if start >= n:
            return False
        seen = self.work.heaviest
        size = self.task_points(n, chunk_points, np.inf if seen is None else seen, None, floor)
        if workers is not None:  # guided: a share of what is left, so the chunks shrink to the end
            size = min(size, max(floor, -(-(n - start) // (self.TAIL_SHARE * workers))))
        self.chunks.append((start, next_cut(self._starts, start, size, n)))
        return True

    def _has_chunk(self, index: int) -> bool:
        return index < len(self.chunks) or (self.work is not None and self._cut())

    def step(self) -> bool:
        """Bake the next chunk (in-process), or top up the pool's queue
        (``send``) and merge the results that arrive within
        ``POLL_SECONDS``; True once every chunk is done."""
        if self.done:
            return True
        t0 = time.perf_counter()
        if self.pool is None:
            self._has_chunk(self.next_chunk)
            self._merge(shade_chunk(self.task(self.next_chunk), self.lights, self.visibility, self.settings,
                                    self.occluder_bounds))
        else:
            self.send()
            for res in self.pool.poll(self.POLL_SECONDS):
                self._arrived[res["index"]] = res
                if self.work is not None:
                    self.work.add(res)
            while self.next_chunk in self._arrived:  # in chunk order: deterministic stats
                self._merge(self._arrived.pop(self.next_chunk))
            self.send()
        self._result.seconds["shade"] += time.perf_counter() - t0
        return self.done

    def send(self) -> None:
        """Queue chunks on the pool (never blocks): fixed chunks all at once;
        chunks sized by the work, up to ``IN_FLIGHT_PER_WORKER`` per worker
        beyond those back. The job sends a band's first chunks before the
        band is stepped, so workers freed by the band before it start on
        them at once."""
        limit = None if self.work is None else self.IN_FLIGHT_PER_WORKER * self.pool.workers
        while limit is None or self._submitted - self.next_chunk - len(self._arrived) < limit:
            if not self._has_chunk(self._submitted):
                return
            self.pool.submit(self.task(self._submitted))
            self._submitted += 1

    def _merge(self, res: dict) -> None:
        if res["index"] != self.next_chunk:
            raise RuntimeError(f"chunk {res['index']} merged out of order (expected {self.next_chunk})")
        start, stop = self.chunks[self.next_chunk]
        r = self._result
        r.unshadowed[:, start:stop] = res["unshadowed"]
        r.shadowed[:, start:stop] = res["shadowed"]
        r.tests[start:stop] = res["tests"]
        r.config[start:stop] = res["config"]
        self._merged_points = stop
        if self.work is not None and self.pool is None:  # a pool's results count as they arrive
            self.work.add(res)
        for k, v in res["config_counts"].items():
            r.config_counts[k] = r.config_counts.get(k, 0) + v
        self.next_chunk += 1

    def run(self) -> PointBakeResult:
        while not self.step():
            pass
        return self._result

    def result(self) -> PointBakeResult:
        if not self.done:
            raise RuntimeError("the bake has chunks left; call step() until it returns True")
        return self._result


def bake_points(pointset: PointSet, lights, visibility, settings, chunk_points: int = 32768,
                occluder_bounds=None, workers: int = 1) -> PointBakeResult:
    """Bake every point against every light (blocking). ``workers`` > 1:
    that many worker processes (``process_pool``) bake the chunks, started
    and stopped here; the backend must be one a process can rebuild
    (``tasks.PROCESS_BACKENDS``: Embree). The answer is the same."""
    if not (isinstance(workers, int) and 1 <= workers <= 64):
        raise ValueError(f"workers must be an integer in [1, 64], got {workers!r}")
    if workers == 1:
        return PointBaker(pointset, lights, visibility, settings, chunk_points, occluder_bounds).run()
    from .process_pool import ProcessPool

    payload = scene_payload_for(visibility, lights, settings, occluder_bounds)
    with ProcessPool(workers, payload) as pool:
        return PointBaker(pointset, lights, visibility, settings, chunk_points, occluder_bounds, pool,
                          last=True).run()


def scene_payload_for(visibility, lights, settings, occluder_bounds=None) -> dict:
    """The ``tasks.scene_payload`` that rebuilds ``visibility`` (and, if
    given, the occluder bounds) in a worker."""
    from ..visibility.embree import EmbreeVisibility

    if not isinstance(visibility, EmbreeVisibility):
        raise ValueError(f"worker processes can rebuild only an Embree backend, not {type(visibility).__name__}; "
                         "bake with workers=1")
    return scene_payload(visibility.vertices, visibility.triangles, lights, settings, "embree",
                         visibility.segment_epsilon,
                         None if occluder_bounds is None else occluder_bounds.params)
