"""Random Seed Bisection (paper Section 2.1; Ouellette & Fiume's linear-light RSB).

Given V(lo) ≠ V(hi) with exactly one discontinuity between them, find its
location to within ε. The first probe is uniform at random in [lo, hi] and
every later probe is the midpoint of the interval kept; iteration stops when
hi − lo < 2ε and answers the midpoint. Because of the random first probe the
expected answer is a continuous function of the true location, so
neighbouring texels do not band. All segments advance in lockstep; a segment
drops out of the batch as soon as its interval is small enough.
"""
from __future__ import annotations

import numpy as np

from ..rng import Stream


def rsb(probe, idx, lo, hi, v_lo, eps: float, salt: int = 0) -> np.ndarray:
    """Discontinuity locations (k,) for segments ``idx`` of ``probe``.

    ``lo``, ``hi`` (k,) bound the search on the segment's own t axis;
    ``v_lo`` (k,) is V(lo). ``salt`` separates several RSB runs on one segment
    (e.g. TDF's two halves) so their random seeds are independent.
    """
    idx = np.asarray(idx)
    lo = np.array(lo, dtype=np.float64, copy=True)
    hi = np.array(hi, dtype=np.float64, copy=True)
    v_lo = np.asarray(v_lo, dtype=bool)
    if idx.size == 0:
        return lo
    width = hi - lo
    m = lo + width * probe.uniform(idx, Stream.RSB_SEED, salt)
    active = np.flatnonzero(width >= 2.0 * eps)
    m[width < 2.0 * eps] = 0.5 * (lo + hi)[width < 2.0 * eps]
    while active.size:
        v = probe.visible(idx[active], m[active])
        left = v != v_lo[active]  # the change of visibility lies in [lo, m]
        hi[active] = np.where(left, m[active], hi[active])
        lo[active] = np.where(left, lo[active], m[active])
        m[active] = 0.5 * (lo[active] + hi[active])
        active = active[(hi[active] - lo[active]) >= 2.0 * eps]
    return m


def max_rsb_steps(width: float, eps: float) -> int:
    """Worst-case number of tests RSB spends on an interval of ``width``."""
    if width < 2.0 * eps:
        return 0
    # The random first probe leaves at most the whole interval; each later
    # probe halves it, until it is below 2ε.
    return 1 + int(np.ceil(np.log2(width / (2.0 * eps))))
