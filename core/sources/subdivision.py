"""Adaptive source subdivision and out-of-class repair (beyond the paper's Sections 3-4).

``shade_faces`` runs the paper's per-light algorithm (``polygon_source``,
Sections 3-4) on every (point, face) pair of a light, then flags the pairs
that need refinement and, for those points only, re-runs the SAME algorithm
on the face split at its edge midpoints, recursively up to
``settings.max_depth``:

- triangle -> 4 triangles (corner triangles and the middle one);
- quad / n-gon (n >= 4) -> n quads (corner, edge midpoint, centroid, edge
  midpoint), i.e. a quad gives 4 quads.

The children form a derived ``PolygonLight`` with shared midpoint vertices,
so vertex and edge results are shared between children automatically. The
flagged points keep their sweep order; ``prev`` is restricted to them (-1
where the predecessor is not flagged), so TDF coherence still runs along
rows and chunking never changes an answer. Each level draws from its own
seed (hash of the parent's seed, ``Stream.SUBDIVISION``, depth and face).

Triggers (per (point, face), from its (point, triangle) pairs):

(a) accuracy (active when ``subdivision_tolerance`` > 0): the face carries
    discontinuities (configuration != C000, or MF used) and its error bound
    exceeds the tolerance. The bound is the face's share of the point's
    whole unshadowed light, ``F_face / F_light``: the error of the visible
    polygon (chords and MF points in place of the true outline) is the area
    between outline and polygon, which lies inside the face, so it can never
    exceed the face's own contribution. Children split along the outline
    carry ~2^-depth of it each, so the answer converges as the tolerance
    shrinks (the bound is loose: the real error is a small fraction of it).
(b) out-of-class evidence (active when ``max_depth`` > 0):
    - validation: the predicted visible domain is checked with tests at
      well-spread points of the triangle: the first k points of Roberts' R2
      low-discrepancy sequence, randomly shifted (Cranley-Patterson, keyed
      by (level seed, query id, triangle slot), ``Stream.SUBDIVISION``) and
      folded into the triangle. Each point's expected visibility is the
      predicted domain's there (winding number of the minority polygon(s),
      so non-convex and zig-zag pieces are judged correctly); points within
      ``VALIDATION_MARGIN`` of a minority edge are skipped (the chord
      polygon and the true outline legitimately differ there). A test that
      disagrees means more visibility changes than the configuration allows
      (more than two along an edge, a hole, thin or periodic occluders
      aliased by VS's regular probes: the shift breaks the aliasing). The
      1-D finders report at most two changes per edge, so these tests are
      how extra changes are detected. k is sized by what a miss can cost
      (``detection_count``): a prediction whose error exceeds
      ``VALIDATION_GUARD`` is wrong on at least guard / share of a triangle
      holding ``share`` of the point's light, and k points all miss that
      fraction with probability (1 - guard/share)^k <= ``VALIDATION_MISS``;
      clipped to [``VALIDATION_MIN``, ``VALIDATION_POINTS``]. A fully
      occluded C000 triangle (every vertex and edge probe blocked) gets at
      most ``VALIDATION_OCCLUDED``; children of a face that already failed
      validation at this point ("suspect": out-of-class occluders are known
      to be there) get ``VALIDATION_POINTS`` whatever their share;
    - neighbour evidence (``NEIGHBOUR_EVIDENCE``): a face that failed
      validation at the previous or next point of the sweep row counts as
      failed here too. Out-of-class clutter is a property of the occluders,
      which neighbouring texels share, while a point's own k tests miss a
      thin gap with a probability no affordable k makes small for every
      texel of a bake (the close louvre: a texel seen fully occluded where
      0.157 of the light is visible). Only the neighbours' own failures
      count, so nothing propagates along a row and the answer does not
      depend on how the rows are chunked;
    - the C000 blind spot: a C000 triangle seen fully lit whose frustum
      meets an occluder triangle (``occluder_bounds``, an exact test) hides
      an occluder wholly inside it: it is subdivided (children whose frusta
      meet none are then exactly lit). At ``max_depth`` such a triangle is
      validated like one with discontinuities instead (a thin occluder can
      cross a small child between the edge probes).

At ``max_depth`` a face whose validation still fails falls back to jittered
stratified sampling of that child (``FALLBACK_GRID``^2 samples per fan
triangle, ratio estimator against its exact unshadowed form factor, random
numbers ``Stream.STRATIFIED`` keyed by the query id). A face is *cluttered*
when at least ``CLUTTER_MIN`` validation tests and ``CLUTTER_FRACTION`` of
them disagree (slats, foliage: many changes everywhere): its children would
fail too, so it falls back at once, at the sample density the depth limit
would have reached (grid x 2 per level left), without paying the levels in
between (the slatted fence: 1 372 -> 478 tests per texel, same max error).
Subdivided pairs are flagged ``SUBDIVIDED``, fallen-back ones ``FALLBACK``.

With ``occluder_bounds`` given, a (point, face) pair whose frustum meets no
occluder box is fully lit: shadowed = unshadowed with zero visibility tests.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import rng
from ..integrate.lambert import form_factor
from ..light import PolygonLight
from ..vec3 import cross, dot, gather, norm
from .configurations import CONFIG_MASK, FALLBACK, MF_USED, SUBDIVIDED, Config
from .polygon_source import light_domains, light_layout, vertex_visibility

FALLBACK_GRID = 4  # jittered g x g samples per fan triangle of a fallen-back child at the depth limit
FALLBACK_BLOCK = 1 << 15  # fallback samples per batch (small temporaries: fewer page faults)
BOUNDS_PAIR_BLOCK = 1 << 20  # (point, face) pairs per occluder-bounds call (bounds its memory)
CLUTTER_MIN = 2  # a face is cluttered when at least this many validation tests disagree ...
CLUTTER_FRACTION = 0.15  # ... and at least this fraction of them
VALIDATION_POINTS = 21  # most validation points on one triangle (R2 set, module docstring)
VALIDATION_GUARD = 0.03  # a wrong prediction costing more than this texel error ...
VALIDATION_MISS = 0.05  # ... escapes validation with at most this probability (detection_count)
VALIDATION_MIN = 4  # at least this many on a triangle that is validated at all
VALIDATION_OCCLUDED = 3  # at most this many on a fully occluded C000 triangle
NEIGHBOUR_EVIDENCE = True  # a face failed at a row neighbour counts as failed here (shade_faces)
VALIDATION_MARGIN = 0.03  # skip points this close (x triangle size) to a minority polygon's edge
VALIDATION_BLOCK = 2048  # validation points per batch of edge tests: small temporaries stay in cache


@dataclass
class FaceShading:
    unshadowed: np.ndarray  # (N, F) form factors (>= 0)
    shadowed: np.ndarray  # (N, F)
    tests: np.ndarray  # (N,) int64
    flags: np.ndarray  # (N,) uint8: SUBDIVIDED / FALLBACK seen anywhere below
    ld: object = None  # the top-level LightDomains (None if nothing ran)
    counts: dict = field(default_factory=dict)  # subdivided / fallback / bounds_lit pair counts


def split_face(corners: np.ndarray):
    """Children of one planar convex polygon (K, 3) split at its edge
    midpoints: (vertices (V, 3), faces [index lists]) with the parent's
    orientation. Triangle -> 4 triangles; K >= 4 -> K quads around the
    centroid."""
    k = len(corners)
    mids = 0.5 * (corners + np.roll(corners, -1, axis=0))  # mids[i] on edge i -> i+1
    if k == 3:
        verts = np.vstack([corners, mids])  # 0..2 corners, 3 = m01, 4 = m12, 5 = m20
        faces = [[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]]
    else:
        verts = np.vstack([corners, mids, corners.mean(axis=0, keepdims=True)])
        c = 2 * k
        faces = [[i, k + i, c, k + (i - 1) % k] for i in range(k)]
    return verts, faces


def child_light(light: PolygonLight, face: int) -> PolygonLight:
    verts, faces = split_face(light.vertices[light.faces[face]])
    rad = np.broadcast_to(light.radiance[face], (len(faces), 3))
    return PolygonLight(f"{light.name}/{face}", verts, tuple(faces), rad, light.one_sided)


def _child_seed(seed: int, depth: int, face: int) -> int:
    h = rng.hash_keys(seed, int(rng.Stream.SUBDIVISION), depth, face)
    return int(h >> np.uint64(2))


def _restrict_prev(prev: np.ndarray, sel: np.ndarray) -> np.ndarray:
    pos = np.full(len(prev), -1, dtype=np.int64)
    pos[sel] = np.arange(sel.size)
    p = prev[sel]
    return np.where(p >= 0, pos[np.maximum(p, 0)], -1)


def face_geometry(points, normals, light):
    """Phase 0 of ``shade_light``: (active (N, F), sign (N, F), unshadowed (N, F)).
    A pair is active when some of the face lies above the point's horizon and
    the point is on an emitting side; sign gives |F| for two-sided faces seen
    from behind; unshadowed is the face's form factor (>= 0)."""
    X = light.vertices
    n = len(points)
    n_faces = len(light.faces)
    # Per-coordinate dots, not ``@``: an (N, 3) matrix-vector product goes to
    # BLAS, whose threads then spin on the cores the bake's workers use.
    side = np.stack([dot(points - X[f[0]], light.normals[fi]) for fi, f in enumerate(light.faces)], axis=1)
    height = dot(points, normals)
    above = np.stack([np.logical_or.reduce([dot(normals, X[v]) - height > 0.0 for v in f]) for f in light.faces],
                     axis=1)
    facing = side > 0.0 if light.one_sided else side != 0.0
    active = above & facing
    sign = np.where(side > 0.0, 1.0, -1.0)
    un = np.zeros((n, n_faces))
    # One form-factor call for all faces with as many vertices: the faces
    # are convex, so every row clips to at most k + 1 vertices and gets the
    # arithmetic a call per face would give it.
    sizes = np.array([len(f) for f in light.faces])
    for k in np.unique(sizes):
        fk = np.flatnonzero(sizes == k)
        r, j = np.nonzero(active[:, fk])
        if r.size:
            fi = fk[j]
            polys = X[np.array([light.faces[i] for i in fk])][j]  # (M, k, 3)
            un[r, fi] = sign[r, fi] * form_factor(gather(points, r), gather(normals, r), polys, np.full(r.size, k))
    return active, sign, np.maximum(un, 0.0)


