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


class SegmentProbe:
    def __init__(self, visibility, points, a, b, query, face, edge, seed: int):
        self.visibility = visibility
        a = np.asarray(a, dtype=np.float64)
        m = len(a)
        # One (M, 9) table [point | a | b - a]: a probe step gathers one row
        # per segment with one np.take (three fancy gathers cost ~3x more).
        self._rows = np.empty((m, 9))
        self._rows[:, 0:3] = np.asarray(points, dtype=np.float64)
        self._rows[:, 3:6] = a
        np.subtract(np.asarray(b, dtype=np.float64), a, out=self._rows[:, 6:9])
        self.points, self.a, self.ab = self._rows[:, 0:3], self._rows[:, 3:6], self._rows[:, 6:9]
        self.query = np.broadcast_to(np.asarray(query, dtype=np.int64), (m,))
        self.face = np.broadcast_to(np.asarray(face, dtype=np.int64), (m,))
        self.edge = np.broadcast_to(np.asarray(edge, dtype=np.int64), (m,))
        self.seed = int(seed)
        self.tests = np.zeros(m, dtype=np.int64)
        self.redone = 0  # tests re-spent by TDF's fixed-point rounds (not in ``tests``)
        self._key_prefix = None  # hash of (seed, query, face, edge) per segment, made at the first draw

    def __len__(self):
        return len(self.a)

    def at(self, idx, t) -> np.ndarray:
        """World positions x(t) of segments ``idx``."""
        r = np.take(self._rows, idx, axis=0)
        return r[:, 3:6] + np.asarray(t)[:, None] * r[:, 6:9]

    def visible(self, idx, t) -> np.ndarray:
        """V(t) for segments ``idx`` (unique indices) at parameters ``t``."""
        idx = np.asarray(idx)
        if idx.size == 0:
            return np.zeros(0, dtype=bool)
        self.tests[idx] += 1
        r = np.take(self._rows, idx, axis=0)
        return ~self.visibility.occluded(r[:, 0:3], r[:, 3:6] + np.asarray(t)[:, None] * r[:, 6:9])

    def uniform(self, idx, stream: rng.Stream, step, slot=0) -> np.ndarray:
        """Random numbers of segments ``idx``; ``slot`` broadcasts for extra draws."""
        if self._key_prefix is None:
            if 2 * np.size(idx) < len(self):
                # A draw for few of the segments (MF's bulging ones): hash just those.
                return rng.uniform(self.seed, self.query[idx], self.face[idx], self.edge[idx], int(stream), step, slot)
            self._key_prefix = rng.hash_keys(self.seed, self.query, self.face, self.edge)
        return rng.uniform_after(self._key_prefix[idx], int(stream), step, slot)
