"""Texel rasterisation: which lightmap texels a mesh's UV triangles cover, and
the world-space shading point and normal of each.

The paper's lightmap bake (Section 4, "texture-space evaluation") evaluates
the visible-domain approximation once per texel; its temporal/spatial
coherence ("TDF": the previous query's visible domain seeds the next one)
needs the texels in a coherent order. So texels come out row by row, left to
right (sorted by (y, x)), and each knows ``prev``: the texel just left of it
in the same row if that one is in the same UV island, else -1.

Conventions (Blender's): texel (x, y) has its centre at UV
((x + 0.5) / w, (y + 0.5) / h); row 0 is v = 0 (images are bottom-up in
memory, a file is written top-down by ``pipeline/outputs.py``).

Coverage: a texel is covered when its centre lies in a triangle. With
``conservative=True`` a texel whose square merely overlaps a triangle (exact
separating-axis test) is covered too; its point is the triangle's point
nearest to the texel centre (barycentrics clamped onto the triangle), so
island borders do not go dark when the lightmap is filtered. Where several
triangles claim a texel, the one containing the centre wins, else the
nearest; ties go to the lower triangle index (deterministic).

Everything is vectorised: candidate (triangle, texel) pairs are generated
from each triangle's rows, the columns of a row that its edges allow, in
batches of bounded size (a large triangle may span several batches), so
there is no Python loop per texel.
numpy only, no bpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..vec3 import all_last

# Candidate (triangle, texel) pairs examined per batch: bounds peak memory
# (about 200 bytes per candidate) independently of the triangle sizes.
_BATCH = 1 << 21
# Triangle rows whose column spans are found at once (about 150 bytes a row).
_ROWS = 1 << 18
# A centre within this many texels outside a triangle still counts as inside
# (so a centre exactly on a shared edge is never lost to rounding).
_INSIDE_TOL = 1e-6
# For the overlap diagnostic a centre must be this far (texels) inside both
# triangles: shared edges and vertices never count as overlap.
_STRICT_TOL = 1e-4
# UV triangles with less than this area (in texels²) cover nothing.
_MIN_AREA = 1e-12


@dataclass(frozen=True)
class TexelSet:
    """The covered texels of one lightmap, in (y, x) order (row by row, left to
    right). All per-texel arrays have length N."""

    xy: np.ndarray  # (N, 2) int64 texel coordinates, x right, y up (row 0: v = 0)
    points: np.ndarray  # (N, 3) float64 world-space shading points
    normals: np.ndarray  # (N, 3) float64 unit normals (interpolated per corner)
    face: np.ndarray  # (N,) int64 triangle index the point lies on
    prev: np.ndarray  # (N,) int64 index of the texel at x-1, same row and island, else -1
    island: np.ndarray  # (N,) int64 UV island id of the texel's triangle
    coverage_mask: np.ndarray  # (h, w) bool, bottom-up
    query_ids: np.ndarray  # (N,) int64 y * w + x (stable RNG query id)
    barycentric: np.ndarray  # (N, 3) float64 barycentrics of the point in its triangle
    inside: np.ndarray  # (N,) bool: the texel centre lies in the triangle
    resolution: tuple  # (w, h)
    margin: int  # bake margin (texels) for ``dilate``
    triangle_island: np.ndarray  # (T,) int64 island id per triangle

    def __len__(self) -> int:
        return len(self.query_ids)

    @property
    def n_islands(self) -> int:
        return len(np.unique(self.triangle_island))

    def scatter(self, values, fill: float = 0.0) -> np.ndarray:
        """Per-texel values (N,) or (N, C) -> a bottom-up image (h, w) or (h, w, C)."""
        values = np.asarray(values)
        if values.shape[0] != len(self):
            raise ValueError(f"scatter: got {values.shape[0]} values for {len(self)} texels")
        w, h = self.resolution
        img = np.full((h, w) + values.shape[1:], fill, dtype=np.result_type(values.dtype, np.float32))
        img[self.xy[:, 1], self.xy[:, 0]] = values
        return img

    def dilate(self, image) -> np.ndarray:
        """``dilate(image, self.coverage_mask, self.margin)``."""
        return dilate(image, self.coverage_mask, self.margin)


# ---------------------------------------------------------------- validation


def _resolution(resolution) -> tuple:
    try:
        w, h = (int(r) for r in resolution)
        ok = all(float(r) == int(r) for r in resolution)
    except (TypeError, ValueError):
        raise ValueError(f"resolution must be (width, height) integers, got {resolution!r}") from None
    if not ok or not (1 <= w <= 65536 and 1 <= h <= 65536):
        raise ValueError(f"resolution must be (width, height) integers in [1, 65536], got {resolution!r}")
    return w, h


def _tri_array(name: str, a, last: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[1:] != (3, last):
        raise ValueError(f"{name} must be a (T, 3, {last}) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


# ---------------------------------------------------------------- candidates


def _triangle_frames(P: np.ndarray):
    """Per-triangle edge data in texel space. P (T, 3, 2).

    Edge i is the edge opposite vertex i (from vertex i+1 to i+2). Returns
    (area2 signed, inward unit normals (T,3,2), heights (T,3), valid (T,))."""
    a, b, c = P[:, 0], P[:, 1], P[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    e = np.roll(P, -2, axis=1) - np.roll(P, -1, axis=1)  # edge i: P[i+2] - P[i+1]
    length = np.linalg.norm(e, axis=2)
    valid = np.abs(area2) > _MIN_AREA
    sign = np.where(area2 >= 0, 1.0, -1.0)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        # Rotate each edge by -90° (CCW triangles) so the normal points inside.
        n = np.stack([-e[..., 1], e[..., 0]], axis=2) * (sign / np.where(length > 0, length, 1.0))[..., None]
        heights = np.abs(area2)[:, None] / np.where(length > 0, length, 1.0)
    return area2, n, heights, valid


def _row_spans(A, B, C, reach, x0, x1, y0, ny):
    """Per (triangle, texel row): the columns [lo, hi] that can hold a
    candidate. Row r of triangle t has centre y = y0[t] + r + 0.5; a texel
    centre x + 0.5 can pass the edge tests only where every edge line
    d_i = A_i x + B_i y - C_i is above -reach_i, an interval of x per row.
    The interval is widened by a texel each way (rounding) and clipped to
    the triangle's box; the candidates' own tests then decide, so this only
    skips texels that would fail them (a big triangle no longer walks the
    half of its box it does not cover). Returns (triangle (S,), y (S,),
    lo (S,), count (S,))."""
    tri = np.repeat(np.arange(len(ny)), ny)
    first = np.cumsum(ny) - ny
    y = y0[tri] + (np.arange(tri.size) - first[tri])
    py = (y + 0.5)[:, None]
    a = A[tri]
    bound = (C[tri] - B[tri] * py - reach[tri]) / np.where(a != 0.0, a, 1.0)
    # An edge almost parallel to the rows bounds no column (the tests decide).
    lo = np.where(a > 1e-9, bound, -np.inf).max(axis=1)
    hi = np.where(a < -1e-9, bound, np.inf).min(axis=1)
    with np.errstate(invalid="ignore"):
        lo = np.maximum(np.ceil(lo - 0.5) - 1.0, x0[tri])
        hi = np.minimum(np.floor(hi - 0.5) + 1.0, x1[tri])
    count = np.maximum(hi - lo + 1.0, 0.0).astype(np.int64)
    return tri, y, lo.astype(np.int64), count


def _candidates(P: np.ndarray, w: int, h: int, conservative: bool, rows=None):
    """Yield batches of candidate pairs: dict with tri, x, y, dist (texels from
    centre to triangle, 0 inside), bary (M,3), strict (centre well inside)."""
    T = len(P)
    if T == 0:
        return
    area2, n, heights, valid = _triangle_frames(P)
    lo, hi = P.min(axis=1), P.max(axis=1)  # (T, 2) texel space
    if conservative:  # texel squares [x, x+1] overlapping the open box
        x0, y0 = np.floor(lo).T
        x1, y1 = (np.ceil(hi) - 1).T
    else:  # texel centres inside the closed box (with tolerance)
        x0, y0 = np.ceil(lo - 0.5 - _INSIDE_TOL).T
        x1, y1 = np.floor(hi - 0.5 + _INSIDE_TOL).T
    # Clip to the image; a box wholly outside gets a negative extent -> 0.
    r0, r1 = (0, h) if rows is None else rows
    x0, x1 = np.maximum(x0, 0), np.minimum(x1, w - 1)
    y0, y1 = np.maximum(y0, r0), np.minimum(y1, r1 - 1)
    nx = np.where(valid, x1 - x0 + 1, 0).clip(0).astype(np.int64)
    ny = np.where(valid & (nx > 0), y1 - y0 + 1, 0).clip(0).astype(np.int64)
    half_extent = 0.5 * np.abs(n).sum(axis=2)  # (T, 3) square's projection radius per edge normal
    # Edge lines d_i(p) = A_i px + B_i py - C_i: signed distance, positive inside.
    A, B = n[..., 0], n[..., 1]
    C = np.einsum("tij,tij->ti", n, np.roll(P, -1, axis=1))
    inv_h = 1.0 / np.where(heights > 0, heights, 1.0)
    reach = np.maximum(half_extent, _INSIDE_TOL) if conservative else np.full_like(half_extent, _INSIDE_TOL)
    y0 = y0.astype(np.int64)
    # Triangles in groups of about _ROWS rows, so the row spans too take
    # bounded memory, then each group's candidates in batches.
    row_ends = np.cumsum(ny)
    cuts = np.searchsorted(row_ends, np.arange(_ROWS, int(row_ends[-1]), _ROWS), side="left") + 1
    for t0, t1 in zip(np.r_[0, cuts], np.r_[cuts, T]):
        if t1 > t0:
            yield from _candidate_batches(P, t0, t1, A, B, C, reach, half_extent, inv_h, x0, x1, y0, ny, conservative)


def _candidate_batches(P, t0, t1, A, B, C, reach, half_extent, inv_h, x0, x1, y0, ny, conservative):
    """``_candidates``' batches for triangles t0 <= t < t1."""
    tri_of, span_y, span_x, count = _row_spans(*(z[t0:t1] for z in (A, B, C, reach, x0, x1, y0, ny)))
    span_tri = tri_of + t0
    ends = np.cumsum(count)
    total = int(ends[-1]) if ends.size else 0
    starts = ends - count

    for g0 in range(0, total, _BATCH):
        g = np.arange(g0, min(g0 + _BATCH, total), dtype=np.int64)
        span = np.searchsorted(ends, g, side="right")
        tri = span_tri[span]
        x = span_x[span] + (g - starts[span])
        y = span_y[span]
        px, py = x + 0.5, y + 0.5  # texel centres
        d = A[tri] * px[:, None] + B[tri] * py[:, None] - C[tri]
        inside = all_last(d >= -_INSIDE_TOL)
        keep = inside | all_last(d > -half_extent[tri]) if conservative else inside
        if not keep.all():
            tri, x, y, px, py, d, inside = tri[keep], x[keep], y[keep], px[keep], py[keep], d[keep], inside[keep]
        # Interior barycentrics: distance to edge i over the height of vertex i.
        bary = np.maximum(d * inv_h[tri], 0.0)
        bary /= np.maximum(bary.sum(axis=1, keepdims=True), 1e-300)
        dist = np.zeros(len(tri))
        out = ~inside
        if out.any():
            p = np.stack([px[out], py[out]], axis=1)
            bo, do = _closest_on_triangle(p, P[tri[out]])
            bary[out], dist[out] = bo, do
        yield dict(tri=tri, x=x, y=y, dist=dist, bary=bary, strict=all_last(d > _STRICT_TOL))


