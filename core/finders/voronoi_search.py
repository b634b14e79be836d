"""Voronoi Search (paper Section 2.2, "State P = 0").

Is there any t in [lo, hi] with V(t) ≠ V_ref? Probe a uniform random point
first, then always the midpoint of the largest gap between known points
(ties broken at random), succeeding as soon as a probe differs from V_ref and
giving up when the largest gap is below ν (after the first probe, which is
always made). If V differs from V_ref on any
interval wider than ν, VS finds it.

Known points live in a sorted array per segment that grows by one column a
probe: gaps above ν are split in halves, so at most 2/ν + 2 gaps ever exist
(plus the random first probe).
"""
from __future__ import annotations

import numpy as np

from ..rng import Stream
from ..vec3 import count_last, gather, gather_slots, max_last, take_slots


def voronoi_search(probe, idx, lo, hi, v_ref, nu: float):
    """Returns (found (k,) bool, m (k,) a t with V(m) ≠ V_ref where found)."""
    idx = np.asarray(idx)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    v_ref = np.asarray(v_ref, dtype=bool)
    k = idx.size
    found = np.zeros(k, dtype=bool)
    m = np.full(k, np.nan)
    if k == 0:
        return found, m
    # The random first probe x0 is made whatever the interval's width: the
    # paper tests V(x0) before it looks at any gap (Section 2.2, "State
    # P = 0"), so an interval narrower than nu (TDF's P = 1 search between
    # p1 and t_v near an end) still gets one probe; only the gap-halving
    # steps after it stop below nu.
    active = np.flatnonzero(hi > lo)
    x = lo[active] + (hi - lo)[active] * probe.uniform(idx[active], Stream.VS_FIRST, 0)
    # Known points per active segment, kept sorted: every probe lies inside
    # the gap it halves, so it is inserted at that gap's end (``at``) and no
    # row is ever re-sorted. The searches still running are compacted with
    # their geometry (``rows``) and reference visibility, once a step; each
    # search's tests are added to the probe when it stops.
    pts = np.stack([lo[active], hi[active]], axis=1)
    at = np.ones(active.size, dtype=np.int64)
    a_ref = v_ref[active]
    rows = probe.rows(idx[active])
    steps = np.zeros(k, dtype=np.int64)
    column = 2
    step = 0
    while active.size:
        step += 1
        hit = probe.trace_rows(rows, x) != a_ref
        column += 1
        found[active[hit]] = True
        m[active[hit]] = x[hit]
        # The probe joins the known points (for the rows that hit too: they
        # leave below, and each row's arithmetic is its own).
        j = np.arange(column)[None, :]
        pts = take_slots(pts, j - (j > at[:, None]))
        pts[np.arange(active.size), at] = x
        # Largest gap between the sorted known points.
        gaps = pts[:, 1:] - pts[:, :-1]
        gaps[~np.isfinite(gaps)] = -1.0
        gmax = max_last(gaps)
        stay = ~hit & (gmax >= nu)
        if not stay.all():
            steps[active[~stay]] = step
            keep = np.flatnonzero(stay)
            active, gmax, a_ref = active[keep], gmax[keep], a_ref[keep]
            pts, gaps = gather(pts, keep), gather(gaps, keep)
            if not active.size:
                break
            rows = probe.take_rows(rows, keep)
        # Random tie-break among the gaps equal to the largest (drawn only
        # where two or more tie: a lone largest gap needs no draw).
        tie = gaps >= gmax[:, None] * (1.0 - 1e-12)
        slot = np.argmax(tie, axis=1)
        tied = np.flatnonzero(count_last(tie) > 1)
        if tied.size:
            u = probe.uniform(idx[active[tied]][:, None], Stream.VS_TIE, column, np.arange(gaps.shape[1]))
            slot[tied] = np.argmax(np.where(tie[tied], u, -1.0), axis=1)
        r = np.arange(active.size)
        x = 0.5 * (gather_slots(pts, r, slot) + gather_slots(pts, r, slot + 1))
        at = slot + 1
    np.add.at(probe.tests, idx, steps)
    return found, m
