"""Conservative occluder bounds against light frusta (the paper's C000 blind spot, Section 3.1).

The paper's algorithm sees an occluder only where it crosses a light vertex
or an edge segment: an occluder wholly inside the frustum spanned by a
shading point and a light triangle is invisible to it (the "C000 blind
spot"). This module answers, for a (point, light polygon) pair, "may any
occluder meet the frustum?" -- conservatively: it may say *maybe* when
nothing is there, never *no* when something is. The frustum is exactly the
set of segments the ray tracer is asked about: the hull of the point and the
polygon with both ends trimmed by ``segment_epsilon`` as
``Visibility.occluded`` trims them, so a glowing mesh's own faces (which
Blender leaves casting shadows) never make its frustum "maybe".

Bounds: the occluder triangles are clustered by a fixed-depth median split
of their centroids along the longest axis (numpy only) into at most
``max_leaves`` leaves (default: about ``_TRIANGLES_PER_LEAF`` triangles a
leaf, 256 to 4096 leaves); each leaf keeps the AABB of its triangles'
vertices (slightly padded), and the leaves are grouped ``_FAN`` at a time
into a box hierarchy.

Test (separating-axis theorem): boxes are culled with a subset of the axes
(conservative: skipping an axis can only turn a "no" into a "maybe"): (1)
the box's axes x, y, z (the frustum's AABB misses the box), (2) the
outward normals of the frustum's side planes (through the point and one
polygon edge), and (3) the polygon's plane normal only where the boxes
answer alone. The triangles of the surviving leaves then get the complete
test for two convex polytopes: the frustum's face normals (2, 3), then (4)
the triangle's own plane and (5) the cross product of every frustum edge
(point to vertex, polygon edge) with every triangle edge. With all axes
the test is exact (up to a round-off margin that errs towards "maybe"):
"maybe" then means an occluder triangle really meets the frustum, i.e.
blocks some segment from the point to the polygon, so points next to a
shadow are not sent to the ray tracer (or subdivided) for nothing. Since
the boxes hold their triangles with a margin far above round-off, which
boxes are culled never changes an answer, only its cost. The per-point
axes are computed once per call (``_Frusta``); the walk tests all children
of a box at once; the face normals are evaluated once per distinct vertex
of a leaf, as bit masks that a triangle's three corners combine; the
remaining axes run only on the undecided triangles, and a frustum drops
out at the first triangle it meets. ``tiles_maybe`` runs the same test
once for a tile of neighbouring points (the hull of the tile's points as
the apex, bounded by their oriented box): a clear tile settles them all.

Uses (``subdivision.shade_faces``): a (point, face) pair whose frustum meets
no occluder is fully lit -- its shadowed value is the unshadowed one, after
the light-vertex rays only -- and a C000-lit triangle whose frustum does
meet one is subdivided (the blind-spot repair).
"""
from __future__ import annotations

import math

import numpy as np

from ..vec3 import any_last, cross, dot, gather, max_last, min_last, norm
from .interface import SEGMENT_EPSILON, as_points

_CHUNK = 1 << 19  # (pair, box) candidates per batch
_POINT_BLOCK = 4096  # points per walk of the box hierarchy
_TILES_PER_EXTENT = 32  # default tile size: the occluders' largest extent / this
_TILE_LEVELS = 3  # tile sides tested: tile_size, its half and its quarter (``tiles_maybe``)
# A finer tile is tested when it holds this many points: its test costs about
# two points' exact tests, so it pays when it clears one time in four.
_TILE_MIN_POINTS = 8
# Default leaf size: smaller leaves cost more box tests on the walk, larger
# ones more vertex tests per leaf (on the room's 18 k and the Fig. 7 floor's
# 2.3 k triangles 8 and 16 a leaf cost the same; 1 024 and 256 leaves).
_TRIANGLES_PER_LEAF = 16
_LEAVES = (256, 4096)
_FAN = 4  # children per box of the hierarchy


def _row_keys(key):
    """(N,) int64 in the lexicographic order of the integer rows ``key``
    (N, D), equal where the rows are: one sort of numbers groups them,
    where ``np.unique(key, axis=0)`` sorts rows (several times slower)."""
    k = key - key.min(axis=0)
    dims = k.max(axis=0) + 1
    if math.prod(int(d) for d in dims) >= 1 << 62:  # a span too wide for one number
        return np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)
    return np.ravel_multi_index(tuple(k.T), tuple(int(d) for d in dims))


def _groups(key):
    """(group (N,), count (G,)): which group of equal ``key`` rows each row
    is in, and each group's size."""
    inv = np.unique(_row_keys(key), return_inverse=True)[1].reshape(-1)
    return inv, np.bincount(inv)