def _lattice(k: int) -> np.ndarray:
    """The first ``k`` points of Roberts' R2 sequence in the unit square
    (k, 2): additive recurrence on the plastic number, low discrepancy for
    every prefix and no preferred direction (a Fibonacci lattice lines up
    along u + v after the fold into a triangle)."""
    g = 1.32471795724474602596  # plastic number: g^3 = g + 1
    i = np.arange(1, k + 1)[:, None]
    return (0.5 + i * np.array([1.0 / g, 1.0 / (g * g)])) % 1.0


def detection_count(share, guard=None, miss=None):
    """Validation points that find a wrong prediction costing more than
    ``guard`` (texel error, shadow-factor units) with probability at least
    1 - ``miss``, on a triangle holding ``share`` of the point's light: such
    a prediction is wrong on at least a fraction f = guard / share of the
    triangle, and k well-spread points all miss that fraction with
    probability about (1 - f)^k. A triangle whose whole share is below
    ``guard`` cannot cost that much: 0 points (the caller's minimum)."""
    guard = VALIDATION_GUARD if guard is None else guard
    miss = VALIDATION_MISS if miss is None else miss
    f = np.clip(guard / np.maximum(np.asarray(share, float), 1e-300), 0.0, 1.0)
    with np.errstate(divide="ignore"):
        k = np.where(f < 1.0, np.ceil(np.log(miss) / np.log1p(-np.minimum(f, 1.0 - 1e-16))), 0.0)
    return k


