"""Outline refinement: one more boundary point on each chord of a visible-domain polygon.

The paper joins the discontinuities found on a triangle's edges by straight
chords (Section 3.1, C112/C222) and adds at most one interior point, MF's
d(m) (Section 3.3). For a convex occluder the true outline between two
joined discontinuities A, B is a convex arc, so the chord cuts off a lens
and the shadow is systematically too light (or, for a visibility hole, too
dark). Refinement locates the outline once more per chord, where the lens is
widest in the middle: test the chord's midpoint c; if c has the minority
polygon's visibility the outline bulges outwards and lies between c and the
triangle boundary along the chord's outward normal; otherwise it bulges
inwards, between c and the triangle's odd vertex (whose visibility is the
minority's) or, where there is none, the polygon's centroid (tested too;
refinement is skipped where that test contradicts). RSB on that segment gives a point of
the outline, inserted between A and B. Each level doubles the chords, so
the inscribed polygon converges to the outline for shapes of the paper's
class; level 0 is the paper's polygon exactly.

A polygon edge is a chord when its endpoints do not lie on one triangle
edge (edges along the triangle boundary are exact and never refined).
Random numbers: the RSB seed is keyed by the unit's ``key`` plus the chord's
level and slot, so refinement stays independent of chunking.
"""
from __future__ import annotations

import numpy as np

from ..finders.rsb import rsb
from ..finders.segment_probe import SegmentProbe
from ..vec3 import along, cross, dot, gather, gather_slots, kept_first, min_last, norm, take_slots
from .configurations import MINORITY_CAPACITY

MAX_CHORDS = 3  # per minority polygon of the paper's class (C222, or C022 with MF)


def chord_mask(polys, counts, tri):
    """(U, K) bool: polygon edge k -> k+1 is a chord (not along a triangle edge)."""
    return _chords(_vertices_on_edges(polys, counts, _triangle_edges(tri)), counts)


def _triangle_edges(tri):
    """Each triangle's edges e, tri[e] -> tri[e + 1]: (start (U, 3, 3),
    direction (U, 3, 3), squared length (U, 3)), made once per batch."""
    ab = tri[:, [1, 2, 0]] - tri
    return tri, ab, dot(ab, ab)


def _on_triangle_edges(x, edges, rows, tol=1e-7):
    """(R, 3) bool: point x[r] (R, 3) lies on edge e of triangle rows[r]
    (``_triangle_edges``), within ``tol`` relative to the edge's length."""
    a, ab, L2 = (gather(z, rows) for z in edges)
    xa = x[:, None, :] - a
    t = dot(xa, ab) / np.maximum(L2, 1e-300)
    off = xa - t[..., None] * ab
    dist2 = dot(off, off)
    return (dist2 <= (tol * tol) * L2) & (t >= -tol) & (t <= 1 + tol)


def _vertices_on_edges(polys, counts, edges):
    """(U, K, 3) bool: real vertex k of polygon u lies on edge e of its
    triangle (``_triangle_edges``; False on padding and on polygons of
    fewer than 3 vertices)."""
    u, k = polys.shape[:2]
    real = (np.arange(k)[None, :] < counts[:, None]) & (counts[:, None] >= 3)
    ru, rk = np.nonzero(real)
    on = np.zeros((u, k, 3), dtype=bool)
    on[ru, rk] = _on_triangle_edges(gather_slots(polys, ru, rk), edges, ru)
    return on


def _chords(on, counts):
    """``chord_mask`` from the vertices' edge flags ``on``: an edge k -> k+1
    lies along triangle edge e when both its ends do (the next vertex of a
    real one is real)."""
    u, k = on.shape[:2]
    nxt = np.where(np.arange(k)[None, :] + 1 < counts[:, None], np.arange(k)[None, :] + 1, 0)
    real = (np.arange(k)[None, :] < counts[:, None]) & (counts[:, None] >= 3)
    ru, rk = np.nonzero(real)
    both = gather_slots(on, ru, rk) & gather_slots(on, ru, gather_slots(nxt, ru, rk))
    along = both[:, 0] | both[:, 1] | both[:, 2]  # np.any over 3 entries costs several times more
    out = np.zeros((u, k), dtype=bool)
    out[ru, rk] = ~along
    return out


def _exit_point(c, n, edges, rows, normal):
    """Where the ray c + s n (s > 0) leaves triangle rows[i] (c inside it;
    ``edges`` from ``_triangle_edges``, ``normal`` its (U, 3) normals)."""
    # The three edges at once (C, 3, 3): edge e runs p = tri[e] -> q = tri[e + 1].
    p, pq = gather(edges[0], rows), gather(edges[1], rows)
    nrm = gather(normal, rows)[:, None, :]
    den = dot(cross(n[:, None, :], pq), nrm)
    ok = np.abs(den) > 1e-300
    den = np.where(ok, den, 1.0)
    pc = p - c[:, None, :]
    s = dot(cross(pc, pq), nrm) / den
    w = dot(cross(pc, n[:, None, :]), nrm) / den
    hit = ok & (s > 1e-12) & (w >= -1e-9) & (w <= 1 + 1e-9)
    best = min_last(np.where(hit, s, np.inf))
    best = np.where(np.isfinite(best), best, 0.0)
    return c + best[:, None] * n