def _closest_on_triangle(p: np.ndarray, V: np.ndarray):
    """Nearest point of each triangle V (M,3,2) to p (M,2), for p outside:
    the nearest point on the three edges. Returns (barycentrics, distance)."""
    a = V
    b = np.roll(V, -1, axis=1)  # edge k runs from vertex k to k+1
    ab = b - a
    L2 = np.einsum("mkj,mkj->mk", ab, ab)
    t = np.einsum("mkj,mkj->mk", p[:, None, :] - a, ab) / np.where(L2 > 0, L2, 1.0)
    t = t.clip(0.0, 1.0)
    q = a + t[..., None] * ab
    d2 = np.einsum("mkj,mkj->mk", p[:, None, :] - q, p[:, None, :] - q)
    k = np.argmin(d2, axis=1)
    rows = np.arange(len(p))
    tk = t[rows, k]
    bary = np.zeros((len(p), 3))
    bary[rows, k] = 1.0 - tk
    bary[rows, (k + 1) % 3] = tk
    return bary, np.sqrt(d2[rows, k])


def _best_per_texel(key, dist, tri, *rest):
    """Keep one candidate per texel key: smallest distance, then lowest
    triangle index. Returns the arrays filtered and sorted by key.

    Most keys have a single candidate (a texel inside one triangle): those
    are kept as they are, only the contested ones are sorted, and the
    winners are put in key order through a table over the keys' range
    (the batch's rows), not by a sort of them all."""
    if not len(key):
        return (key, dist, tri) + rest
    k0 = int(key.min())
    span = int(key.max()) - k0 + 1
    if span > 4 * len(key) + 1024:  # sparse keys: a table would cost more than the sort
        order = np.lexsort((tri, dist, key))
        k = key[order]
        first = np.ones(len(k), dtype=bool)
        first[1:] = k[1:] != k[:-1]
        sel = order[first]
        return (key[sel], dist[sel], tri[sel]) + tuple(r[sel] for r in rest)
    local = key - k0
    contested = np.flatnonzero(np.bincount(local, minlength=span)[local] > 1)
    winner = np.ones(len(key), dtype=bool)
    if contested.size:
        order = contested[np.lexsort((tri[contested], dist[contested], key[contested]))]
        k = key[order]
        beaten = np.zeros(len(k), dtype=bool)
        beaten[1:] = k[1:] == k[:-1]
        winner[order[beaten]] = False
    table = np.full(span, -1, dtype=np.int64)
    table[local[winner]] = np.flatnonzero(winner)
    sel = table[table >= 0]
    return (key[sel], dist[sel], tri[sel]) + tuple(r[sel] for r in rest)


