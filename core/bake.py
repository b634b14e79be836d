"""Bake shading points against lights, one chunk of whole rows at a time.

The sweep order that TDF's coherence follows (paper Section 2.2: "the
previous adjacent pixel") is given by ``prev``: each point's predecessor in
its row, or −1 at the start of a row. Chunks are cut only at row starts, and
every random draw is keyed by the point's ``query_id``, so the result is
bit-identical whatever the chunk size: chunking bounds memory and lets the
UI stay responsive, it never changes an answer.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .configurations import dominant_config
from .shade import shade_light, unshadowed_light
from .visibility import as_points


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


def chunk_bounds(prev: np.ndarray, chunk_points: int) -> list:
    """[(start, stop)] covering all points, cut only where a row starts."""
    n = len(prev)
    if n == 0:
        return []
    if chunk_points < 1:
        raise ValueError(f"chunk_points must be >= 1, got {chunk_points}")
    # A cut before point i is legal iff no point at or after i refers back past it.
    refs = np.where(prev >= 0, prev, np.arange(n))
    reach = np.minimum.accumulate(refs[::-1])[::-1]  # smallest index referenced from i onwards
    legal = np.flatnonzero(reach == np.arange(n))
    cuts, start = [0], 0
    while True:
        j = np.searchsorted(legal, start + chunk_points)
        if j >= len(legal):
            break
        nxt = legal[j] if legal[j] > start else None
        if nxt is None:
            break
        cuts.append(int(nxt))
        start = int(nxt)
    cuts.append(n)
    return list(zip(cuts[:-1], cuts[1:]))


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
    """Steps through the chunks of one point set; ``step()`` bakes one chunk."""

    def __init__(self, pointset: PointSet, lights, visibility, settings, chunk_points: int = 32768,
                 occluder_bounds=None, workers: int = 1, executor=None):
        """``occluder_bounds``: optional ``occluder_bounds.OccluderBounds``
        over the occluders behind ``visibility`` (fully lit points then cost
        no tests; needed for the C000 blind-spot repair). ``workers``:
        chunks baked at once in threads (never changes the answer);
        ``executor``: a thread pool to use (and leave running) instead of
        one of its own, so a job baking many point sets reuses its threads."""
        if not (isinstance(workers, int) and 1 <= workers <= 64):
            raise ValueError(f"workers must be an integer in [1, 64], got {workers!r}")
        self.workers = workers
        self._executor = executor
        self._own_executor = executor is None
        if not lights:
            raise ValueError("no lights to bake")
        self.pointset = pointset
        self.lights = list(lights)
        self.visibility = visibility
        self.settings = settings
        self.occluder_bounds = occluder_bounds
        self.chunks = chunk_bounds(pointset.prev, chunk_points)
        self.next_chunk = 0
        n, nl = len(pointset), len(self.lights)
        self._result = PointBakeResult(
            light_names=[l.name for l in self.lights],
            unshadowed=np.zeros((nl, n, 3)),
            shadowed=np.zeros((nl, n, 3)),
            tests=np.zeros(n, dtype=np.int64),
            config=np.zeros(n, dtype=np.uint8),
            config_counts={},
            seconds={"shade": 0.0},
        )

    @property
    def done(self) -> bool:
        return self.next_chunk >= len(self.chunks)

    @property
    def progress(self) -> float:
        return 1.0 if not self.chunks else self.next_chunk / len(self.chunks)

    def step(self) -> bool:
        """Bake the next chunk (``workers`` chunks at once, in threads);
        True once every chunk is done."""
        if self.done:
            return True
        t0 = time.perf_counter()
        batch = list(range(self.next_chunk, min(len(self.chunks), self.next_chunk + self.workers)))
        if len(batch) > 1:
            # Chunks are independent rows writing disjoint slices, so threads
            # change nothing in the answer; Embree and numpy's large array
            # operations release the GIL (BVHTree's Python loop does not).
            counts = list(self._pool().map(self._bake_chunk, batch))
        else:
            counts = [self._bake_chunk(batch[0])]
        r = self._result
        for c in counts:  # merged in chunk order: deterministic
            for k, v in c.items():
                r.config_counts[k] = r.config_counts.get(k, 0) + v
        r.seconds["shade"] += time.perf_counter() - t0
        self.next_chunk = batch[-1] + 1
        return self.done

    def _pool(self):
        if self._executor is None:
            from concurrent.futures import ThreadPoolExecutor

            self._executor = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="penumbra")
        return self._executor

    def _bake_chunk(self, index: int) -> dict:
        start, stop = self.chunks[index]
        ps, r = self.pointset, self._result
        counts = {}
        local_prev = np.where(ps.prev[start:stop] >= 0, ps.prev[start:stop] - start, -1)
        pts, nrm, qid = ps.points[start:stop], ps.normals[start:stop], ps.query_ids[start:stop]
        m = stop - start
        # Many lights (issue 7): a light whose unshadowed contribution at a
        # point is below light_threshold x the point's strongest light is
        # not shaded there; it counts as unshadowed (error <= the threshold
        # times the strongest light) and costs no test.
        keep = np.ones((len(self.lights), m), dtype=bool)
        if self.settings.light_threshold > 0.0 and len(self.lights) > 1:
            un = np.stack([unshadowed_light(pts, nrm, light) for light in self.lights])  # (L, m, 3)
            w = un.mean(axis=2)
            keep = w >= self.settings.light_threshold * w.max(axis=0)[None, :]
        codes = []
        for li, light in enumerate(self.lights):
            sel = np.flatnonzero(keep[li])
            code = np.zeros(m, dtype=np.uint8)
            if sel.size < m:
                r.unshadowed[li, start:stop] = un[li]
                r.shadowed[li, start:stop] = un[li]
                counts["light_skipped"] = counts.get("light_skipped", 0) + int(m - sel.size)
            if sel.size:
                if sel.size < m:  # restrict the rows' sweep order to the shaded points
                    pos = np.full(m, -1, dtype=np.int64)
                    pos[sel] = np.arange(sel.size)
                    sub_prev = np.where(local_prev[sel] >= 0, pos[np.maximum(local_prev[sel], 0)], -1)
                else:
                    sub_prev = local_prev
                lr = shade_light(
                    pts[sel], nrm[sel], light, self.visibility, self.settings, qid[sel], sub_prev,
                    occluder_bounds=self.occluder_bounds,
                )
                r.unshadowed[li, start + sel] = lr.unshadowed
                r.shadowed[li, start + sel] = lr.shadowed
                r.tests[start + sel] += lr.tests
                code[sel] = lr.config
                for k, v in lr.config_counts.items():
                    counts[k] = counts.get(k, 0) + int(v)
            codes.append(code)
        r.config[start:stop] = dominant_config(np.stack(codes, axis=1))
        return counts

    def run(self) -> PointBakeResult:
        try:
            while not self.step():
                pass
        finally:
            self.close()
        return self._result

    def close(self) -> None:
        """Stop the worker threads it started (also done by ``run``)."""
        if self._executor is not None and self._own_executor:
            self._executor.shutdown(wait=True)
        self._executor = None

    def result(self) -> PointBakeResult:
        if not self.done:
            raise RuntimeError("the bake has chunks left; call step() until it returns True")
        return self._result


def bake_points(pointset: PointSet, lights, visibility, settings, chunk_points: int = 32768,
                occluder_bounds=None, workers: int = 1) -> PointBakeResult:
    """Bake every point against every light (blocking)."""
    return PointBaker(pointset, lights, visibility, settings, chunk_points, occluder_bounds, workers).run()
