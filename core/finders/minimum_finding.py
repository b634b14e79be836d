"""Minimum Finding: the occluder point closest to an empty edge (paper Section 3.3, Fig. 4).

For an ill-conditioned triangle relabelled with apex v0 and empty edge v1v2
(C011, C022, and the halves of a split C002), the occluder outline runs from
d1 (the discontinuity on v0v1 farthest from v0) to d2 (the one on v0v2
farthest from v0). Parametrise the empty edge v(f) = (1 - f) v1 + f v2 and let
d(f) be the outline point on v0 -> v(f) farthest from v0; D(f) is its
distance to the line v1v2. D(f) is found by testing the point i(f) where
v0 -> v(f) crosses the chord d1-d2: if V(i) = V(v(f)) the outline does not
bulge past the chord there and D is the chord's distance; otherwise RSB from
i to v(f), at tolerance mu * mf_inner_ratio (the paper's "one order of
magnitude more precise"), locates d(f). D(0), D(1) are d1's and d2's
distances and cost no test.

MF (Fig. 4, with its typo ``maxMid`` read as ``lineMid``) rejects a D that
cannot be concave upward from one random mid-point, then shrinks [lo, hi]
around the minimum until hi - lo <= mu. All units run in lockstep: every
sub-step evaluates D for the still-active units in one batch (one V(i) test
plus one lockstep RSB), and units that have finished are masked out. The
random mid-point and each evaluation's RSB seed are keyed by the unit's own
(query, face, key) and by the evaluation's step number, which depends only
on that unit's history, so chunking never changes an answer.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import rng
from ..vec3 import along, cross, dot, norm
from .rsb import rsb
from .segment_probe import SegmentProbe


@dataclass
class MFResult:
    accepted: np.ndarray  # (U,) bool: MF returned TRUE and d(m) is nearer the edge than d1 and d2
    point: np.ndarray  # (U, 3) d(m) (meaningful where accepted)
    distance: np.ndarray  # (U,) D(m)
    returned_true: np.ndarray  # (U,) bool: Fig. 4 returned TRUE
    tests: np.ndarray  # (U,) int64 visibility tests spent


class _BoundaryDistance:
    """Evaluates D(f) and d(f) for subsets of the units (one batch each)."""

    def __init__(self, visibility, points, verts, d1, d2, v_edge, query, face, key, seed, inner_eps):
        self.visibility = visibility
        self.points = points
        self.v0, self.v1, self.v2 = verts[:, 0], verts[:, 1], verts[:, 2]
        e1 = self.v1 - self.v0
        e2 = self.v2 - self.v0
        # Fractions of d1 along v0->v1 and d2 along v0->v2: the chord d1-d2 is
        # x/a1 + y/b2 = 1 in the affine frame (v0; e1, e2).
        self.a1 = np.maximum(dot(d1 - self.v0, e1) / dot(e1, e1), 1e-12)
        self.b2 = np.maximum(dot(d2 - self.v0, e2) / dot(e2, e2), 1e-12)
        edge = self.v2 - self.v1
        # Height of v0 over the line v1v2: D = h (1 - s) for a point at
        # fraction s along v0 -> v(f).
        self.h = norm(cross(self.v0 - self.v1, edge)) / norm(edge)
        self.v_edge = v_edge
        self.query, self.face, self.key = query, face, key
        self.seed = seed
        # The units' (seed, query, face, key) hashed once: every evaluation's
        # probe continues from it.
        self.key_prefix = rng.hash_keys(seed, query, face, key)
        self.inner_eps = inner_eps
        self.tests = np.zeros(len(points), dtype=np.int64)
        self.d0 = self.h * (1.0 - self.a1)
        self.d1 = self.h * (1.0 - self.b2)

    def __call__(self, idx, f, step):
        """(D (k,), d(f) (k, 3)) for units ``idx`` at edge parameters ``f``."""
        # Row gathers by np.take: several times faster than fancy indexing on (U, 3).
        v0 = np.take(self.v0, idx, axis=0)
        vf = (1.0 - f)[:, None] * np.take(self.v1, idx, axis=0) + f[:, None] * np.take(self.v2, idx, axis=0)
        s_chord = 1.0 / ((1.0 - f) / self.a1[idx] + f / self.b2[idx])
        s_chord = np.clip(s_chord, 0.0, 1.0)
        i_point = along(v0, s_chord, vf - v0)
        probe = SegmentProbe(self.visibility, np.take(self.points, idx, axis=0), i_point, vf,
                             self.query[idx], self.face[idx], self.key[idx], self.seed,
                             key_prefix=np.take(self.key_prefix, idx))
        local = np.arange(len(idx))
        v_i = probe.visible(local, np.zeros(len(idx)))
        s = s_chord.copy()
        bulge = np.flatnonzero(v_i != self.v_edge[idx])
        if bulge.size:
            t = rsb(probe, bulge, np.zeros(bulge.size), np.ones(bulge.size), v_i[bulge], self.inner_eps, salt=step)
            s[bulge] = s_chord[bulge] + t * (1.0 - s_chord[bulge])
        self.tests[idx] += probe.tests  # idx holds each unit once
        return self.h[idx] * (1.0 - s), along(v0, s, vf - v0)


def minimum_finding(visibility, points, verts, d1, d2, v_edge, query, face, key,
                    seed: int, mu: float, inner_ratio: float) -> MFResult:
    """Fig. 4 over U units in lockstep.

    ``points`` (U, 3) shading points; ``verts`` (U, 3, 3) the relabelled
    triangle (apex v0, empty edge v1v2); ``d1``, ``d2`` (U, 3); ``v_edge``
    (U,) = V(v1) = V(v(f)) (the empty edge has one visibility); ``query``,
    ``face``, ``key`` (U,) the unit's random-number keys.
    """
    points = np.asarray(points, dtype=np.float64)
    u = len(points)
    D = _BoundaryDistance(visibility, points, np.asarray(verts, dtype=np.float64), np.asarray(d1, dtype=np.float64),
                          np.asarray(d2, dtype=np.float64), np.asarray(v_edge, dtype=bool),
                          np.asarray(query, dtype=np.int64), np.asarray(face, dtype=np.int64),
                          np.asarray(key, dtype=np.int64), seed, mu * inner_ratio)
    if u == 0:
        z = np.zeros(0, dtype=bool)
        return MFResult(z, np.zeros((0, 3)), np.zeros(0), z, np.zeros(0, dtype=np.int64))
    lo, hi = np.zeros(u), np.ones(u)
    d_lo, d_hi = D.d0.copy(), D.d1.copy()
    mid = rng.uniform(seed, D.query, D.face, D.key, int(rng.Stream.MF_MID), 0)
    everyone = np.arange(u)
    d_mid, p_mid = D(everyone, mid, 0)

    # Reject boundaries that cannot be concave upward (Fig. 4's two tests).
    low = np.minimum(d_lo, d_hi)
    line_mid = (d_lo * (hi - mid) + d_hi * (mid - lo)) / (hi - lo)
    rejected = ((d_mid > d_lo) & (d_mid > d_hi)) | ((d_mid > low) & (d_mid > line_mid))
    returned_true = ~rejected
    active = np.flatnonzero(returned_true & ((hi - lo) > mu))
    step = 1
    while active.size:
        a = active
        low = np.minimum(d_lo[a], d_hi[a])
        above = d_mid[a] > low  # the minimum lies towards the lower end
        lower_left = d_lo[a] < d_hi[a]
        # Branch A: shrink towards the lower end, re-evaluate at the new mid.
        new_lo = np.where(above & ~lower_left, mid[a], lo[a])
        new_hi = np.where(above & lower_left, mid[a], hi[a])
        new_dlo = np.where(above & ~lower_left, d_mid[a], d_lo[a])
        new_dhi = np.where(above & lower_left, d_mid[a], d_hi[a])
        mid_lo = 0.5 * (lo[a] + mid[a])
        mid_hi = 0.5 * (hi[a] + mid[a])
        f_eval = np.where(above, 0.5 * (new_lo + new_hi), mid_lo)
        d_eval, p_eval = D(a, f_eval, step)
        step += 1
        # Branch A done.
        ia = a[above]
        lo[ia], hi[ia], d_lo[ia], d_hi[ia] = new_lo[above], new_hi[above], new_dlo[above], new_dhi[above]
        mid[ia], d_mid[ia], p_mid[ia] = f_eval[above], d_eval[above], p_eval[above]
        # Branch B: compare the lower sub-interval's mid-point first.
        b = ~above
        go_left = b & (d_eval < d_mid[a])
        il = a[go_left]
        hi[il], d_hi[il] = mid[il], d_mid[il]
        mid[il], d_mid[il], p_mid[il] = mid_lo[go_left], d_eval[go_left], p_eval[go_left]
        rest = b & ~go_left
        if np.any(rest):
            ir = a[rest]
            d_ml = d_eval[rest]
            m_lo, m_hi = mid_lo[rest], mid_hi[rest]
            d_mh, p_mh = D(ir, m_hi, step)
            right = d_mh < d_mid[ir]
            irr, irc = ir[right], ir[~right]
            lo[irr], d_lo[irr] = mid[irr], d_mid[irr]
            mid[irr], d_mid[irr], p_mid[irr] = m_hi[right], d_mh[right], p_mh[right]
            # Minimum in [midlo, midhi]: mid stays.
            lo[irc], d_lo[irc] = m_lo[~right], d_ml[~right]
            hi[irc], d_hi[irc] = m_hi[~right], d_mh[~right]
        step += 1
        active = active[(hi[active] - lo[active]) > mu]
    # Nearer than both ends by more than the inner RSB's own error (a d(f)
    # found on i -> v(f) is off by at most inner_eps * |i v(f)|, i.e. by at
    # most inner_eps * max(D0, D1) in D): a straight outline lying on the
    # chord (D constant or monotone) must not gain a noise vertex.
    margin = D.inner_eps * np.maximum(D.d0, D.d1) + 1e-9 * D.h
    accepted = returned_true & (d_mid < np.minimum(D.d0, D.d1) - margin)
    return MFResult(accepted, p_mid, d_mid, returned_true, D.tests)