def _compact(polys, keep, counts, capacity, *more):
    """Drop vertices where ``keep`` is False (``counts``: each row's kept
    ones), pad with the last kept vertex; arrays ``more`` (U, K, ...)
    aligned with ``polys`` are compacted alike."""
    order = kept_first(keep, counts)
    last = np.maximum(counts - 1, 0)
    slots = np.arange(capacity)[None, :]
    order = (order[:, :capacity] if order.shape[1] >= capacity
             else np.pad(order, ((0, 0), (0, capacity - order.shape[1])), mode="edge"))
    order = np.where(slots < counts[:, None], order, order[np.arange(len(order)), last][:, None])
    return (take_slots(polys, order), counts) + tuple(take_slots(x, order) for x in more)


def refine_outline(visibility, points, tri, polys, counts, minority_visible, odd_apex, query, face, key,
                   seed: int, eps: float, levels: int):
    """Refine the chords of minority polygons ``levels`` times.

    ``tri`` (U, 3, 3) each unit's triangle (orientation of its light face);
    ``polys`` (U, K, 3) / ``counts`` (U,) its minority polygon in the same
    orientation; ``minority_visible`` (U,) that polygon's visibility;
    ``odd_apex`` (U,) whether tri's v0 is an odd vertex (then a corner of the
    polygon with the minority's visibility, known without a test).
    Returns (polys (U, K', 3), counts (U,), tests (U,) int64).
    """
    u = len(points)
    tests = np.zeros(u, dtype=np.int64)
    minority_visible = np.asarray(minority_visible, dtype=bool)
    odd_apex = np.asarray(odd_apex, dtype=bool)
    tri_normal = cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal = tri_normal / np.maximum(norm(tri_normal), 1e-300)[:, None]
    # Which triangle edges each vertex lies on: kept along with the polygon
    # (a vertex never moves), so each level tests only the points it adds.
    edges = _triangle_edges(tri)
    on = _vertices_on_edges(polys, counts, edges)
    for level in range(levels):
        k = polys.shape[1]
        chords = _chords(on, counts)
        cu, ck = np.nonzero(chords)
        if not cu.size:
            break
        nxt = np.where(ck + 1 < counts[cu], ck + 1, 0)
        a, b = gather_slots(polys, cu, ck), gather_slots(polys, cu, nxt)
        c = 0.5 * (a + b)
        real = np.arange(k)[None, :] < counts[:, None]
        apex = odd_apex[cu]
        pts = gather(points, cu)
        chord_tests = np.ones(cu.size, dtype=np.int64)
        v_c = ~visibility.occluded(pts, c)
        out = v_c == minority_visible[cu]  # c lies in the minority region: bulge outwards
        # Where RSB looks (each computed for the chords that use it): outwards,
        # the triangle boundary along the chord's outward normal (polygons run
        # counter-clockwise about the normal); inwards, the odd vertex where
        # there is one (its visibility is known), else the polygon's centroid
        # (tested).
        target = np.empty_like(c)
        o = np.flatnonzero(out)
        if o.size:
            outward = cross(gather(b, o) - gather(a, o), gather(normal, cu[o]))
            target[o] = _exit_point(gather(c, o), outward, edges, cu[o], tri_normal)
        ia = np.flatnonzero(~out & apex)
        target[ia] = tri[cu[ia], 0]
        ok = out | apex  # the odd vertex needs no test
        inward = np.flatnonzero(~out & ~apex)
        if inward.size:
            ri = cu[inward]
            centroid = np.where(real[ri, :, None], polys[ri], 0.0).sum(axis=1) / np.maximum(counts[ri], 1)[:, None]
            target[inward] = centroid
            v_y = ~visibility.occluded(pts[inward], centroid)
            chord_tests[inward] += 1
            ok[inward] = v_y == minority_visible[ri]
        go = np.flatnonzero(ok)
        found = np.full((cu.size, 3), np.nan)
        if go.size:
            c_go, target_go = gather(c, go), gather(target, go)
            probe = SegmentProbe(visibility, gather(pts, go), c_go, target_go, query[cu[go]], face[cu[go]],
                                 key[cu[go]] * 64 + level * 16 + ck[go], seed)
            t = rsb(probe, np.arange(go.size), np.zeros(go.size), np.ones(go.size), v_c[go], eps)
            found[go] = along(c_go, t, target_go - c_go)
            chord_tests[go] += probe.tests
        tests += np.bincount(cu, weights=chord_tests, minlength=u).astype(np.int64)
        # Interleave: vertex j at 2j, the point refining chord j at 2j + 1.
        wide = np.repeat(polys, 2, axis=1)
        wide_on = np.repeat(on, 2, axis=1)
        keep = np.repeat(real, 2, axis=1)
        keep[:, 1::2] = False
        gu, gk = cu[go], 2 * ck[go] + 1
        wide[gu, gk] = found[go]
        wide_on[gu, gk] = _on_triangle_edges(found[go], edges, gu)
        keep[gu, gk] = True
        # A fixed capacity (never the batch's largest count), so padding and
        # hence Lambert's summation order do not depend on the chunk.
        polys, counts, on = _compact(wide, keep, counts + np.bincount(gu, minlength=u),
                                     MINORITY_CAPACITY + MAX_CHORDS * (2 ** (level + 1) - 1), wide_on)
    return polys, counts, tests