def _validation_counts(ld, points, normals, total, suspect, lit_check, face_un=None, light=None):
    """Validation points per pair: ``detection_count`` of the triangle's
    share of the point's whole light (a miss costs at most that share),
    clipped to [VALIDATION_MIN, VALIDATION_POINTS]; VALIDATION_POINTS for
    suspect points; at most VALIDATION_OCCLUDED for fully occluded C000;
    none for a C000-lit triangle unless ``lit_check`` asks for it.
    ``face_un`` (N, F), ``light``: the faces' unshadowed form factors
    (``face_geometry``), read for the pairs whose triangle is a whole
    triangular face instead of integrating it again."""
    dom = ld.domains
    pp = ld.pair_point
    f_tri = np.empty(len(pp))
    own = np.zeros(len(pp), bool)
    if face_un is not None:
        own = np.array([len(f) == 3 for f in light.faces])[ld.pair_face]
        f_tri[own] = face_un[pp[own], ld.pair_face[own]]
    rest = np.flatnonzero(~own)
    f_tri[rest] = np.abs(form_factor(gather(points, pp[rest]), gather(normals, pp[rest]), gather(dom.triangles, rest),
                                     np.full(rest.size, 3)))
    share = f_tri / np.where(total[pp] > 0, total[pp], 1.0)
    k = np.clip(detection_count(share), VALIDATION_MIN, VALIDATION_POINTS).astype(np.int64)
    if suspect is not None:
        k = np.where(suspect[pp], VALIDATION_POINTS, k)
    base = dom.config & CONFIG_MASK
    disc = (base != Config.C000) | ((dom.config & MF_USED) != 0)
    occ = (base == Config.C000) & ~dom.base_visible
    lit = lit_check if lit_check is not None else np.zeros(len(pp), bool)
    return np.where(disc | lit, k, np.where(occ, np.minimum(k, VALIDATION_OCCLUDED), 0))


