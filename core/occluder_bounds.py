"""Conservative occluder bounds against light frusta (issue 7; the paper's C000 blind spot, Section 3.1).

The paper's algorithm sees an occluder only where it crosses a light vertex
or an edge segment: an occluder wholly inside the tetrahedron (frustum)
spanned by a shading point and a light triangle is invisible to it (the
"C000 blind spot"). This module answers, for a (point, light polygon) pair,
"may any occluder intersect the frustum = convex hull of the point and the
polygon?" -- conservatively: it may say *maybe* when nothing is there, never
*no* when something is.

Bounds: the occluder triangles are clustered by a fixed-depth median split
of their centroids along the longest axis (numpy only) into at most
``max_leaves`` leaves (default 256); each leaf keeps the AABB of its
triangles' vertices (slightly padded).

Test (separating-axis theorem, restricted to a subset of the axes, so it is
conservative): the box and the frustum are disjoint if they are separated
along (1) one of the box's axes x, y, z (the frustum's AABB misses the box),
(2) the polygon's plane normal, or (3) the outward normal of one of the
frustum's side planes (through the point and one polygon edge). Axes built
from edge-edge cross products are not tried: skipping an axis can only turn
a "no" into a "maybe".

Uses (``subdivision.shade_faces``): a (point, face) pair whose frustum meets
no box is fully lit -- its shadowed value is the unshadowed one, with zero
visibility tests -- and a C000-lit triangle whose frustum does meet a box is
subdivided (the blind-spot repair).
"""
from __future__ import annotations

import numpy as np

from .visibility import as_points

_CHUNK = 1 << 21  # (pair, box) candidates per batch


