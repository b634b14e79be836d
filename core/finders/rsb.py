"""Random Seed Bisection (paper Section 2.1; Ouellette & Fiume's linear-light RSB).

Given V(lo) ≠ V(hi) with exactly one discontinuity between them, find its
location to within ε. The first probe is uniform at random in [lo, hi] and
every later probe is the midpoint of the interval kept; iteration stops when
hi − lo < 2ε and answers the midpoint. Because of the random first probe the
expected answer is a continuous function of the true location, so
neighbouring texels do not band. All segments advance in lockstep; a segment
drops out of the batch as soon as its interval is small enough.

Several searches may run on one segment in one batch (``idx`` may repeat,
each with its own ``salt``): every search is independent of the others, so
merging searches that callers would run one after the other (TDF's two
halves, the RSB and TDF segments of a sweep) changes no answer and no test
count, only the number of visibility batches.
"""
from __future__ import annotations

import numpy as np

from ..rng import Stream


def rsb(probe, idx, lo, hi, v_lo, eps: float, salt=0) -> np.ndarray:
    """Discontinuity locations (k,) for segments ``idx`` of ``probe``.

    ``lo``, ``hi`` (k,) bound the search on the segment's own t axis;
    ``v_lo`` (k,) is V(lo). ``salt`` (an int, or (k,) ints) separates several
    RSB runs on one segment (e.g. TDF's two halves) so their random seeds
    are independent.
    """
    idx = np.asarray(idx)
    lo = np.array(lo, dtype=np.float64, copy=True)
    hi = np.array(hi, dtype=np.float64, copy=True)
    v_lo = np.asarray(v_lo, dtype=bool)
    if idx.size == 0:
        return lo
    width = hi - lo
    m = lo + width * probe.uniform(idx, Stream.RSB_SEED, salt)
    narrow = width < 2.0 * eps
    m[narrow] = 0.5 * (lo + hi)[narrow]
    # The searches still running, compacted (their geometry too): a step
    # gathers nothing, and searches that finish are written back and dropped.
    # Searches of equal widths finish together, so mostly nothing is
    # dropped until the last step.
    pos = np.flatnonzero(width >= 2.0 * eps)
    steps = np.zeros(idx.size, dtype=np.int64)  # tests per search, added to the probe once
    a_lo, a_hi, a_m, a_v = lo[pos], hi[pos], m[pos], v_lo[pos]
    rows = probe.rows(idx[pos])
    step = 0
    while pos.size:
        step += 1
        left = probe.trace_rows(rows, a_m) != a_v  # the change of visibility lies in [lo, m]
        # np.where, not np.copyto(..., where=): a masked copy costs twice as much.
        a_lo, a_hi = np.where(left, a_lo, a_m), np.where(left, a_m, a_hi)
        a_m = 0.5 * (a_lo + a_hi)
        go = (a_hi - a_lo) >= 2.0 * eps
        if not go.all():
            done = ~go
            m[pos[done]] = a_m[done]
            steps[pos[done]] = step
            keep = np.flatnonzero(go)
            pos, a_lo, a_hi, a_m, a_v = pos[keep], a_lo[keep], a_hi[keep], a_m[keep], a_v[keep]
            if keep.size:
                rows = probe.take_rows(rows, keep)
    np.add.at(probe.tests, idx, steps)
    return m


def max_rsb_steps(width: float, eps: float) -> int:
    """Worst-case number of tests RSB spends on an interval of ``width``."""
    if width < 2.0 * eps:
        return 0
    # The random first probe leaves at most the whole interval; each later
    # probe halves it, until it is below 2ε.
    return 1 + int(np.ceil(np.log2(width / (2.0 * eps))))
