"""Discontinuities along every light edge of every shading point, in sweep order.

For each segment (a (point, edge) pair) with end visibilities V(0), V(1):
RSB when they differ (one discontinuity, Section 2.1), TDF when they agree
(zero or two, Section 2.2). RSB needs no history, so all RSB segments run in
one batch. TDF's coherence heuristics read the state the previous adjacent
pixel left on the same edge, so TDF runs in waves: wave w holds the segments
whose chain of TDF predecessors is w long. Rows of texels all advance at once,
column by column, and the answer depends only on each row, never on how the
rows are chunked.
"""
from __future__ import annotations

import numpy as np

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

    double = v0 == v1
    # A TDF segment waits only for a TDF predecessor; RSB ones are known now.
    parent = np.where(double & (prev >= 0), prev, -1)
    parent = np.where((parent >= 0) & double[np.maximum(parent, 0)], parent, -1)
    depth = np.where(double, chain_depth(parent), -1)
    order = np.argsort(depth, kind="stable")
    order = order[depth[order] >= 0]
    bounds = np.flatnonzero(np.diff(depth[order])) + 1
    for wave in np.split(order, bounds):
        if not wave.size:
            continue
        pv = prev[wave]
        has = pv >= 0
        pv_safe = np.where(has, pv, 0)
        prev_count = np.where(has, count[pv_safe], NO_STATE)
        prev_p = np.where(has[:, None], p[pv_safe], np.nan)
        prev_v0 = np.where(has, v0[pv_safe], False)
        count[wave], p[wave] = tdf(probe, wave, v0[wave], prev_count, prev_p, prev_v0, nu, eps)
    return count, p