class OccluderBounds:
    """Leaf AABBs over occluder triangles; ``frustum_maybe`` tests frusta."""

    def __init__(self, vertices, triangles, max_leaves: int = 256, pad: float = 1e-7):
        verts = as_points("vertices", vertices)
        tris = np.asarray(triangles)
        if tris.size == 0:
            tris = np.zeros((0, 3), dtype=np.int64)
        if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer):
            raise ValueError(f"triangles must be an integer (T, 3) array, got {tris.dtype} {tris.shape}")
        if tris.size and (tris.min() < 0 or tris.max() >= len(verts)):
            raise ValueError("triangles refer to vertices that do not exist")
        if not (isinstance(max_leaves, (int, np.integer)) and max_leaves >= 1):
            raise ValueError(f"max_leaves must be a positive integer, got {max_leaves!r}")
        self.n_triangles = len(tris)
        if not len(tris):
            self.leaf_tris = np.zeros((0, 1, 3, 3))
            self.lo = np.zeros((0, 3))
            self.hi = np.zeros((0, 3))
            return
        corners = verts[tris]  # (T, 3, 3)
        tlo, thi = corners.min(axis=1), corners.max(axis=1)
        cent = corners.mean(axis=1)
        depth = int(np.clip(np.floor(np.log2(max_leaves)), 0, 16))
        depth = min(depth, int(np.ceil(np.log2(max(len(tris), 1)))))
        # Fixed-depth median split: a node is a contiguous run of ``order``.
        order = np.arange(len(tris))
        bounds = [(0, len(tris))]
        for _ in range(depth):
            nxt = []
            for a, b in bounds:
                if b - a < 2:
                    nxt.append((a, b))
                    continue
                idx = order[a:b]
                c = cent[idx]
                axis = int(np.argmax(np.ptp(c, axis=0)))
                idx = idx[np.argsort(c[:, axis], kind="stable")]
                order[a:b] = idx
                mid = (a + b) // 2
                nxt += [(a, mid), (mid, b)]
            bounds = nxt
        # Per leaf its triangles, padded to the largest leaf by repeating one.
        size = max(b - a for a, b in bounds)
        leaf_tri = np.array([np.resize(order[a:b], size) for a, b in bounds])
        self.leaf_tris = corners[leaf_tri]  # (B, L, 3, 3)
        lo = np.array([tlo[order[a:b]].min(axis=0) for a, b in bounds])
        hi = np.array([thi[order[a:b]].max(axis=0) for a, b in bounds])
        extent = float(np.max(hi.max(axis=0) - lo.min(axis=0))) if len(lo) else 1.0
        p = pad * max(extent, 1e-12)
        self.lo, self.hi = lo - p, hi + p
        self._build_levels()

    def _build_levels(self):
        """A box hierarchy over the leaves, bottom-up by pairing neighbours
        (neighbours in the median split's order are near in space).
        ``levels`` runs from the root down to the leaves; each entry is
        (lo, hi, child_start, child_count), children indexing the next level
        (None for the leaves)."""
        levels = [(self.lo, self.hi, None, None)]  # leaves first, root last
        while len(levels[-1][0]) > 1:
            lo, hi = levels[-1][0], levels[-1][1]
            start = np.arange(0, len(lo), 2)
            count = np.minimum(2, len(lo) - start)
            last = start + count - 1
            levels.append((np.minimum(lo[start], lo[last]), np.maximum(hi[start], hi[last]), start, count))
        self.levels = levels[::-1]

    @property
    def n_boxes(self) -> int:
        return len(self.lo)

    def frustum_maybe(self, points, polygons, triangles: bool = True) -> np.ndarray:
        """(N,) bool: may an occluder meet the convex hull of ``points[i]``
        and ``polygons[i]``? ``polygons`` (N, K, 3) planar convex polygons
        (or one (K, 3) polygon shared by all points). With ``triangles``
        (default) a box that may meet the frustum is refined by the same
        separating-axis test on each of its triangles (plus the triangle's
        own plane as an axis), else the boxes alone answer."""
        points = as_points("points", points)
        polys = np.asarray(polygons, dtype=np.float64)
        if polys.ndim == 2:
            polys = np.broadcast_to(polys, (len(points),) + polys.shape)
        if polys.ndim != 3 or polys.shape[0] != len(points) or polys.shape[2] != 3 or polys.shape[1] < 3:
            raise ValueError(f"polygons must be (N, K>=3, 3) or (K, 3), got shape {np.shape(polygons)}")
        n = len(points)
        out = np.zeros(n, dtype=bool)
        if n == 0 or self.n_boxes == 0:
            return out
        # Walk the box hierarchy from the root: a (point, box) pair survives a
        # level when the frustum's AABB meets the box and no frustum plane
        # separates them (1)-(3); survivors expand to the box's children.
        flo = np.minimum(points, polys.min(axis=1))
        fhi = np.maximum(points, polys.max(axis=1))
        pi = np.arange(n)
        bi = np.zeros(n, dtype=np.int64)
        for lo, hi, child_start, child_count in self.levels:
            pi, bi = self._survivors(points, polys, flo, fhi, pi, bi, lo, hi)
            if not pi.size:
                return out
            if child_start is not None:  # expand each surviving box into its children
                num = child_count[bi]
                offset = np.arange(num.sum()) - np.repeat(np.cumsum(num) - num, num)
                bi = np.repeat(child_start[bi], num) + offset
                pi = np.repeat(pi, num)
        if triangles and pi.size:
            # Leaf by leaf per point, in rounds: a point that meets a triangle
            # is settled and drops out (shadowed points meet one quickly), so
            # the triangle tests concentrate on the near misses.
            order = np.argsort(pi, kind="stable")
            pi, bi = pi[order], bi[order]
            run_start = np.r_[0, np.flatnonzero(np.diff(pi)) + 1]
            rank = np.arange(pi.size) - np.repeat(run_start, np.diff(np.r_[run_start, pi.size]))
            per_round = 4
            for r in range(0, int(rank.max()) + 1, per_round):
                sel = np.flatnonzero((rank >= r) & (rank < r + per_round))
                sel = sel[~out[pi[sel]]]
                sub = max(1, _CHUNK // (8 * self.leaf_tris.shape[1]))
                for t in range(0, sel.size, sub):
                    ps, bs = pi[sel[t:t + sub]], bi[sel[t:t + sub]]
                    hit = self._triangles_overlap(points[ps], polys[ps], self.leaf_tris[bs])
                    out[ps[hit]] = True
            return out
        else:
            out[pi] = True
        return out

    def _survivors(self, points, polys, flo, fhi, pi, bi, lo, hi):
        keep = np.all((flo[pi] <= hi[bi]) & (fhi[pi] >= lo[bi]), axis=1)
        pi, bi = pi[keep], bi[keep]
        if pi.size:
            alive = self._planes_overlap(points[pi], polys[pi], 0.5 * (lo[bi] + hi[bi]), 0.5 * (hi[bi] - lo[bi]))
            pi, bi = pi[alive], bi[alive]
        return pi, bi

    @staticmethod
    def _triangles_overlap(p, poly, tri):
        """(M,) bool: may any triangle of tri (M, L, 3, 3) meet the frustum
        (p, poly)? Axes: polygon plane, side planes, each triangle's plane."""
        k = poly.shape[1]
        nrm = np.cross(poly, np.roll(poly, -1, axis=1)).sum(axis=1)  # (M, 3)
        pc = np.einsum("ij,ij->i", p, nrm)
        vc = np.einsum("ikj,ij->ik", poly, nrm)
        f_lo = np.minimum(pc, vc.min(axis=1))[:, None]
        f_hi = np.maximum(pc, vc.max(axis=1))[:, None]
        tc = np.einsum("iltj,ij->ilt", tri, nrm)  # (M, L, 3)
        keep = (tc.max(axis=2) >= f_lo) & (tc.min(axis=2) <= f_hi)
        cen = poly.mean(axis=1)
        for i in range(k):
            n_i = np.cross(poly[:, i] - p, poly[:, (i + 1) % k] - p)
            inward = np.einsum("ij,ij->i", cen - p, n_i)
            n_i = np.where((inward > 0)[:, None], -n_i, n_i)
            top = np.einsum("ij,ij->i", p, n_i)[:, None]
            keep &= ~(np.einsum("iltj,ij->ilt", tri, n_i).min(axis=2) > top)
        # The triangle's plane: all frustum vertices strictly on one side.
        tn = np.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])  # (M, L, 3)
        t0 = np.einsum("ilj,ilj->il", tn, tri[:, :, 0])
        fv = np.concatenate([p[:, None], poly], axis=1)  # (M, K+1, 3)
        d = np.einsum("ilj,ikj->ilk", tn, fv) - t0[:, :, None]
        scale = 1e-9 * np.linalg.norm(tn, axis=2) * (np.abs(fv).max(axis=(1, 2))[:, None] + 1.0)
        keep &= ~((d.min(axis=2) > scale) | (d.max(axis=2) < -scale))
        return keep.any(axis=1)

    @staticmethod
    def _planes_overlap(p, poly, c, h):
        """(M,) bool: not separated by the polygon plane or a side plane."""
        k = poly.shape[1]
        # (2) the polygon's plane (Newell normal).
        nrm = np.cross(poly, np.roll(poly, -1, axis=1)).sum(axis=1)
        pc = np.einsum("ij,ij->i", p, nrm)
        vc = np.einsum("ikj,ij->ik", poly, nrm)
        f_lo = np.minimum(pc, vc.min(axis=1))
        f_hi = np.maximum(pc, vc.max(axis=1))
        bc = np.einsum("ij,ij->i", c, nrm)
        br = np.einsum("ij,ij->i", h, np.abs(nrm))
        keep = (bc + br >= f_lo) & (bc - br <= f_hi)
        # (3) side planes through p and each polygon edge, oriented outward.
        cen = poly.mean(axis=1)
        for i in range(k):
            a = poly[:, i] - p
            b = poly[:, (i + 1) % k] - p
            n_i = np.cross(a, b)
            inward = np.einsum("ij,ij->i", cen - p, n_i)
            n_i = np.where((inward > 0)[:, None], -n_i, n_i)  # outward: frustum is on n_i . x <= n_i . p
            top = np.einsum("ij,ij->i", p, n_i)
            box_min = np.einsum("ij,ij->i", c, n_i) - np.einsum("ij,ij->i", h, np.abs(n_i))
            keep &= ~(box_min > top)
        return keep