def _used_entries(kr: np.ndarray):
    """The used (row, point) entries of rows holding ``kr`` points each,
    flattened row by row: (row (E,), point number (E,), first entry of
    each row (R,))."""
    row = np.repeat(np.arange(kr.size), kr)
    start = np.cumsum(kr) - kr
    return row, np.arange(row.size) - start[row], start


def _winding_and_distance(x, y, u0, v0, u1, v1):
    """Winding number of a polygon about each point (x[e], y[e]) and the
    squared distance to its nearest edge: (wind (E,), d2 (E,)). The polygon
    of point e has edges (u0, v0)[:, e] -> (u1, v1)[:, e], arrays (k, E)
    (points innermost: every operation runs over long contiguous rows; the
    temporaries are reused in place, E is kept small by the caller)."""
    du, dv = u1 - u0, v1 - v0
    xr, yr = x - u0, y - v0
    left = du * yr
    left -= xr * dv
    # Upward edges with the point on their left count +1, downward ones
    # with the point on their right -1.
    below0, below1 = v0 <= y, v1 <= y
    up = (below0 > below1) & (left > 0)
    down = (below1 > below0) & (left < 0)
    wind = np.add.reduce(np.subtract(up.view(np.int8), down.view(np.int8)), axis=0, dtype=np.int32)
    # Nearest point of each edge: the projection clamped to the segment.
    dd = du * du
    dd += dv * dv
    h = xr * du
    h += yr * dv
    h /= np.where(dd > 0, dd, 1.0)
    np.clip(h, 0.0, 1.0, out=h)
    du *= h
    dv *= h
    xr -= du
    yr -= dv
    xr *= xr
    yr *= yr
    xr += yr
    return wind, xr.min(axis=0)


def _near_box(x, y, u, v, row, margin, reach):
    """Whether each point (x[e], y[e]) lies within ``margin`` (plus a
    relative slack) of the bounding box of its polygon's vertices
    (u, v)[row[e]]; ``margin`` and ``reach`` (a bound on |x| and |y|) per
    polygon. A point farther out is outside the polygon (winding 0) and
    farther than the margin from every edge, and the edge tests would
    compute exactly that: their rounding errors (~1e-16 of the coordinates)
    lie far below the 1e-6 slack, so the sign of every cross product and
    each distance's side of the margin come out as in exact arithmetic."""
    u_lo, u_hi, v_lo, v_hi = u.min(axis=1), u.max(axis=1), v.min(axis=1), v.max(axis=1)
    scale = np.maximum(np.maximum(np.abs(u_lo), np.abs(u_hi)), np.maximum(np.abs(v_lo), np.abs(v_hi)))
    pad = margin + 1e-6 * (margin + scale + reach)
    far = (x < (u_lo - pad)[row]) | (x > (u_hi + pad)[row]) | (y < (v_lo - pad)[row]) | (y > (v_hi + pad)[row])
    return ~far  # NaN anywhere: near (the edge tests decide, as they always did)