# ---------------------------------------------------------------- islands


def triangle_islands(uv, positions=None) -> np.ndarray:
    """UV island id per triangle: connected components of triangles sharing a
    UV vertex (and so any UV edge). A corner is identified by its exact UV
    and, when given, its exact world position, so stacked or mirrored UV
    islands of different geometry stay apart (as Blender's UV islands do).
    Vectorised union-find (hooking to the smaller root + pointer jumping).
    Ids are consecutive from 0, in order of each island's first triangle."""
    uv = np.asarray(uv, dtype=np.float64)
    T = len(uv)
    if T == 0:
        return np.zeros(0, dtype=np.int64)
    corners = uv.reshape(T * 3, 2) + 0.0  # + 0.0 turns -0.0 into 0.0
    if positions is not None:
        corners = np.concatenate([corners, np.asarray(positions, dtype=np.float64).reshape(T * 3, 3) + 0.0], axis=1)
    _, vid = np.unique(corners, axis=0, return_inverse=True)
    vid = vid.reshape(-1)
    # Bipartite graph: nodes 0..T-1 are triangles, T.. are welded corners.
    a = np.repeat(np.arange(T), 3)
    b = T + vid
    parent = np.arange(T + int(vid.max()) + 1)
    while True:
        ra, rb = parent[a], parent[b]
        diff = ra != rb
        if not diff.any():
            break
        lo, hi = np.minimum(ra[diff], rb[diff]), np.maximum(ra[diff], rb[diff])
        np.minimum.at(parent, hi, lo)  # parent[i] <= i always: no cycles
        while True:  # pointer jumping to the roots
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt
    _, ids = np.unique(parent[:T], return_inverse=True)
    return ids.reshape(-1).astype(np.int64)


