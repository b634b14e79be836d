"""Visibility along arrays of segments: V(t) for x(t) = a + t (b − a), seen from P.

All 1-D finders of the paper (Section 2) probe a visibility function on a
segment of the light. ``SegmentProbe`` holds M such segments (one per
(shading point, light edge) pair), evaluates V at a parameter t for any
subset of them in one batched visibility call, counts the tests each segment
used, and hands out the segment's random numbers (keyed by query, face and
edge, so they never depend on batching; see ``rng.py``).
"""
from __future__ import annotations

import numpy as np

from .. import rng
from ..vec3 import along


class SegmentProbe:
    def __init__(self, visibility, points, a, b, query, face, edge, seed: int, key_prefix=None):
        self.visibility = visibility
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.a = np.ascontiguousarray(a, dtype=np.float64)
        self.ab = np.asarray(b, dtype=np.float64) - self.a
        m = len(self.a)
        self.query = np.broadcast_to(np.asarray(query, dtype=np.int64), (m,))
        self.face = np.broadcast_to(np.asarray(face, dtype=np.int64), (m,))
        self.edge = np.broadcast_to(np.asarray(edge, dtype=np.int64), (m,))
        self.seed = int(seed)
        self.tests = np.zeros(m, dtype=np.int64)
        self.redone = 0  # tests re-spent by TDF's fixed-point rounds (not in ``tests``)
        # Hash of (seed, query, face, edge) per segment, made at the first
        # draw, or given (``rng.hash_keys`` of them) by a caller that makes
        # many probes over the same keys (Minimum Finding's evaluations).
        self._key_prefix = key_prefix

    def __len__(self):
        return len(self.a)

    def at(self, idx, t) -> np.ndarray:
        """World positions x(t) of segments ``idx``."""
        # Row gathers by np.take: several times faster than fancy indexing on (M, 3).
        return along(np.take(self.a, idx, axis=0), t, np.take(self.ab, idx, axis=0))

    def visible(self, idx, t) -> np.ndarray:
        """V(t) for segments ``idx`` (unique indices) at parameters ``t``."""
        idx = np.asarray(idx)
        if idx.size == 0:
            return np.zeros(0, dtype=bool)
        self.tests[idx] += 1
        return ~self.visibility.occluded(np.take(self.points, idx, axis=0), self.at(idx, t))

    def rows(self, idx):
        """The geometry of segments ``idx`` (point, a, b - a), gathered once
        for a finder that probes the same segments step after step
        (``trace_rows``); shrink it with ``take_rows``."""
        return tuple(np.take(x, idx, axis=0) for x in (self.points, self.a, self.ab))

    @staticmethod
    def take_rows(rows, keep):
        return tuple(np.take(x, keep, axis=0) for x in rows)

    def trace_rows(self, rows, t) -> np.ndarray:
        """V(t) on the segments whose geometry ``rows`` holds, WITHOUT
        counting: the caller adds the tests to ``self.tests`` itself (RSB
        counts each segment's steps once at the end, which also lets one
        batch probe a segment twice, e.g. TDF's two halves)."""
        p, a, ab = rows
        if len(p) == 0:
            return np.zeros(0, dtype=bool)
        return ~self.visibility.occluded(p, along(a, t, ab))

    def uniform(self, idx, stream: rng.Stream, step, slot=0) -> np.ndarray:
        """Random numbers of segments ``idx``; ``slot`` broadcasts for extra draws."""
        if self._key_prefix is None:
            if 2 * np.size(idx) < len(self):
                # A draw for few of the segments (MF's bulging ones): hash just those.
                return rng.uniform(self.seed, self.query[idx], self.face[idx], self.edge[idx], int(stream), step, slot)
            self._key_prefix = rng.hash_keys(self.seed, self.query, self.face, self.edge)
        return rng.uniform_after(self._key_prefix[idx], int(stream), step, slot)