def _validate_pairs(ld, points, normals, visibility, query, seed, kp):
    """Section 3's prediction checked at well-spread points of each triangle:
    (wrong (P,) int: tests that disagree, tests (P,)). ``kp`` (P,): points
    per pair (``_validation_counts``).

    A randomly shifted R2 point set (Cranley-Patterson rotation keyed by
    (seed, query, triangle slot)) folded into the triangle; each point's
    expected visibility is the predicted domain's there (inside a minority
    polygon: its visibility, else the majority's). Points within
    VALIDATION_MARGIN (relative to the triangle's size) of a minority
    polygon's boundary are skipped: there the chord polygon and the true
    outline legitimately differ. The shift breaks any alignment between the
    points and periodic occluders (slats aliasing VS's regular probes)."""
    dom = ld.domains
    p = len(ld.pair_point)
    rows = np.flatnonzero(kp > 0)
    if not rows.size:
        return np.zeros(p, np.int64), np.zeros(p, np.int64)
    # Most rows use a few of the VALIDATION_POINTS points: every per-point
    # array holds only the used entries (row er[e], point ej[e]).
    kr = kp[rows]
    er, ej, first = _used_entries(kr)
    lat = _lattice(int(kr.max()))
    pp = ld.pair_point[rows]
    q = query[pp]
    slot = ld.pair_slot[rows]
    key = rng.hash_keys(seed, q, slot, -1, int(rng.Stream.SUBDIVISION))  # the two shifts' common keys, hashed once
    du = rng.uniform_after(key, 0)[er]
    dv = rng.uniform_after(key, 1)[er]
    s = (lat[ej, 0] + du) % 1.0
    t = (lat[ej, 1] + dv) % 1.0
    fold = s + t > 1.0
    s, t = np.where(fold, 1.0 - s, s), np.where(fold, 1.0 - t, t)
    tri = gather(dom.triangles, rows)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    # The points in the triangle's own 2-D frame (counter-clockwise about its normal).
    ba, ca = b - a, c - a
    nrm = cross(ba, ca)
    nrm_len = norm(nrm)
    size = np.sqrt(0.5 * nrm_len)
    nrm_u = nrm / np.maximum(nrm_len, 1e-300)[:, None]
    e1 = ba / np.maximum(norm(ba), 1e-300)[:, None]
    e2 = cross(nrm_u, e1)
    bu, cu = dot(ba, e1), dot(ca, e1)
    bv, cv = dot(ba, e2), dot(ca, e2)
    xu = s * bu[er] + t * cu[er]
    xv = s * bv[er] + t * cv[er]
    use = np.ones(er.size, bool)
    weight = dom.base_visible[rows].astype(np.int64)[er]
    margin = VALIDATION_MARGIN * size
    margin2 = margin ** 2
    sign = np.where(dom.minority_visible[rows], 1, -1)
    reach = 2.0 * np.maximum(np.maximum(np.abs(bu), np.abs(cu)), np.maximum(np.abs(bv), np.abs(cv)))  # >= |xu| + |xv|
    for sl in range(2):
        cnt = dom.minority_counts[rows, sl]
        # Rows grouped by their polygon's vertex count (no padding edges):
        # the edges are set up per row, then gathered for the entries still
        # in use that are near the polygon, a block at a time.
        for k in np.unique(cnt[cnt >= 3]):
            rb = np.flatnonzero(cnt == k)
            poly = dom.minority[rows[rb], sl, :k] - a[rb, None]
            u0 = dot(poly, e1[rb][:, None, :])  # (Rb, k): edge e -> e+1, the last wraps to 0
            v0 = dot(poly, e2[rb][:, None, :])
            ix, j, _ = _used_entries(kr[rb])  # the entries of rows rb (ix: position in rb) ...
            eb = first[rb][ix] + j
            near = use[eb] & _near_box(xu[eb], xv[eb], u0, v0, ix, margin[rb], reach[rb])  # ... in use, near
            ix, eb = ix[near], eb[near]
            edges = [np.ascontiguousarray(z.T) for z in (u0, v0, np.roll(u0, -1, axis=1), np.roll(v0, -1, axis=1))]
            for b0 in range(0, eb.size, VALIDATION_BLOCK):
                ib, e_b = ix[b0:b0 + VALIDATION_BLOCK], eb[b0:b0 + VALIDATION_BLOCK]
                wind, d2 = _winding_and_distance(xu[e_b], xv[e_b], *(np.take(z, ib, axis=1) for z in edges))
                rows_b = er[e_b]
                weight[e_b] += sign[rows_b] * wind
                use[e_b] = d2 > margin2[rows_b]
    # The predicted domain counts each point weight times (0 or 1 when the
    # prediction is a valid domain): it expects visibility where weight > 0.
    e = np.flatnonzero(use)
    if not e.size:
        return np.zeros(p, np.int64), np.zeros(p, np.int64)
    r = er[e]
    x = np.empty((e.size, 3))
    s_e, t_e = s[e], t[e]
    for j in range(3):  # per coordinate: contiguous operands, the same sums
        x[:, j] = (a[:, j][r] + s_e * ba[:, j][r]) + t_e * ca[:, j][r]
    seen = ~visibility.occluded(gather(points, pp[r]), x)
    bad = seen != (weight[e] > 0)
    return (np.bincount(rows[r[bad]], minlength=p).astype(np.int64),
            np.bincount(rows[r], minlength=p).astype(np.int64))