# ---------------------------------------------------------------- public API


def rasterize(uv, positions, normals, resolution, margin: int = 16, conservative: bool = True,
              islands=None, rows=None) -> TexelSet:
    """Rasterise per-triangle UVs (T,3,2) into texels; see the module docstring.

    ``positions`` (T,3,3) and ``normals`` (T,3,3) are world-space per-corner
    values, interpolated with the texel's barycentrics (normals renormalised;
    a degenerate normal falls back to the triangle's geometric normal).
    ``margin`` is not used for coverage: it is carried for ``dilate``.
    ``islands`` (T,) optional island id per triangle (e.g. from the mesh's
    own topology); by default ``triangle_islands(uv, positions)``.
    ``rows`` (r0, r1): only texel rows r0 <= y < r1. Bands of whole rows
    give exactly the full raster's texels and ``prev`` links for those
    rows, so a bake of any resolution can run band by band in bounded
    memory."""
    uv = _tri_array("uv", uv, 2)
    positions = _tri_array("positions", positions, 3)
    normals = _tri_array("normals", normals, 3)
    if not (len(uv) == len(positions) == len(normals)):
        raise ValueError(f"uv, positions and normals disagree on the triangle count: "
                         f"{len(uv)}, {len(positions)}, {len(normals)}")
    w, h = _resolution(resolution)
    if isinstance(margin, bool) or not isinstance(margin, (int, np.integer)) or margin < 0:
        raise ValueError(f"margin must be a non-negative integer (texels), got {margin!r}")
    if rows is not None:
        rows = (int(rows[0]), int(rows[1]))
        if not 0 <= rows[0] < rows[1] <= h:
            raise ValueError(f"rows must satisfy 0 <= r0 < r1 <= {h}, got {rows!r}")
    P = uv * np.array([w, h], dtype=np.float64)

    parts = []
    for c in _candidates(P, w, h, bool(conservative), rows):
        key = c["y"] * w + c["x"]
        parts.append(_best_per_texel(key, c["dist"], c["tri"], c["bary"]))
    if parts:
        key, dist, tri, bary = (np.concatenate(z) for z in zip(*parts))
        if len(parts) > 1:  # a texel may have candidates in several batches
            key, dist, tri, bary = _best_per_texel(key, dist, tri, bary)
    else:
        key, dist, tri, bary = np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3))
    key = key.astype(np.int64)
    tri = tri.astype(np.int64)

    x, y = key % w, key // w
    pts = np.einsum("ni,nij->nj", bary, positions[tri])
    nrm = np.einsum("ni,nij->nj", bary, normals[tri])
    length = np.linalg.norm(nrm, axis=1)
    bad = ~(length > 1e-12)
    if bad.any():  # fall back to the geometric normal
        V = positions[tri[bad]]
        nrm[bad] = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
        length[bad] = np.linalg.norm(nrm[bad], axis=1)
        still = ~(length > 1e-300)
        nrm[still] = (0.0, 0.0, 1.0)
        length[still] = 1.0
    nrm /= length[:, None]

    if islands is None:
        tri_island = triangle_islands(uv, positions)
    else:
        tri_island = np.asarray(islands)
        if tri_island.shape != (len(uv),) or not np.issubdtype(tri_island.dtype, np.integer):
            raise ValueError(f"islands must be ({len(uv)},) integers, got {tri_island.dtype} {tri_island.shape}")
        tri_island = tri_island.astype(np.int64)
    island = tri_island[tri] if len(tri) else np.zeros(0, dtype=np.int64)
    # Texels are sorted by key = (y, x); the left neighbour is the previous
    # entry when its key is one less (and x > 0, so it is in the same row).
    prev = np.full(len(key), -1, dtype=np.int64)
    if len(key) > 1:
        link = (key[1:] == key[:-1] + 1) & (x[1:] > 0) & (island[1:] == island[:-1])
        prev[1:][link] = np.nonzero(link)[0]
    mask = np.zeros((h, w), dtype=bool)
    mask[y, x] = True
    return TexelSet(
        xy=np.stack([x, y], axis=1), points=pts, normals=nrm, face=tri, prev=prev, island=island,
        coverage_mask=mask, query_ids=key, barycentric=bary, inside=dist == 0.0,
        resolution=(w, h), margin=int(margin), triangle_island=tri_island,
    )