def _median_split(cent, depth):
    """(order, start, count): the fixed-depth median split of the centroids
    ``cent`` (T, 3), each node's run of ``order`` cut at its middle after a
    stable sort along the axis its centroids spread most over (a node of
    one triangle stays whole); the leaves are the runs
    ``order[start[i]:start[i] + count[i]]``. All nodes of a level at once."""
    order = np.arange(len(cent))
    start, count = np.zeros(1, np.int64), np.array([len(cent)])
    for _ in range(depth):
        node = np.repeat(np.arange(len(start)), count)
        c = cent[order]
        spread = np.maximum.reduceat(c, start, axis=0) - np.minimum.reduceat(c, start, axis=0)
        axis = np.argmax(spread, axis=1)
        order = order[np.lexsort((c[np.arange(len(c)), axis[node]], node))]  # stable within a node
        half = count // 2  # the first child's size: (a + b) // 2 - a
        split = count >= 2
        start = np.stack([start, start + half], axis=1)[np.c_[np.ones_like(split), split]]
        count = np.stack([np.where(split, half, count), count - half], axis=1)[np.c_[np.ones_like(split), split]]
    return order, start, count


class OccluderBounds:
    """Leaf AABBs over occluder triangles; ``frustum_maybe`` tests frusta."""

    def __init__(self, vertices, triangles, max_leaves: int | None = None, pad: float = 1e-7,
                 segment_epsilon: float = SEGMENT_EPSILON, tile_size: float | None = None):
        """``segment_epsilon``: the relative trim of both ends of every
        visibility segment (``Visibility.occluded``); the frusta are trimmed
        the same way, so they hold exactly the segments the ray tracer is
        asked about. ``tile_size``: the side of the world-space tiles of
        ``tiles_maybe`` (default: the occluders' largest extent / 32).
        ``max_leaves``: default by the triangle count (module docstring);
        the leaves never change an answer, only its cost."""
        verts = as_points("vertices", vertices)
        if not (0.0 <= segment_epsilon < 0.5):
            raise ValueError(f"segment_epsilon must be in [0, 0.5), got {segment_epsilon!r}")
        self.segment_epsilon = float(segment_epsilon)
        tris = np.asarray(triangles)
        if tris.size == 0:
            tris = np.zeros((0, 3), dtype=np.int64)
        if max_leaves is None:
            want = max(1, len(tris) // _TRIANGLES_PER_LEAF)
            max_leaves = int(np.clip(1 << (want.bit_length() - 1), *_LEAVES))
        if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer):
            raise ValueError(f"triangles must be an integer (T, 3) array, got {tris.dtype} {tris.shape}")
        if tris.size and (tris.min() < 0 or tris.max() >= len(verts)):
            raise ValueError("triangles refer to vertices that do not exist")
        if not (isinstance(max_leaves, (int, np.integer)) and max_leaves >= 1):
            raise ValueError(f"max_leaves must be a positive integer, got {max_leaves!r}")
        self.max_leaves, self.pad = int(max_leaves), float(pad)
        self.n_triangles = len(tris)
        if tile_size is None:
            extent = float(np.ptp(verts[np.unique(tris)], axis=0).max()) if tris.size else 1.0
            tile_size = extent / _TILES_PER_EXTENT if extent > 0 else 1.0
        if not (math.isfinite(tile_size) and tile_size > 0):
            raise ValueError(f"tile_size must be a positive number, got {tile_size!r}")
        self.tile_size = float(tile_size)
        if not len(tris):
            self.corners = np.zeros((0, 3, 3))
            self.centre, self.radius = np.zeros((0, 3)), np.zeros(0)
            self.leaf_tri = np.zeros((0, 1), dtype=np.int64)
            self.leaf_real = np.zeros((0, 1), dtype=bool)
            self.leaf_corners = np.zeros((0, 1, 3, 3))
            self.leaf_centre, self.leaf_radius = np.zeros((0, 1, 3)), np.zeros((0, 1))
            self.leaf_vert, self.leaf_vid = np.zeros((0, 1, 3)), np.zeros((0, 1, 3), dtype=np.int64)
            self.leaf_vert_t = np.zeros((0, 3, 1))
            self.lo = np.zeros((0, 3))
            self.hi = np.zeros((0, 3))
            return
        corners = verts[tris]  # (T, 3, 3)
        tlo, thi = corners.min(axis=1), corners.max(axis=1)
        cent = corners.mean(axis=1)
        depth = int(np.clip(np.floor(np.log2(max_leaves)), 0, 16))
        depth = min(depth, int(np.ceil(np.log2(max(len(tris), 1)))))
        order, start, count = _median_split(cent, depth)
        # Per leaf its triangles, padded to the largest leaf by repeating them.
        size = int(count.max())
        slot = np.arange(size)
        self.corners = corners  # (T, 3, 3)
        self.centre = corners.mean(axis=1)
        self.radius = np.linalg.norm(corners - self.centre[:, None], axis=2).max(axis=1) * (1 + 1e-9)
        self.leaf_tri = order[start[:, None] + slot % count[:, None]]  # (B, L) triangle ids
        # The same per leaf slot (the tests gather a leaf's triangles at once); padding slots are not real.
        self.leaf_real = slot < count[:, None]  # (B, L)
        # A leaf's triangles' corners and bounding spheres: what the
        # measurement kernel of bench/numba_bounds.py reads.
        self.leaf_corners = self.corners[self.leaf_tri]  # (B, L, 3, 3)
        self.leaf_centre = self.centre[self.leaf_tri]  # (B, L, 3)
        self.leaf_radius = self.radius[self.leaf_tri]  # (B, L)
        self._leaf_vertex_tables(tris[self.leaf_tri], verts)
        lo = np.minimum.reduceat(tlo[order], start, axis=0)
        hi = np.maximum.reduceat(thi[order], start, axis=0)
        extent = float(np.max(hi.max(axis=0) - lo.min(axis=0))) if len(lo) else 1.0
        p = pad * max(extent, 1e-12)
        self.lo, self.hi = lo - p, hi + p
        self._build_levels()

    def _leaf_vertex_tables(self, ids, verts):
        """``leaf_vert`` (B, U, 3): each leaf's distinct vertices (padded by
        repeating its last), ``leaf_vid`` (B, L, 3): its triangles' corners
        as indices into them. Neighbouring triangles share vertices (a
        leaf's 3 L corners are about 2.5x its distinct vertices), so the
        frustum's planes are evaluated once per vertex (``vertices_meet``)."""
        n_leaves = len(ids)
        key = np.arange(n_leaves)[:, None] * len(verts) + ids.reshape(n_leaves, -1)
        uniq, inv = np.unique(key, return_inverse=True)
        first = np.searchsorted(uniq // len(verts), np.arange(n_leaves))
        count = np.diff(np.r_[first, len(uniq)])
        slot = first[:, None] + np.minimum(np.arange(count.max()), count[:, None] - 1)
        self.leaf_vert = verts[uniq[slot] % len(verts)]  # (B, U, 3)
        self.leaf_vert_t = np.ascontiguousarray(self.leaf_vert.transpose(0, 2, 1))  # (B, 3, U)
        self.leaf_vid = (inv.reshape(n_leaves, -1) - first[:, None]).reshape(ids.shape)  # (B, L, 3)

    def _build_levels(self):
        """A box hierarchy over the leaves, bottom-up by grouping ``_FAN``
        neighbours (neighbours in the median split's order are near in
        space). ``levels`` runs from the root down to the leaves; each entry
        is (lo, hi, child_start, child_count), children indexing the next
        level (None for the leaves). ``_fans``, for the walk, holds per
        level each node's children at once, (child, valid, box): (n, fan)
        ids (padded by repeating the last child, ``valid`` False there) and
        their boxes as centre and half extent (n, fan, 6); it starts from a
        node above the root whose one child is the root."""
        levels = [(self.lo, self.hi, None, None)]  # leaves first, root last
        fans = []
        while True:
            lo, hi = levels[-1][0], levels[-1][1]
            n = len(lo)
            width = _FAN if n > 1 else 1
            start = np.arange(0, n, width)
            slot = start[:, None] + np.arange(width)
            child = np.minimum(slot, n - 1)
            c_lo, c_hi = lo[child], hi[child]
            fans.append((child, slot < n, np.concatenate([0.5 * (c_lo + c_hi), 0.5 * (c_hi - c_lo)], axis=2)))
            if n == 1:
                break
            levels.append((c_lo.min(axis=1), c_hi.max(axis=1), start, np.minimum(width, n - start)))
        self.levels = levels[::-1]
        self._fans = fans[::-1]

    @property
    def params(self) -> dict:
        """The constructor's keyword arguments that rebuild these bounds
        from the same triangles (in a worker process)."""
        return {"max_leaves": self.max_leaves, "pad": self.pad, "segment_epsilon": self.segment_epsilon,
                "tile_size": self.tile_size}

    @property
    def n_boxes(self) -> int:
        return len(self.lo)

    def tiles_maybe(self, points, polygon, polygon_id=None) -> np.ndarray:
        """(N,) bool, conservative: may an occluder meet the frustum from
        the tile ``points[i]`` lies in towards the planar convex
        ``polygon`` (K, 3), or ``polygon[i]`` (N, K, 3) with ``polygon_id``
        (N,) ints telling which points share one (the polygons of one id
        are the same)? A tile is the points given that share a polygon and
        a cube of a fixed world grid (side ``tile_size``); its frustum is
        the hull of those points and the polygon, so it holds every point's
        frustum and False settles them all at once (no occluder meets their
        frusta); True says nothing. A tile that may meet one is split into
        the cubes of half its side, down to ``_TILE_LEVELS`` levels, and
        those holding at least ``_TILE_MIN_POINTS`` of its points are
        tested again: next to a shadow most points are lit, and a smaller
        tile's frustum misses the occluder a big one grazes. A tile hugs
        its points (a patch of a receiver never meets the receiver's own
        surface), so it depends on which points are asked together: use it
        only to skip work whose answer is the same either way
        (``subdivision.shade_faces``). Several polygons in one call cost
        what one does: the work is per tile, the numpy calls per call."""
        points = as_points("points", points)
        poly = np.asarray(polygon, dtype=np.float64)
        n = len(points)
        if poly.ndim == 3 and (poly.shape[0] != n or polygon_id is None or np.shape(polygon_id) != (n,)):
            raise ValueError(f"per-point polygons (N, K, 3) need polygon_id (N,), got {poly.shape}, "
                             f"{np.shape(polygon_id)} for {n} points")
        if not n or self.n_boxes == 0:
            return np.zeros(n, dtype=bool)
        pid = None if poly.ndim == 2 else np.asarray(polygon_id, dtype=np.int64)
        # Grid coordinates in tile units; a level's cubes are floor(2^level x),
        # so each nests in the one above it (doubling is exact).
        grid = points / self.tile_size
        maybe = np.ones(n, dtype=bool)
        sel = np.arange(n)
        for level in range(_TILE_LEVELS):
            if not sel.size:
                break
            key = np.floor(grid[sel] * float(1 << level)).astype(np.int64)
            if pid is not None:
                key = np.c_[pid[sel], key]
            if level:
                tile, count = _groups(key)
                tested = count[tile] >= _TILE_MIN_POINTS
                sub, key = sel[tested], key[tested]
            else:
                sub = sel
            if not sub.size:
                break
            maybe[sub] = self._tiles_maybe(points[sub], poly if pid is None else poly[sub], key)
            sel = sub[maybe[sub]]
        return maybe

    def _tiles_maybe(self, points, poly, key) -> np.ndarray:
        """``tiles_maybe`` for one level: the tiles are the points of equal
        ``key`` rows (which share a polygon)."""
        n = len(points)
        cell = _row_keys(key)
        order = np.argsort(cell, kind="stable")
        group = cell[order]
        pts = gather(points, order)
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        count = np.diff(np.r_[starts, n])
        maybe = np.zeros(len(starts), dtype=bool)
        for i in range(0, len(starts), _POINT_BLOCK):
            c = np.arange(i, min(len(starts), i + _POINT_BLOCK))
            a, b = starts[c[0]], (starts[c[-1]] + count[c[-1]])
            local = np.repeat(np.arange(c.size), count[c])
            p, st = pts[a:b], starts[c] - a
            centre = np.add.reduceat(p, st, axis=0) / count[c][:, None]
            radius = np.maximum.reduceat(norm(p - gather(centre, local)), st)
            tile_poly = (gather(poly, order[starts[c]]) if poly.ndim == 3
                         else np.broadcast_to(poly, (c.size,) + poly.shape))
            tf = _Frusta(centre, tile_poly, self.segment_epsilon,
                         radius * (1 + 1e-9) + 1e-12 * (1.0 + np.abs(centre).max(axis=1)))
            tf.hug(p, st, local)
            maybe[c] = self._meets(tf, *self._walk(tf, np.arange(c.size)))
        out = np.empty(n, dtype=bool)
        out[order] = np.repeat(maybe, count)
        return out

    def frustum_maybe(self, points, polygons, triangles: bool = True) -> np.ndarray:
        """(N,) bool: may an occluder meet the convex hull of ``points[i]``
        and ``polygons[i]``? ``polygons`` (N, K, 3) planar convex polygons
        (or one (K, 3) polygon shared by all points). With ``triangles``
        (default) a box that may meet the frustum is settled triangle by
        triangle with the complete separating-axis test (exact: "maybe"
        means an occluder triangle does meet the frustum), else the boxes
        alone answer (conservative)."""
        points = as_points("points", points)
        polygons = np.asarray(polygons, dtype=np.float64)
        polys = polygons
        if polys.ndim == 2:
            polys = np.broadcast_to(polys, (len(points),) + polys.shape)
        if polys.ndim != 3 or polys.shape[0] != len(points) or polys.shape[2] != 3 or polys.shape[1] < 3:
            raise ValueError(f"polygons must be (N, K>=3, 3) or (K, 3), got shape {np.shape(polygons)}")
        n = len(points)
        out = np.zeros(n, dtype=bool)
        if n == 0 or self.n_boxes == 0:
            return out
        if n > _POINT_BLOCK:  # blocks of points bound the (point, box) pair arrays
            for i in range(0, n, _POINT_BLOCK):
                poly = polygons if polygons.ndim == 2 else polys[i:i + _POINT_BLOCK]
                out[i:i + _POINT_BLOCK] = self.frustum_maybe(points[i:i + _POINT_BLOCK], poly, triangles)
            return out
        fr = _Frusta(points, polys, self.segment_epsilon)
        fr.boxes_alone = not triangles
        pi, bi = self._walk(fr, np.arange(n))
        if not pi.size:
            return out
        if not triangles:
            out[pi] = True
            return out
        return self._meets(fr, pi, bi)

    def _meets(self, fr, pi, bi) -> np.ndarray:
        """(N,) bool from (frustum, leaf) pairs: does a triangle of the leaf
        meet the frustum? Leaf by leaf per frustum, in rounds: a frustum
        that meets a triangle is settled and drops out (shadowed points meet
        one quickly), so the triangle tests concentrate on the near misses."""
        out = np.zeros(len(fr.r), dtype=bool)
        if not pi.size:
            return out
        order = np.argsort(pi, kind="stable")
        pi, bi = pi[order], bi[order]
        run_start = np.r_[0, np.flatnonzero(np.diff(pi)) + 1]
        rank = np.arange(pi.size) - np.repeat(run_start, np.diff(np.r_[run_start, pi.size]))
        per_leaf = self.leaf_tri.shape[1]
        sub = max(1, _CHUNK // (8 * per_leaf))
        # Rounds of leaves per frustum, ranks [0, 2), [2, 8), [8, 32), ...: a
        # frustum that meets a triangle is settled and drops out (shadowed
        # points meet one in their first leaves), while the near misses,
        # which must see every leaf, take few rounds (few numpy calls).
        top = int(rank.max()) + 1
        edges = [0, 2]
        while edges[-1] < top:
            edges.append(4 * edges[-1])
        for r0, r1 in zip(edges[:-1], edges[1:]):
            sel = np.flatnonzero((rank >= r0) & (rank < r1))
            sel = sel[~out[pi[sel]]]
            for t in range(0, sel.size, sub):
                ps, bs = pi[sel[t:t + sub]], bi[sel[t:t + sub]]
                # The frustum's planes against every vertex of the leaf at
                # once (a vertex inside settles the frustum); the remaining
                # axes only for the triangles no plane separated, of the
                # frusta still unsettled.
                vert, vid = gather(self.leaf_vert, bs), gather(self.leaf_vid, bs)
                inside, undecided = fr.vertices_meet(ps, vert, gather(self.leaf_vert_t, bs), vid)
                out[ps[any_last(inside)]] = True
                m, slot = np.nonzero(undecided & gather(self.leaf_real, bs))
                live = ~out[ps[m]]
                m, slot = m[live], slot[live]
                q = ps[m]
                out[q[fr.axes_meet(q, vert[m[:, None], vid[m, slot]])]] = True
        return out

    def _walk(self, fr, pi):
        """(point, leaf) pairs no box of the hierarchy separates: the walk
        from the root, a pair expanding into the box's children while no
        frustum axis separates them, all children of a box tested at once."""
        bi = np.zeros(len(pi), dtype=np.int64)
        for child, valid, box in self._fans:
            keep = fr.boxes_maybe(pi, gather(box, bi)) & valid[bi]
            m, g = np.nonzero(keep)
            pi, bi = pi[m], child[bi[m], g]
            if not pi.size:
                break
        return pi, bi


class _Frusta:
    """The frusta of N (point, polygon) pairs, with every separating axis
    precomputed once: the polygon's plane (a slab), the K side planes
    through p and an edge, and the 2K frustum edges (p -> vertex, polygon
    edges) for the edge-edge axes of the complete test.

    A frustum is the union of the segments the ray tracer is asked about:
    p + t (x - p) for x on the polygon and t in [trim, 1 - trim], the
    convex hull of p and the polygon cut by two planes parallel to the
    polygon. The cut at the base keeps the light's own faces (and any face
    that touches the frustum only in the polygon's plane) out of it: a
    glowing mesh never blocks its own frustum, exactly as its own surface
    never blocks the trimmed rays (``Visibility.occluded``).

    With ``radius`` r > 0 the apex is the ball of radius r about p (a tile
    of points, ``tiles_maybe``): every plane is pushed out by r, so the frustum
    holds the segments from any point of the ball; ``hug`` then fits the
    planes to the tile's own points. Exact for r = 0, conservative (a
    superset) for r > 0."""

    def __init__(self, p, poly, trim: float = 0.0, radius=None):
        r = np.zeros(len(p)) if radius is None else radius
        self.r = r
        self.lo = np.minimum(p - r[:, None], poly.min(axis=1))
        self.hi = np.maximum(p + r[:, None], poly.max(axis=1))
        nrm = cross(poly, np.roll(poly, -1, axis=1)).sum(axis=1)  # Newell normal
        self.nrm_len = norm(nrm)
        pc = dot(p, nrm)
        vc = dot(poly, nrm[:, None, :]).mean(axis=1)  # the polygon's plane (planar)
        # A segment point's height over the polygon's plane is (1 - t) d, with
        # t in [trim, 1 - trim] and d the apex's height: the extremes lie at
        # the corners of that box.
        d = np.stack([pc - vc - r * self.nrm_len, pc - vc + r * self.nrm_len])
        ends = np.concatenate([trim * d, (1.0 - trim) * d])
        margin = 1e-12 * (np.abs(pc) + np.abs(vc))  # round-off errs towards "maybe"
        self._poly_lo, self._poly_hi = poly.min(axis=1), poly.max(axis=1)
        self._vc, self._trim, self._margin = vc, trim, margin
        self.nrm = nrm
        self.slab_lo = vc + ends.min(axis=0) - margin
        self.slab_hi = vc + ends.max(axis=0) + margin
        a = poly - p[:, None]
        side = cross(a, np.roll(a, -1, axis=1))  # (N, K, 3) through p and edge i -> i+1
        inward = dot(side, (poly.mean(axis=1) - p)[:, None, :])
        self.side = np.where((inward > 0)[..., None], -side, side)  # outward: frustum on side . x <= top
        self.side_len = norm(self.side)
        self._box = None  # the box test's planes (``_box_axes``)
        self.boxes_alone = False  # no triangle test follows the boxes' (``boxes_maybe``)
        self.top = dot(self.side, p[:, None, :]) + r[:, None] * self.side_len
        self.verts = np.concatenate([p[:, None], poly], axis=1)  # (N, K+1, 3); vertex 0 is the apex
        self.verts_t = np.ascontiguousarray(self.verts.transpose(0, 2, 1))  # (N, 3, K+1)
        self.edges = np.concatenate([a, np.roll(poly, -1, axis=1) - poly], axis=1)  # (N, 2K, 3)
        self.scale = np.abs(self.verts).max(axis=(1, 2)) + r + 1.0  # for round-off margins
        self.apex_c = self.apex_h = self.apex_frame = None  # the apex points' oriented box (``hug``)

    def hug(self, pts, starts, group):
        """Fit the box, slab and side planes to each apex's own points
        (``pts[starts[i]:starts[i + 1]]``, ``group`` their apex) instead of
        its ball: their hull with the polygon is what the segments fill. On
        the axes that depend on the occluder triangle the apex's reach is
        the tighter of its ball's and its points' box's, the box in the
        points' principal frame: a tile of a flat receiver, at any slope, is
        a flat box, which its own surface's plane separates from the
        frustum as it separates each point's, where the ball straddles
        that plane."""
        box_lo, box_hi = np.minimum.reduceat(pts, starts, axis=0), np.maximum.reduceat(pts, starts, axis=0)
        dev = pts - gather(self.verts[:, 0], group)
        prod = np.empty(dev.shape + (3,))
        for i in range(3):  # per entry: the broadcast outer product runs inner loops of 3
            for j in range(3):
                np.multiply(dev[:, i], dev[:, j], out=prod[:, i, j])
        cov = np.add.reduceat(prod, starts, axis=0)
        frame = np.linalg.eigh(cov)[1].transpose(0, 2, 1)  # (T, 3, 3), rows: the principal axes
        u = dot(gather(frame, group), dev[:, None, :])
        u_lo, u_hi = np.minimum.reduceat(u, starts, axis=0), np.maximum.reduceat(u, starts, axis=0)
        self.apex_c = self.verts[:, 0] + np.einsum("tkj,tk->tj", frame, 0.5 * (u_lo + u_hi))
        self.apex_h, self.apex_frame = 0.5 * (u_hi - u_lo), frame
        self.lo = np.minimum(box_lo, self._poly_lo)
        self.hi = np.maximum(box_hi, self._poly_hi)
        self._box = None
        pc = dot(pts, gather(self.nrm, group))
        d = np.stack([np.minimum.reduceat(pc, starts) - self._vc, np.maximum.reduceat(pc, starts) - self._vc])
        ends = np.concatenate([self._trim * d, (1.0 - self._trim) * d])
        self.slab_lo = self._vc + ends.min(axis=0) - self._margin
        self.slab_hi = self._vc + ends.max(axis=0) + self._margin
        self.top = np.maximum.reduceat(dot(gather(self.side, group), pts[:, None, :]), starts, axis=0)

    def _box_axes(self):
        """(planes (N, 6, K + 6), top (N, K + 6)) for ``boxes_maybe``: the
        side planes and the AABB's six faces, each normal n as (n, -|n|),
        so a box's centre and half extent (c, h) times it is the box's
        lowest point along n, c . n - h . |n|; the box lies outside where
        that exceeds the plane's top."""
        if self._box is None:
            n = len(self.r)
            axes = np.broadcast_to(np.r_[np.eye(3), -np.eye(3)], (n, 6, 3))
            normals = np.concatenate([self.side, axes], axis=1)  # (N, K + 6, 3)
            planes = np.concatenate([normals, -np.abs(normals)], axis=2).transpose(0, 2, 1)
            self._box = np.ascontiguousarray(planes), np.concatenate([self.top, self.hi, -self.lo], axis=1)
        return self._box

    def boxes_maybe(self, pi, box) -> np.ndarray:
        """(M, G) bool: may box[m, g] (centre, half extent: (M, G, 6))
        meet frustum pi[m]? Axes x, y, z and the side planes (a subset:
        conservative), all in one product per frustum and its G boxes.
        The polygon's plane rarely separates a box the others do not, and
        a triangle the boxes pass still gets it (``vertices_meet``): it is
        tested only where the boxes answer alone (``boxes_alone``,
        ``frustum_maybe(..., triangles=False)``)."""
        planes, top = self._box_axes()
        keep = ~any_last(np.matmul(box, gather(planes, pi)) > gather(top, pi)[:, None])
        if self.boxes_alone:
            c, h, nrm = box[..., :3], box[..., 3:], gather(self.nrm, pi)
            bc = np.einsum("mgj,mj->mg", c, nrm)
            br = np.einsum("mgj,mj->mg", h, np.abs(nrm))
            keep &= (bc + br >= gather(self.slab_lo, pi)[:, None]) & (bc - br <= gather(self.slab_hi, pi)[:, None])
        return keep

    def _apex_reach(self, q, f0, axis, axis_len, off=0.0):
        """(lo, hi): the apex's projection onto ``axis`` (..., 3) of frusta
        q, less ``off``: f0 (its centre's) widened by the ball, clipped to
        its points' oriented box where ``hug`` gave one (both hold every
        point; round-off in the box's frame is far inside the callers'
        margins)."""
        r = gather(self.r, q)
        ball = (r if f0.ndim == 1 else r[:, None]) * axis_len
        lo, hi = f0 - ball, f0 + ball
        if self.apex_h is not None:
            centre, frame, half = gather(self.apex_c, q), gather(self.apex_frame, q), gather(self.apex_h, q)
            if f0.ndim == 1:
                c = dot(axis, centre) - off
                reach = dot(np.abs(dot(frame, axis[:, None, :])), half)
            else:
                c = dot(axis, centre[:, None, :])
                reach = dot(np.abs(dot(frame[:, None], axis[:, :, None, :])), half[:, None, :])
            lo, hi = np.maximum(lo, c - reach), np.minimum(hi, c + reach)
        return lo, hi

    def vertices_meet(self, pi, vert, vert_t, vid):
        """(inside, undecided), (M, L) bool each, for the L triangles with
        corners vert[m, vid[m, l]] ((M, U, 3) vertices, ``vert_t`` the same
        as (M, 3, U), (M, L, 3) indices) against frustum pi[m]: the
        frustum's face normals (the K side planes, the polygon's plane on
        both sides) tested once per vertex. ``inside``: a corner lies in
        the frustum (the pair meets); ``undecided``: no face normal
        separates the triangle and no corner is inside (``axes_meet``
        decides). Each vertex's outside half-spaces are bits of an integer,
        so a triangle's three corners combine by bitwise and: a face normal
        separates it where all three are outside one."""
        m, u = vert.shape[:2]
        k = self.side.shape[1]
        val = np.matmul(gather(self.side, pi), vert_t)  # (M, K, U)
        tc = dot(vert, gather(self.nrm, pi)[:, None, :])
        top, s_lo, s_hi = gather(self.top, pi), gather(self.slab_lo, pi)[:, None], gather(self.slab_hi, pi)[:, None]
        within = np.empty((m, u), bool)
        flat = vid + (u * np.arange(m))[:, None, None]  # (M, L, 3) into the (M * U) vertices
        inside_v = separated = None
        for w0 in range(0, k + 2, 64):  # 64 half-spaces a word
            n_bits = min(64, k + 2 - w0)
            word = np.dtype(f"uint{max(8, 1 << (n_bits - 1).bit_length())}")
            mask = np.zeros((m, u), word)
            for i in range(w0, w0 + n_bits):
                if i < k:
                    np.less_equal(val[:, i], top[:, i, None], out=within)
                elif i == k:
                    np.less_equal(tc, s_hi, out=within)
                else:
                    np.greater_equal(tc, s_lo, out=within)
                mask |= within.view(np.uint8).astype(word, copy=False) << word.type(i - w0)
            mask ^= word.type((1 << n_bits) - 1)  # set bits: outside that half-space
            c = mask.reshape(-1)[flat]
            zero = c == 0
            common = (c[..., 0] & c[..., 1] & c[..., 2]) != 0
            inside_v = zero if inside_v is None else inside_v & zero
            separated = common if separated is None else separated | common
        inside = inside_v[..., 0] | inside_v[..., 1] | inside_v[..., 2]
        return inside, ~inside & ~separated

    def axes_meet(self, q, t) -> np.ndarray:
        """(M,) bool: does triangle t[m] meet frustum q[m], given that no
        face normal of the frustum separates them (``vertices_meet``)? The
        rest of the complete test: the triangle's plane, then the edge x
        edge axes."""
        keep = np.zeros(len(q), bool)
        alive = np.arange(len(q))
        # The triangle's plane: every frustum vertex strictly on one side.
        tn = cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        off = dot(t[:, 0], tn)
        d = dot(gather(self.verts, q), tn[:, None, :]) - off[:, None]
        tn_len = norm(tn)
        eps = 1e-9 * tn_len * gather(self.scale, q)
        a_lo, a_hi = self._apex_reach(q, d[:, 0], tn, tn_len, off)
        d_min = np.minimum(min_last(d[:, 1:]), a_lo)
        d_max = np.maximum(max_last(d[:, 1:]), a_hi)
        ok = ~((d_min > eps) | (d_max < -eps))
        alive, q, t = alive[ok], q[ok], t[ok]
        # Edge x edge axes (2K frustum edges x 3 triangle edges): the apex's
        # edges first (they separate nearly every pair that is separated),
        # the polygon's edges only for what they leave.
        k = self.side.shape[1]
        for edges in (slice(0, k), slice(k, 2 * k)):
            if not alive.size:
                break
            ok = ~self._edges_separate(q, t, gather(self.edges, q)[:, edges])
            alive, q, t = alive[ok], q[ok], t[ok]
        keep[alive] = True
        return keep

    def _edges_separate(self, q, t, fe) -> np.ndarray:
        """(M,) bool: does an axis fe[m, i] x (a triangle t[m] edge)
        separate frustum q[m] from the triangle (fe (M, E, 3) frustum
        edges)? Round-off errs towards "no"."""
        te = (t[:, [1, 2, 0]] - t)[:, None]  # (M, 1, 3, 3)
        fe = fe[:, :, None]  # (M, E, 1, 3)
        ax = np.stack([fe[..., 1] * te[..., 2] - fe[..., 2] * te[..., 1],
                       fe[..., 2] * te[..., 0] - fe[..., 0] * te[..., 2],
                       fe[..., 0] * te[..., 1] - fe[..., 1] * te[..., 0]], axis=-1).reshape(len(q), -1, 3)
        # Contiguous right-hand factors: the same products, faster.
        fp = np.matmul(ax, gather(self.verts_t, q))  # (M, 3E, K + 1)
        tp = np.matmul(ax, np.ascontiguousarray(t.transpose(0, 2, 1)))  # (M, 3E, 3)
        ax_len = norm(ax)
        eps = 1e-9 * ax_len * gather(self.scale, q)[:, None]
        a_lo, a_hi = self._apex_reach(q, fp[..., 0], ax, ax_len)
        f_max = np.maximum(max_last(fp[..., 1:]), a_hi)
        f_min = np.minimum(min_last(fp[..., 1:]), a_lo)
        sep = (f_max < min_last(tp) - eps) | (max_last(tp) < f_min - eps)
        return any_last(sep)
