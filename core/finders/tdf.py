"""Two Discontinuity Finding with pixel-to-pixel coherence (paper Section 2.2).

When V(0) = V(1) a segment has zero or two discontinuities (for occluders of
the paper's class). TDF looks for one m with V(m) ≠ V(0), then runs RSB on
[0, m] and [m, 1]. Where to look first comes from what the previous adjacent
pixel found on the same edge (its count P and locations p1, p2):

- P = 0: Voronoi Search on [0, 1];
- P = 1: one endpoint changed visibility since then, at t_v; probe
  (p1 + t_v)/2, and if that fails, VS between p1 and t_v;
- P = 2: probe (p1 + p2)/2, and if that fails, VS on [0, 1].
"""
from __future__ import annotations

import numpy as np

from .rsb import rsb
from .voronoi_search import voronoi_search

NO_STATE = -1  # the previous pixel did not compute this edge: behave as P = 0


def tdf(probe, idx, v_end, prev_count, prev_p, prev_v0, nu: float, eps: float):
    """TDF on segments ``idx`` whose ends are both ``v_end`` (k,) visible.

    ``prev_count`` (k,) in {NO_STATE, 0, 1, 2}, ``prev_p`` (k, 2) and
    ``prev_v0`` (k,) (V(0) at the previous pixel) describe the coherence
    state. Returns (count (k,) in {0, 2}, p (k, 2) sorted, nan where absent).
    """
    found, m = tdf_locate(probe, idx, v_end, prev_count, prev_p, prev_v0, nu)
    hit = np.flatnonzero(found)
    h_idx, h_lo, h_hi, h_v, h_salt = tdf_halves(np.asarray(idx)[hit], m[hit], np.asarray(v_end, dtype=bool)[hit])
    return tdf_answer(found, rsb(probe, h_idx, h_lo, h_hi, h_v, eps, h_salt))


def tdf_locate(probe, idx, v_end, prev_count, prev_p, prev_v0, nu: float):
    """TDF's first part: (found (k,) bool, m (k,) a t with V(m) ≠ V(ends) where found)."""
    idx = np.asarray(idx)
    k = idx.size
    v_end = np.asarray(v_end, dtype=bool)
    prev_count = np.asarray(prev_count)
    prev_p = np.asarray(prev_p, dtype=np.float64).reshape(k, 2)
    found = np.zeros(k, dtype=bool)
    m = np.full(k, np.nan)
    lo, hi = np.zeros(k), np.ones(k)  # where VS looks if the guess fails

    # P = 1: the endpoint whose visibility changed is t_v; guess between it and p1.
    one = prev_count == 1
    t_v = np.where(np.asarray(prev_v0, dtype=bool) == v_end, 1.0, 0.0)
    guess = np.where(one, 0.5 * (prev_p[:, 0] + t_v), 0.5 * (prev_p[:, 0] + prev_p[:, 1]))
    lo = np.where(one, np.minimum(prev_p[:, 0], t_v), lo)
    hi = np.where(one, np.maximum(prev_p[:, 0], t_v), hi)
    # P = 2: guess the midpoint of the previous pixel's two discontinuities.
    guessing = np.flatnonzero(one | (prev_count == 2))
    if guessing.size:
        v = probe.visible(idx[guessing], guess[guessing])
        hit = v != v_end[guessing]
        found[guessing[hit]] = True
        m[guessing[hit]] = guess[guessing[hit]]

    # Otherwise (or when the guess failed): Voronoi Search.
    search = np.flatnonzero(~found)
    if search.size:
        f, x = voronoi_search(probe, idx[search], lo[search], hi[search], v_end[search], nu)
        found[search[f]] = True
        m[search[f]] = x[f]
    return found, m


def tdf_halves(idx, m, v_end):
    """RSB's arguments (idx, lo, hi, V(lo), salt) for the two discontinuities
    of segments ``idx`` around their points ``m``: [0, m] (salt 1) first,
    then [m, 1] (salt 2), as ONE batch of 2k searches."""
    k = len(idx)
    return (np.concatenate([idx, idx]), np.concatenate([np.zeros(k), m]), np.concatenate([m, np.ones(k)]),
            np.concatenate([v_end, ~v_end]), np.repeat(np.array([1, 2], dtype=np.int64), k))


def tdf_answer(found, t):
    """(count (k,), p (k, 2)) from ``found`` and the RSB answers ``t`` of
    ``tdf_halves`` for the found segments (in order)."""
    count = np.where(found, 2, 0)
    p = np.full((found.size, 2), np.nan)
    hit = np.flatnonzero(found)
    p[hit, 0] = t[: hit.size]
    p[hit, 1] = t[hit.size:]
    return count, p