def uv_overlap_fraction(uv, resolution) -> float:
    """Fraction of the covered texels whose centre lies strictly inside more
    than one triangle (shared edges and vertices do not count): a UV layout
    that overlaps itself bakes one texel for several surfaces (warn)."""
    uv = _tri_array("uv", uv, 2)
    w, h = _resolution(resolution)
    P = uv * np.array([w, h], dtype=np.float64)
    covered, strict = [], []
    for c in _candidates(P, w, h, conservative=False):
        key = c["y"] * w + c["x"]
        covered.append(key)
        strict.append(key[c["strict"]])
    n_covered = len(np.unique(np.concatenate(covered))) if covered else 0
    if not n_covered:  # no texel centre lies in any triangle
        return 0.0
    _, counts = np.unique(np.concatenate(strict), return_counts=True)
    return float(np.count_nonzero(counts > 1)) / n_covered


def uv_out_of_range(uv, tolerance: float = 1e-6) -> np.ndarray:
    """(T,) bool: triangles with a UV corner outside [0, 1]² (those parts are
    not baked: the lightmap does not tile)."""
    uv = _tri_array("uv", uv, 2)
    return np.any((uv < -tolerance) | (uv > 1.0 + tolerance), axis=(1, 2))


_NEIGHBOURS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]