def _pair_sum(index, counts, size):
    """Integer ``counts`` summed per ``index`` (np.add.at's answer; bincount
    is many times faster, exact for counts below 2**53)."""
    return np.bincount(index, weights=counts, minlength=size).astype(np.int64)


def _neighbour_any(prev, flag):
    """(N, F): ``flag`` of the point before or after each point in its row
    (``prev`` links the sweep order; -1 starts a row)."""
    out = np.zeros_like(flag)
    has = np.flatnonzero(prev >= 0)
    out[has] = flag[prev[has]]  # each point has one predecessor
    r, c = np.nonzero(flag[has])
    out[prev[has][r], c] = True  # a predecessor may have several successors: set, never accumulate
    return out


def _fallback(points, normals, light, faces_of, visibility, query, seed, grid=FALLBACK_GRID):
    """Jittered stratified visible fraction of face ``faces_of[i]`` at point i:
    (ratio (M,), tests (M,)). Samples per fan triangle: grid^2, in blocks of
    points so the sample arrays stay small."""
    block = max(1, FALLBACK_BLOCK // (grid * grid))
    if len(points) > block:
        parts = [_fallback(points[i:i + block], normals[i:i + block], light, faces_of[i:i + block], visibility,
                           query[i:i + block], seed, grid) for i in range(0, len(points), block)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    g = grid
    m = len(points)
    num = np.zeros(m)
    den = np.zeros(m)
    tests = np.zeros(m, np.int64)
    X = light.vertices
    k_max = max(len(f) for f in light.faces)
    polys = np.stack([np.vstack([X[f], np.repeat(X[f][-1:], k_max - len(f), axis=0)]) for f in light.faces])
    kf = np.array([len(f) for f in light.faces])
    P = polys[faces_of]  # (M, K, 3)
    cell = np.arange(g * g)
    ci, cj = cell // g, cell % g
    key = rng.hash_keys(seed, query[:, None], faces_of[:, None], 0, int(rng.Stream.STRATIFIED))  # common to every draw
    # Per coordinate, (M, samples) arrays: contiguous operands. The dot
    # products sum as np.einsum does over a length-3 axis, (p0 + p2) + p1.
    pc = [points[:, j, None] for j in range(3)]
    nr = [normals[:, j, None] for j in range(3)]
    ne = [light.normals[faces_of][:, j, None] for j in range(3)]
    for t in range(1, k_max - 1):
        ok = t + 1 < kf[faces_of]
        a, b, c = P[:, 0], P[:, t], P[:, t + 1]
        step = (t - 1) * g * g + cell
        ju = rng.uniform_after(key, 2 * step[None])
        jv = rng.uniform_after(key, 2 * step[None] + 1)
        su = np.sqrt((ci[None] + ju) / g)
        v = (cj[None] + jv) / g
        wa, wb, wc = 1 - su, su * (1 - v), su * v
        x = [(wa * a[:, j, None] + wb * b[:, j, None]) + wc * c[:, j, None] for j in range(3)]
        r = [x[j] - pc[j] for j in range(3)]
        r2 = (r[0] * r[0] + r[2] * r[2]) + r[1] * r[1]
        cos_r = np.maximum((r[0] * nr[0] + r[2] * nr[2]) + r[1] * nr[1], 0.0)
        cos_e = np.abs((r[0] * ne[0] + r[2] * ne[2]) + r[1] * ne[1])
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        w = cos_r * cos_e / np.maximum(r2, 1e-300) ** 2 * (area * ok)[:, None]
        need = w > 0
        vis = np.ones(w.shape, bool)
        rr, cc = np.nonzero(need)
        if rr.size:
            vis[rr, cc] = ~visibility.occluded(points[rr], np.stack([z[rr, cc] for z in x], axis=1))
        tests += need.sum(axis=1)
        num += (w * vis).sum(axis=1)
        den += w.sum(axis=1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0), tests


def shade_faces(points, normals, light, visibility, settings, query, prev, *, total=None, depth: int = 0,
                bounds=None, minimum_finding: bool = True, suspect=None) -> FaceShading:
    """Per-face unshadowed / shadowed form factors of ``light`` at N points,
    with subdivision below ``depth`` (see the module docstring). ``total``
    (N,): the point's whole unshadowed form factor of the top-level light
    (for trigger (a)); computed here at depth 0."""
    n = len(points)
    n_faces = len(light.faces)
    counts = {"subdivided": 0, "fallback": 0, "bounds_lit": 0}
    active, sign, un = face_geometry(points, normals, light)
    if total is None:
        total = un.sum(axis=1)
    tests = np.zeros(n, dtype=np.int64)
    flags = np.zeros(n, dtype=np.uint8)
    run = active.copy()
    vertex_vis = None
    if bounds is not None:
        # Which pairs may meet an occluder, cheapest proof first: a blocked
        # ray to a light vertex (Phase 1, needed anyway) proves the frustum
        # meets one; a tile of neighbouring points whose frustum meets none
        # settles them all; only the rest get the exact test. Every way
        # gives the exact test's answer at the same cost in rays, so how the
        # points were chunked changes nothing.
        vertex_vis, v_tests = vertex_visibility(light, visibility, points, active)
        tests += v_tests
        # All faces with as many vertices in one call (fewer, larger numpy
        # operations; the tiles are per face as they would be face by face).
        unproved = np.stack([active[:, fi] & vertex_vis[:, f].all(axis=1) for fi, f in enumerate(light.faces)],
                            axis=1)  # no ray proved an occluder
        sizes = np.array([len(f) for f in light.faces])
        # Blocks of faces bound the (pairs, k, 3) arrays for lights of many faces.
        per_block = max(1, BOUNDS_PAIR_BLOCK // max(n, 1))
        for k in np.unique(sizes):
            fk_all = np.flatnonzero(sizes == k)
            for b0 in range(0, fk_all.size, per_block):
                fk = fk_all[b0:b0 + per_block]
                r, j = np.nonzero(unproved[:, fk])
                if r.size:
                    fi = fk[j]
                    polys = light.vertices[np.array([light.faces[i] for i in fk])][j]  # (M, k, 3)
                    maybe = bounds.tiles_maybe(gather(points, r), polys, polygon_id=fi)
                    maybe[maybe] = bounds.frustum_maybe(gather(points, r[maybe]), polys[maybe])
                    run[r, fi] = maybe
        counts["bounds_lit"] = int(np.count_nonzero(active & ~run))
    sh = np.where(active & ~run, un, 0.0)
    if not run.any():
        return FaceShading(un, sh, tests, flags, None, counts)
    ld = light_domains(light, light_layout(light), visibility, points, run, query, prev, settings,
                       use_minimum_finding=minimum_finding, vertex_vis=vertex_vis)
    tests += ld.tests
    dom = ld.domains
    pair_points, pair_normals = gather(points, ld.pair_point), gather(normals, ld.pair_point)
    f_pair = dom.form_factor(pair_points, pair_normals) * sign[ld.pair_point, ld.pair_face]
    # Summed per (point, face) in pair order, as np.add.at would: the pairs
    # lie on run entries, where ``sh`` is still 0.
    pair_flat = ld.pair_point * n_faces + ld.pair_face
    sh.reshape(-1)[pair_flat] = np.bincount(pair_flat, weights=f_pair, minlength=n * n_faces)[pair_flat]
    sh = np.clip(sh, 0.0, un)
    if settings.max_depth <= 0:
        return FaceShading(un, sh, tests, flags, ld, counts)

    # --- Triggers per (point, triangle) pair, then per (point, face).
    base = dom.config & CONFIG_MASK
    disc = (base != Config.C000) | ((dom.config & MF_USED) != 0)
    blind = np.zeros(len(base), bool)
    if bounds is not None:
        lit = np.flatnonzero((base == Config.C000) & dom.base_visible)
        # A triangular face is its own triangle: its exact test said "maybe"
        # already (every vertex is visible, so no ray proved it).
        whole = np.array([len(f) == 3 for f in light.faces])[ld.pair_face[lit]]
        blind[lit[whole]] = True
        lit = lit[~whole]
        if lit.size:
            blind[lit] = bounds.frustum_maybe(gather(points, ld.pair_point[lit]), gather(dom.triangles, lit))
    last = depth >= settings.max_depth
    kp = _validation_counts(ld, points, normals, total, suspect, blind if last else None, un, light)
    wrong, v_tests = _validate_pairs(ld, points, normals, visibility, query, settings.seed, kp)
    tests += _pair_sum(ld.pair_point, v_tests, n)
    f_wrong = _pair_sum(pair_flat, wrong, n * n_faces).reshape(n, n_faces)
    f_checked = _pair_sum(pair_flat, v_tests, n * n_faces).reshape(n, n_faces)
    f_disc = np.zeros((n, n_faces), bool)
    f_blind = np.zeros((n, n_faces), bool)
    f_disc.reshape(-1)[pair_flat[disc]] = True
    f_blind.reshape(-1)[pair_flat[blind]] = True
    f_bad = (f_wrong > 0) & run
    if NEIGHBOUR_EVIDENCE:
        # A face that failed at the point before or after this one in the
        # sweep is out of class here too, whatever this point's own tests
        # happened to hit (they miss a thin gap with a probability no count
        # makes small for every texel): it is refined or falls back as if
        # it had failed here. Only the first round's own failures count, so
        # nothing propagates along a row.
        nb = _neighbour_any(prev, f_wrong > 0)
        f_bad_own = f_bad
        f_bad = f_bad | (nb & run & (f_checked > 0))
    else:
        f_bad_own = f_bad
    # Cluttered: many validation tests disagree (slats, foliage): children
    # would fail too, so sample the face now at the density the depth limit
    # would reach, without paying for the levels in between.
    clutter = f_bad_own & (f_wrong >= CLUTTER_MIN) & (f_wrong >= CLUTTER_FRACTION * f_checked) & (not last)
    refine = (f_bad & ~clutter) | f_blind
    if settings.subdivision_tolerance > 0.0:
        share = un / np.where(total > 0, total, 1.0)[:, None]
        refine |= f_disc & (share > settings.subdivision_tolerance)
    refine &= run & ~clutter
    fall = f_bad if last else clutter
    grid = FALLBACK_GRID * 2 ** (settings.max_depth - depth)  # a child per level splits the face in 4

    for fi in range(n_faces):
        sel = np.flatnonzero(fall[:, fi])
        if sel.size:
            seed = _child_seed(settings.seed, depth, 1000 + fi)
            ratio, f_tests = _fallback(points[sel], normals[sel], light, np.full(sel.size, fi), visibility,
                                       query[sel], seed, grid)
            sh[sel, fi] = un[sel, fi] * ratio
            tests[sel] += f_tests
            flags[sel] |= np.uint8(FALLBACK)
            counts["fallback"] += int(sel.size)
        if not last:
            sel = np.flatnonzero(refine[:, fi])
            if not sel.size:
                continue
            sub_settings = settings.with_(seed=_child_seed(settings.seed, depth, fi))
            sub = shade_faces(gather(points, sel), gather(normals, sel), child_light(light, fi), visibility,
                              sub_settings, query[sel], _restrict_prev(prev, sel), total=total[sel], depth=depth + 1,
                              bounds=bounds, minimum_finding=minimum_finding,
                              suspect=f_bad[sel, fi])
            sh[sel, fi] = np.clip(sub.shadowed.sum(axis=1), 0.0, un[sel, fi])
            tests[sel] += sub.tests
            flags[sel] |= np.uint8(SUBDIVIDED) | sub.flags
            counts["subdivided"] += int(sel.size) + sub.counts["subdivided"]
            counts["fallback"] += sub.counts["fallback"]
            counts["bounds_lit"] += sub.counts["bounds_lit"]
    return FaceShading(un, sh, tests, flags, ld, counts)
