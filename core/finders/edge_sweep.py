"""Discontinuities along every light edge of every shading point, in sweep order.

For each segment (a (point, edge) pair) with end visibilities V(0), V(1):
RSB when they differ (one discontinuity, Section 2.1), TDF when they agree
(zero or two, Section 2.2). RSB needs no history, so all RSB segments run in
one batch. TDF's coherence heuristics read the state the previous adjacent
pixel left on the same edge; they are resolved by fixed-point rounds (see
``sweep_edges``) that reproduce the sequential left-to-right sweep exactly.
The answer depends only on each row, never on how the rows are chunked.
"""
from __future__ import annotations

import numpy as np

from ..vec3 import all_last, gather
from .rsb import rsb
from .tdf import NO_STATE, tdf


def chain_depth(parent: np.ndarray) -> np.ndarray:
    """Length of each element's parent chain (parent < 0 is a root), by
    pointer jumping: O(n log depth) with no Python loop over elements."""
    parent = np.asarray(parent, dtype=np.int64)
    depth = (parent >= 0).astype(np.int64)
    anc = parent.copy()
    while True:
        has = np.flatnonzero(anc >= 0)
        if not has.size:
            return depth
        up = anc[has]
        depth_new = depth.copy()
        depth_new[has] += depth[up]
        anc_new = anc.copy()
        anc_new[has] = anc[up]
        depth, anc = depth_new, anc_new


def sweep_edges(probe, v0, v1, prev, eps: float, nu: float):
    """Discontinuities on every segment of ``probe``.

    ``v0``, ``v1`` (M,): visibility at t = 0 and t = 1. ``prev`` (M,): index of
    the same edge's segment at the previous adjacent pixel, or −1 (it must
    come earlier in the sweep, i.e. the chains have no cycles).
    Returns (count (M,) in {0, 1, 2}, p (M, 2) sorted t values, nan where absent).
    """
    v0 = np.asarray(v0, dtype=bool)
    v1 = np.asarray(v1, dtype=bool)
    prev = np.asarray(prev, dtype=np.int64)
    m = v0.size
    count = np.full(m, NO_STATE, dtype=np.int64)
    p = np.full((m, 2), np.nan)

    single = np.flatnonzero(v0 != v1)
    count[single] = 1
    p[single, 0] = rsb(probe, single, np.zeros(single.size), np.ones(single.size), v0[single], eps)

    # TDF segments: each one's answer is a pure function of its predecessor's
    # state (its random numbers are keyed by the segment), so the sequential
    # sweep is reproduced exactly by speculation and repair: round one runs
    # every TDF segment at once assuming its TDF predecessor found nothing
    # (P = 0, the common case away from shadows). A segment is "dirty" when
    # the state it was computed from differs from its predecessor's current
    # state. Each further round recomputes the first dirty segment of every
    # chain (its predecessor is then final), so no segment is recomputed
    # more than once and the rounds number about the longest run of
    # two-discontinuity edges along a row, not the row's length.
    double = np.flatnonzero(v0 == v1)
    if not double.size:
        return count, p
    is_double = v0 == v1
    parent = np.where(is_double & (prev >= 0), prev, -1)
    parent = np.where((parent >= 0) & is_double[np.maximum(parent, 0)], parent, -1)
    depth = chain_depth(parent)
    root = chain_root(parent)
    used_count = np.full(m, NO_STATE, dtype=np.int64)  # predecessor state each segment used
    used_p = np.full((m, 2), np.nan)
    used_v0 = np.zeros(m, dtype=bool)
    spent = np.zeros(m, dtype=np.int64)  # tests of each segment's latest evaluation

    def evaluate(seg, from_prev):
        pv = np.where(from_prev, prev[seg], 0)
        used_count[seg] = np.where(from_prev, count[pv], NO_STATE)
        used_p[seg] = np.where(from_prev[:, None], gather(p, pv), np.nan)
        used_v0[seg] = np.where(from_prev, v0[pv], False)
        probe.redone += int(spent[seg].sum())
        base = probe.tests[seg] - spent[seg]
        probe.tests[seg] = base
        count[seg], p[seg] = tdf(probe, seg, v0[seg], used_count[seg], gather(used_p, seg), used_v0[seg], nu, eps)
        spent[seg] = probe.tests[seg] - base

    def stale(seg):
        """Segments whose predecessor's state is not the one they used
        (NO_STATE and an empty predecessor both mean P = 0)."""
        pv = parent[seg]
        c = count[pv]
        now_zero = c <= 0
        used_zero = used_count[seg] <= 0
        now_p, used = gather(p, pv), gather(used_p, seg)
        same_p = all_last((now_p == used) | (np.isnan(now_p) & np.isnan(used)))
        same = np.where(now_zero, used_zero, (c == used_count[seg]) & same_p & ((c != 1) | (v0[pv] == used_v0[seg])))
        return ~same

    # Round one: exact where the predecessor is an RSB segment (or none).
    evaluate(double, prev[double] >= 0)
    chained = double[parent[double] >= 0]
    dirty = chained[stale(chained)]
    succ_of = np.full(m, -1, dtype=np.int64)  # each chained segment's successor in its chain
    succ_of[parent[chained]] = chained
    while dirty.size:
        order = np.lexsort((depth[dirty], root[dirty]))
        d = dirty[order]
        first = d[np.r_[True, root[d][1:] != root[d][:-1]]]
        evaluate(first, np.ones(first.size, dtype=bool))
        # The successors of the repaired segments may now be stale; segments
        # farther down a chain wait for their own turn.
        nxt = succ_of[first]
        nxt = nxt[nxt >= 0]
        rest = np.setdiff1d(dirty, first, assume_unique=True)
        dirty = np.union1d(rest, nxt[stale(nxt)]) if nxt.size else rest
    return count, p


def chain_root(parent: np.ndarray) -> np.ndarray:
    """The first element of each element's parent chain, by pointer jumping."""
    anc = np.where(parent >= 0, parent, np.arange(len(parent)))
    while True:
        nxt = anc[anc]
        if np.array_equal(nxt, anc):
            return anc
        anc = nxt