def dilate(image, mask, margin: int, return_mask: bool = False):
    """Bake margin ("extend", as Cycles' bake margin): fill empty texels ring
    by ring, each new texel the mean of its already filled 8-neighbours, up
    to ``margin`` rings (Chebyshev distance) from the covered texels. Texels
    farther away keep their values. ``image`` (h, w) or (h, w, C), ``mask``
    (h, w) bool of filled texels. Returns a new image (and the grown mask if
    ``return_mask``)."""
    img = np.array(image, dtype=np.float64 if np.asarray(image).dtype == np.float64 else np.float32)
    flat = img.ndim == 2
    if flat:
        img = img[..., None]
    if img.ndim != 3:
        raise ValueError(f"image must be (h, w) or (h, w, C), got shape {np.shape(image)}")
    filled = np.array(mask, dtype=bool)
    if filled.shape != img.shape[:2]:
        raise ValueError(f"mask shape {filled.shape} does not match image shape {img.shape[:2]}")
    if isinstance(margin, bool) or not isinstance(margin, (int, np.integer)) or margin < 0:
        raise ValueError(f"margin must be a non-negative integer (texels), got {margin!r}")
    h, w = filled.shape
    for _ in range(int(margin)):
        if filled.all() or not filled.any():
            break
        # The ring: empty texels with a filled 8-neighbour (3x3 box count).
        p = np.pad(filled, 1).astype(np.uint8)
        rows = p[:-2] + p[1:-1] + p[2:]
        new = ~filled & ((rows[:, :-2] + rows[:, 1:-1] + rows[:, 2:]) > 0)
        ys, xs = np.nonzero(new)
        if len(ys) == 0:
            break
        total = np.zeros((len(ys), img.shape[2]), dtype=np.float64)
        count = np.zeros(len(ys))
        for dy, dx in _NEIGHBOURS:  # 8 gathers over the ring only
            yy, xx = ys + dy, xs + dx
            ok = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
            ok[ok] = filled[yy[ok], xx[ok]]
            total[ok] += img[yy[ok], xx[ok]]
            count += ok
        img[ys, xs] = total / count[:, None]
        filled |= new
    if flat:
        img = img[..., 0]
    return (img, filled) if return_mask else img


def scene_scale(positions) -> float:
    """A scene's length scale: the diagonal of the bounding box of ``positions``
    (any (..., 3) array), at least 1e-8 so offsets never vanish."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return 1.0
    return max(float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))), 1e-8)


def offset_points(points, normals, scale: float, relative: float = 1e-5) -> np.ndarray:
    """Ray origins lifted off the surface against self-shadowing ("shadow
    acne"): ``points + normals * (relative * scale)``, with ``scale`` the
    scene's length scale (``scene_scale``: bounding-box diagonal), so the
    offset is 1e-5 of the scene size by default whatever its units are: far
    below a texel on any sensible lightmap, far above float32 ray-tracing
    error (~1e-7 relative). Points are moved along their (unit) normals,
    i.e. towards the lit side the lightmap is baked for."""
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.shape != normals.shape or points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points and normals must both be (N, 3); got {points.shape} and {normals.shape}")
    scale = float(scale)
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive finite length, got {scale!r}")
    if not (0 <= relative < 0.1):
        raise ValueError(f"relative offset must be in [0, 0.1), got {relative!r}")
    return points + normals * (relative * scale)
