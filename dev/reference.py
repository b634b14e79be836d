"""Reference estimators of shadowed form factors, for tests and benchmarks.

Two independent truths for the paper's visible-domain approximation:

- ``exact_form_factor`` / ``exact_shadow_factor``: the exact visible part of
  each light face, for CONVEX polyhedral occluders. The shadow of a convex
  occluder K on the plane of a face, seen from P, is the central projection
  from P of K clipped to the slab between P and that plane; it is convex, so
  it is the 2-D convex hull of the projected vertices of the clipped
  polytope (K's vertices inside the slab plus the crossings of K's edges
  with the two slab planes). The shadows are united, subtracted from the
  face polygon (shapely), and the visible region -- exterior rings minus
  holes -- is integrated with Lambert's formula (``core/integrate/lambert.py``), the
  paper's Section "Integration of the visible polygon".
  ``exact_shadow_factor_spheres`` does the same for spheres, whose shadows
  are conics: the silhouette circle seen from P, finely sampled.
- ``stratified_estimate``: jittered stratified supersampling of the light
  (or the paper's regular-grid supersampling baseline, Fig. 7), through any
  ``Visibility`` backend.

Visibility semantics match ``core.visibility.interface``: a segment P -> y is trimmed
by ``segment_epsilon`` at both ends. Along every segment from P to a face
plane the slab coordinate s (1 at P's plane, 0 on the face plane) is linear,
so that trimming is exactly the slab e <= s <= 1 - e used here, which also
keeps the central projection finite.

Cost: occluder hull edges are found once per call (``hull_edges``, about
2 s for a 1106-vertex sphere); then, for the Fig. 7 scene (triangle light;
sphere of 1106 vertices, 48-sided cone, box) 65 536 floor points take about
60-110 s on 2 shared cores, and 3 occluders of 482/129/8 vertices about
40 s. ``exact_shadow_factor_spheres`` at 2048 segments: about 2 ms per
point and sphere.

Radiance: the form factors are radiance-free; face f contributes F_f, taken
as |F_f| for two-sided lights and max(F_f, 0) for one-sided lights (signed
F as in ``lambert.form_factor``). Shadow factors weight faces by
``light.power_weight``; where a point receives no light at all the shadow
factor is 1 (nothing is shadowed). shapely is imported only inside the
functions that need it, so ``core`` imports without it.
"""
from __future__ import annotations

import numpy as np

from ..core.integrate import lambert
from ..core.light import PolygonLight
from ..core.rng import Stream, uniform
from ..core.visibility.interface import Visibility, as_points

_POINT_CHUNK = 2048


# --------------------------------------------------------------------------
# Geometry helpers


def _check_points_normals(points, normals):
    points = as_points("points", points)
    normals = as_points("normals", normals)
    if normals.shape != points.shape:
        raise ValueError(f"normals must have the shape of points {points.shape}, got {normals.shape}")
    if np.any(np.linalg.norm(normals, axis=1) == 0.0):
        raise ValueError("normals contain zero-length vectors")
    return points, normals


def _check_light(light):
    if not isinstance(light, PolygonLight):
        raise ValueError(f"light must be a PolygonLight, got {type(light).__name__}")
    return light


def _face_frame(light: PolygonLight, f: int):
    """Origin, in-plane axes U, W (U x W = face normal, so the face is
    counter-clockwise in (U, W) coordinates), normal and the face's 2-D polygon."""
    poly = light.vertices[light.faces[f]]
    n = light.normals[f]
    o = poly[0]
    u = poly[1] - poly[0]
    u = u / np.linalg.norm(u)
    w = np.cross(n, u)
    return o, u, w, n, np.stack([(poly - o) @ u, (poly - o) @ w], axis=1)


def _sided(f_signed: np.ndarray, one_sided: bool) -> np.ndarray:
    return np.maximum(f_signed, 0.0) if one_sided else np.abs(f_signed)


def _supporting(v, i, j, scale, tol):
    """Mask over pairs (i, j): the line through v_i, v_j supports the point
    set with a dihedral angle below pi, i.e. projected along v_j - v_i the
    other points leave an angular gap > pi around the line's image (gap
    exactly pi: a diagonal of a flat facet). Vectorised in chunks of pairs."""
    keep = np.zeros(len(i), bool)
    step = max(1, (1 << 22) // len(v))
    for lo in range(0, len(i), step):
        ii, jj = i[lo:lo + step], j[lo:lo + step]
        axis = v[jj] - v[ii]
        axis = axis / np.linalg.norm(axis, axis=1)[:, None]
        helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        a = np.cross(axis, helper)
        a /= np.linalg.norm(a, axis=1)[:, None]
        b = np.cross(axis, a)
        rel = v[None, :, :] - v[ii, None, :]  # (P, M, 3)
        x, y = np.einsum("pmj,pj->pm", rel, a), np.einsum("pmj,pj->pm", rel, b)
        on_line = np.hypot(x, y) <= tol * scale
        ang = np.arctan2(y, x)
        # Points on the line itself do not constrain it: give them a copy of
        # some other angle (duplicates do not change the gaps).
        ref = np.take_along_axis(ang, np.argmin(on_line, axis=1)[:, None], axis=1)
        ang = np.sort(np.where(on_line, ref, ang), axis=1)
        gaps = np.diff(ang, axis=1)
        wrap = 2.0 * np.pi - (ang[:, -1] - ang[:, 0])
        max_gap = np.maximum(gaps.max(axis=1) if gaps.shape[1] else 0.0, wrap)
        keep[lo:lo + step] = (max_gap > np.pi + 1e-6) | np.all(on_line, axis=1)
    return keep


def hull_edges(vertices, tol: float = 1e-9) -> np.ndarray:
    """Vertex pairs (E, 2), i < j: the edges of the convex hull of
    ``vertices`` (M, 3).

    The hull edges at a vertex v_i are the extreme rays of the cone spanned
    by the directions to all other points. With an axis a inside that cone
    (here: towards the centroid, where every direction makes an angle under
    ~89.9 degrees with it) the directions are centrally projected onto the
    plane a . x = 1, and the extreme rays are the vertices of the 2-D
    convex hull there (shapely, vectorised over vertices). Vertices where
    the centroid axis does not work fall back to a brute-force supporting
    line test, and every candidate is then confirmed by the exact test: the
    line through the pair supports the set with a dihedral angle below pi
    (diagonals of flat facets, and edges within 1e-6 rad of flat, which
    move a clipped hull by at most 1e-6 of an edge length, are left out).
    shapely + numpy.
    """
    import shapely

    v = as_points("vertices", vertices)
    m = len(v)
    scale = max(np.ptp(v, axis=0).max(), 1e-300)
    axis = v.mean(axis=0) - v
    alen = np.linalg.norm(axis, axis=1)
    pairs, fallback = [], list(np.nonzero(alen <= 1e-9 * scale)[0])
    k_all = np.arange(m)
    for lo in range(0, m, 256):
        rows = np.arange(lo, min(m, lo + 256))
        rows = rows[alen[rows] > 1e-9 * scale]
        if len(rows) == 0:
            continue
        a = axis[rows] / alen[rows, None]
        d = v[None, :, :] - v[rows, None, :]  # (R, M, 3)
        dlen = np.linalg.norm(d, axis=2)
        valid = dlen > 1e-12 * scale
        d = d / np.where(valid, dlen, 1.0)[..., None]
        dots = np.einsum("rmj,rj->rm", d, a)
        ok = np.all(np.where(valid, dots > 1e-3, True), axis=1) & valid.any(axis=1)
        fallback += list(rows[~ok])
        rows, a, d, dots, valid = rows[ok], a[ok], d[ok], dots[ok], valid[ok]
        if len(rows) == 0:
            continue
        helper = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        b1 = np.cross(a, helper)
        b1 /= np.linalg.norm(b1, axis=1)[:, None]
        b2 = np.cross(a, b1)
        q = d / np.where(valid, dots, 1.0)[..., None]
        xy = np.stack([np.einsum("rmj,rj->rm", q, b1), np.einsum("rmj,rj->rm", q, b2)], axis=-1)
        r_idx, k_idx = np.nonzero(valid)
        hulls = shapely.convex_hull(shapely.multipoints(xy[r_idx, k_idx], indices=r_idx))
        # GEOS returns a subset of the input coordinates: match them exactly.
        hxy, hrow = shapely.get_coordinates(hulls, return_index=True)
        match = np.all(xy[hrow] == hxy[:, None, :], axis=2) & valid[hrow]
        found = match.any(axis=1)
        pairs.append(np.stack([rows[hrow[found]], k_all[np.argmax(match[found], axis=1)]], axis=1))
    for i in fallback:  # every pair through these vertices
        pairs.append(np.stack([np.full(m, i), k_all], axis=1))
    if not pairs:
        return np.zeros((0, 2), np.int64)
    e = np.sort(np.concatenate(pairs).astype(np.int64), axis=1)
    e = np.unique(e, axis=0)
    e = e[np.linalg.norm(v[e[:, 1]] - v[e[:, 0]], axis=1) > 1e-12 * scale]
    # The cone-hull step can keep near-collinear rays (facet diagonals, by
    # rounding); the exact supporting-line test on the candidates drops them.
    return e[_supporting(v, e[:, 0], e[:, 1], scale, tol)]


_CULL_DIRECTIONS = 16


def _strictly_inner(proj, valid):
    """Mask (N, M) of candidates strictly inside the polygon of their row's
    extreme points in 16 directions (Akl-Toussaint): they cannot be hull
    vertices, so dropping them leaves every hull unchanged but saves most of
    shapely's work for finely tessellated occluders."""
    ang = 2.0 * np.pi * np.arange(_CULL_DIRECTIONS) / _CULL_DIRECTIONS
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    # Extreme point per direction, one direction at a time to bound memory.
    best = np.stack([np.argmax(np.where(valid, proj @ dirs[d], -np.inf), axis=1)
                     for d in range(_CULL_DIRECTIONS)], axis=1)  # (N, D)
    ext = np.take_along_axis(proj, best[..., None], axis=1)  # (N, D, 2) in ccw order
    nxt = np.roll(ext, -1, axis=1)
    edge = nxt - ext
    area = 0.5 * np.sum(ext[..., 0] * nxt[..., 1] - ext[..., 1] * nxt[..., 0], axis=1)
    span = np.ptp(np.where(valid[..., None], proj, 0.0), axis=1).max(axis=1)
    tol = 1e-9 * span * span
    out = valid & (area > tol)[:, None]
    for d in range(_CULL_DIRECTIONS):
        rel = proj - ext[:, d:d + 1, :]
        cross = edge[:, d:d + 1, 0] * rel[..., 1] - edge[:, d:d + 1, 1] * rel[..., 0]
        degenerate = (np.abs(edge[:, d]).sum(axis=1) == 0.0)[:, None]
        out &= degenerate | (cross > tol[:, None])
    return out


def _shadow_hulls(p_uv, verts_uv, verts_s, edges, eps, convex_ring=False):
    """Shadows (shapely array (N,)) of one convex occluder per point.

    ``verts_uv`` (N, M, 2) and ``verts_s`` (N, M) are the occluder's vertices
    in face-plane coordinates and slab coordinate s for each point, ``p_uv``
    (N, 2) the foot of P. A point x of the slab projects to
    p_uv + (x_uv - p_uv) / (1 - s_x). ``edges`` (E, 2) vertex pairs.
    ``convex_ring``: the vertices are a planar convex polygon in order (a
    sphere's silhouette), so rows wholly inside the slab need no hull.
    """
    import shapely

    n_pts = len(p_uv)
    inside = (verts_s >= eps) & (verts_s <= 1.0 - eps)
    proj_v = p_uv[:, None, :] + (verts_uv - p_uv[:, None, :]) / np.where(inside, 1.0 - verts_s, 1.0)[..., None]
    out = np.full(n_pts, shapely.Polygon(), dtype=object)
    general = np.ones(n_pts, bool)
    if convex_ring:
        whole = np.all(inside, axis=1)
        if whole.any():
            # Central projection keeps a convex polygon convex and in order.
            out[whole] = shapely.polygons(proj_v[whole])
        general = ~whole
    elif verts_uv.shape[1] >= 32:  # culling pays only for finely tessellated occluders
        inside &= ~_strictly_inner(proj_v, inside)
    inside &= general[:, None]
    rows, cols = np.nonzero(inside)
    coords, owner = [proj_v[rows, cols]], [rows]
    if len(edges):
        sa, sb = verts_s[:, edges[:, 0]], verts_s[:, edges[:, 1]]
        for level in (eps, 1.0 - eps):
            rows, cols = np.nonzero(((sa - level) * (sb - level) < 0.0) & general[:, None])
            a, b = edges[cols, 0], edges[cols, 1]
            t = (level - verts_s[rows, a]) / (verts_s[rows, b] - verts_s[rows, a])
            xy = verts_uv[rows, a] + t[:, None] * (verts_uv[rows, b] - verts_uv[rows, a])
            coords.append(p_uv[rows] + (xy - p_uv[rows]) / (1.0 - level))
            owner.append(rows)
    owner = np.concatenate(owner)
    proj = np.concatenate(coords)
    if len(owner):
        # Hull of each row's points, built as a line string through them
        # (shapely makes those straight from coordinates; points are slow).
        # Each row's first point is repeated so a lone point still makes a line.
        first_of_row = np.unique(owner, return_index=True)[1]
        owner = np.concatenate([owner, owner[first_of_row]])
        proj = np.concatenate([proj, proj[first_of_row]])
        order = np.argsort(owner, kind="stable")
        lines = np.full(n_pts, None, dtype=object)
        shapely.linestrings(proj[order], indices=owner[order], out=lines)
        has = ~shapely.is_missing(lines)
        out[has] = shapely.convex_hull(lines[has])
    return out


def _rings_form_factor(points, normals, rings, owner, sign, o, u, w):
    """Sum into (N,) of sign * Lambert form factor of each 2-D ring lifted
    to the face plane. Rings are bucketed by length to bound the padding."""
    import shapely

    total = np.zeros(len(points))
    if len(rings) == 0:
        return total
    xy, ring_id = shapely.get_coordinates(rings, return_index=True)
    lengths = np.bincount(ring_id, minlength=len(rings))
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    cap = 2 ** np.ceil(np.log2(np.maximum(lengths, 4))).astype(np.int64)
    for c in np.unique(cap):
        sel = np.nonzero(cap == c)[0]
        step = max(1, (1 << 21) // int(c))
        for lo in range(0, len(sel), step):
            r = sel[lo:lo + step]
            slot = np.minimum(np.arange(c)[None, :], lengths[r, None] - 1)
            uv = xy[starts[r, None] + slot]  # (R, c, 2), padded with the last vertex
            poly = o + uv[..., :1] * u + uv[..., 1:] * w
            f = lambert.form_factor(points[owner[r]], normals[owner[r]], poly, lengths[r])
            np.add.at(total, owner[r], sign[r] * f)
    return total


def _visible_form_factor(points, normals, face_poly, shadows, o, u, w):
    """Signed Lambert form factor (N,) of face_poly minus shadows (N,)."""
    import shapely

    visible = shapely.difference(face_poly, shadows)
    parts, owner = shapely.get_parts(visible, return_index=True)
    # A face hidden from a point leaves an empty polygon: no ring to integrate.
    is_poly = (shapely.get_type_id(parts) == shapely.GeometryType.POLYGON) & ~shapely.is_empty(parts)
    parts, owner = parts[is_poly], owner[is_poly]
    rings = [shapely.get_exterior_ring(parts)]
    owners = [owner]
    signs = [np.where(shapely.is_ccw(rings[0]), 1.0, -1.0)]
    n_holes = shapely.get_num_interior_rings(parts)
    for k in range(int(n_holes.max()) if len(parts) else 0):
        has = n_holes > k
        hole = shapely.get_interior_ring(parts[has], k)
        rings.append(hole)
        owners.append(owner[has])
        # Holes subtract: oriented like the face (ccw) they count negative.
        signs.append(np.where(shapely.is_ccw(hole), -1.0, 1.0))
    return _rings_form_factor(points, normals, np.concatenate(rings), np.concatenate(owners),
                              np.concatenate(signs), o, u, w)


def _occluder_arrays(occluders):
    out = []
    for j, v in enumerate(occluders):
        v = np.asarray(v, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.all(np.isfinite(v)):
            raise ValueError(f"occluder {j} must be a finite (M >= 4, 3) vertex array, got shape {v.shape}")
        out.append((v, hull_edges(v)))
    return out


def _exact_per_face(points, normals, light, occluder_fn, segment_epsilon, chunk=_POINT_CHUNK, convex_ring=False):
    """(unshadowed, shadowed) per face, (N, F), radiance-free and sided.
    ``occluder_fn(points) -> list of (vertices (N, M, 3), edges (E, 2))``."""
    import shapely

    if not (1e-9 <= segment_epsilon < 0.5):
        raise ValueError(f"segment_epsilon must be in [1e-9, 0.5), got {segment_epsilon!r}")
    n_pts, n_faces = len(points), len(light.faces)
    unshadowed = np.zeros((n_pts, n_faces))
    shadowed = np.zeros((n_pts, n_faces))
    for f in range(n_faces):
        o, u, w, nf, poly2d = _face_frame(light, f)
        face_poly = shapely.Polygon(poly2d)
        poly3d = light.vertices[light.faces[f]]
        c = float(nf @ o)
        for lo in range(0, n_pts, chunk):
            sl = slice(lo, min(n_pts, lo + chunk))
            p, nrm = points[sl], normals[sl]
            m = len(p)
            f_face = lambert.form_factor(p, nrm, np.broadcast_to(poly3d, (m,) + poly3d.shape),
                                         np.full(m, len(poly3d)))
            h = p @ nf - c  # signed height of P above the face plane
            lit = np.abs(h) > 1e-12 * max(1.0, np.abs(p).max())
            shadows = np.full(m, shapely.Polygon(), dtype=object)
            p_uv = np.stack([(p - o) @ u, (p - o) @ w], axis=1)
            for verts, edges in occluder_fn(p):
                # Fixed polyhedra (M, 3): their plane coordinates are computed
                # once and broadcast; per-point rings (N, M, 3) row by row.
                rel = verts - o
                v_uv = np.broadcast_to(np.stack([rel @ u, rel @ w], axis=-1), (m,) + verts.shape[-2:-1] + (2,))
                s = np.broadcast_to(verts @ nf - c, (m, verts.shape[-2])) / np.where(lit, h, 1.0)[:, None]
                s = np.where(lit[:, None], s, -1.0)  # P in the face plane: no shadow
                shadows = shapely.union(shadows, _shadow_hulls(p_uv, v_uv, s, edges, segment_epsilon, convex_ring))
            f_vis = _visible_form_factor(p, nrm, face_poly, shadows, o, u, w)
            unshadowed[sl, f] = _sided(np.where(lit, f_face, 0.0), light.one_sided)
            shadowed[sl, f] = _sided(np.where(lit, f_vis, 0.0), light.one_sided)
    return unshadowed, np.minimum(shadowed, unshadowed)


def _totals(unshadowed, shadowed, per_face):
    if per_face:
        return unshadowed, shadowed
    return unshadowed.sum(axis=1), shadowed.sum(axis=1)


def _shadow_ratio(unshadowed, shadowed, light):
    wgt = light.power_weight[None, :]
    den = (unshadowed * wgt).sum(axis=1)
    num = (shadowed * wgt).sum(axis=1)
    return np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), 1.0)


# --------------------------------------------------------------------------
# Exact references


def exact_form_factor(points, normals, light: PolygonLight, occluders, segment_epsilon: float = 1e-4,
                      per_face: bool = False):
    """(unshadowed (N,), shadowed (N,)) radiance-free form factors, summed
    over the light's faces (each |F| for two-sided lights, max(F, 0) for
    one-sided ones); ``per_face=True`` returns (N, F) arrays instead.
    ``occluders``: list of (M_j, 3) vertex arrays of CONVEX polyhedra (the
    hull of each array is used). Points may lie on occluder surfaces."""
    points, normals = _check_points_normals(points, normals)
    light = _check_light(light)
    occ = _occluder_arrays(occluders)
    un, sh = _exact_per_face(points, normals, light, lambda p: occ, segment_epsilon)
    return _totals(un, sh, per_face)


def exact_shadow_factor(points, normals, light: PolygonLight, occluders, segment_epsilon: float = 1e-4):
    """Shadow factor (N,): sum_f w_f shadowed_f / sum_f w_f unshadowed_f with
    w_f = ``light.power_weight``; 1 where the point gets no light."""
    un, sh = exact_form_factor(points, normals, light, occluders, segment_epsilon, per_face=True)
    return _shadow_ratio(un, sh, light)


def _sphere_silhouettes(points, centers, radii, segments):
    """Per sphere: the silhouette circle seen from each point, as a ring of
    ``segments`` vertices (N, segments, 3), and its ring edges. The cone from
    P over this flat disc is the cone over the sphere."""
    k = np.arange(segments)
    edges = np.stack([k, (k + 1) % segments], axis=1)
    ang = 2.0 * np.pi * k / segments
    # Scale the ring so the polygon has the circle's area (the inscribed
    # polygon would be biased low by O(segments^-2)).
    grow = np.sqrt((2.0 * np.pi / segments) / np.sin(2.0 * np.pi / segments))
    out = []
    for c, r in zip(centers, radii):
        axis = c - points
        dist = np.linalg.norm(axis, axis=1)
        if np.any(dist <= r * (1.0 + 1e-9)):
            raise ValueError("points must lie outside every sphere")
        axis = axis / dist[:, None]
        centre = points + axis * (dist - r * r / dist)[:, None]
        rho = r * np.sqrt(dist * dist - r * r) / dist * grow
        helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        a = np.cross(axis, helper)
        a /= np.linalg.norm(a, axis=1)[:, None]
        b = np.cross(axis, a)
        ring = centre[:, None, :] + rho[:, None, None] * (
            np.cos(ang)[None, :, None] * a[:, None, :] + np.sin(ang)[None, :, None] * b[:, None, :])
        out.append((ring, edges))
    return out


def exact_shadow_factor_spheres(points, normals, light: PolygonLight, centers, radii, segments: int = 2048,
                                segment_epsilon: float = 1e-4, return_form_factors: bool = False):
    """Shadow factor (N,) of spheres (``centers`` (S, 3), ``radii`` (S,)),
    each shadow the silhouette conic sampled as a ``segments``-gon (error
    O(segments^-2)). Points must lie outside the spheres, and the spheres
    should not cross the light's planes. With ``return_form_factors`` also
    returns (unshadowed (N,), shadowed (N,)) form factors."""
    points, normals = _check_points_normals(points, normals)
    light = _check_light(light)
    centers = as_points("centers", centers)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    if radii.shape != (len(centers),) or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise ValueError(f"radii must be {len(centers)} finite positive numbers")
    if not (isinstance(segments, (int, np.integer)) and segments >= 8):
        raise ValueError(f"segments must be an integer >= 8, got {segments!r}")
    un, sh = _exact_per_face(points, normals, light,
                             lambda p: _sphere_silhouettes(p, centers, radii, int(segments)), segment_epsilon,
                             chunk=max(64, (1 << 21) // int(segments)), convex_ring=True)
    ratio = _shadow_ratio(un, sh, light)
    if return_form_factors:
        return ratio, un.sum(axis=1), sh.sum(axis=1)
    return ratio


# --------------------------------------------------------------------------
# Stratified supersampling


def _fan_triangles(light: PolygonLight):
    """Fan triangulation of every (convex) face: (T, 3, 3) and face ids (T,)."""
    tris, face_ids = [], []
    for f, idx in enumerate(light.faces):
        p = light.vertices[idx]
        for k in range(1, len(p) - 1):
            tris.append(np.stack([p[0], p[k], p[k + 1]]))
            face_ids.append(f)
    return np.array(tris), np.array(face_ids)


def stratified_estimate(points, normals, light: PolygonLight, visibility: Visibility, n_samples: int, seed: int = 0,
                        jitter: bool = True):
    """Stratified supersampling of the shadowed form factor.

    Each light face is fan-triangulated; each triangle gets about
    ``n_samples`` * (its share of the light's area) samples, rounded to a
    g x g grid of the unit square (g >= 1), mapped to the triangle by the
    area-preserving map (u, v) -> barycentric (1 - sqrt u, sqrt u (1 - v),
    sqrt u v) (Shirley 1992). ``jitter`` places each sample uniformly in its
    cell (random numbers keyed (seed, point index, face, 0, STRATIFIED,
    step)); ``jitter=False`` uses the cell centres: the paper's regular-grid
    baseline, which bands.

    Returns (shadowed form factor estimate (N,), shadow-factor estimate
    sum w V / sum w (N,) with w = power_weight x geometry term, 1 where the
    point gets no light, visibility tests per point (N,) int: samples below
    the point's horizon or behind a one-sided light carry no light and are
    not tested).
    """
    points, normals = _check_points_normals(points, normals)
    light = _check_light(light)
    if not isinstance(visibility, Visibility):
        raise ValueError(f"visibility must be a Visibility backend, got {type(visibility).__name__}")
    if not (isinstance(n_samples, (int, np.integer)) and n_samples >= 1):
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    n_pts = len(points)
    normals = normals / np.linalg.norm(normals, axis=1)[:, None]
    tris, face_ids = _fan_triangles(light)
    areas = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    grid = np.maximum(1, np.round(np.sqrt(n_samples * areas / areas.sum()))).astype(np.int64)

    # One row per sample: triangle, cell (i, j), and its step within its face.
    sample_tri = np.repeat(np.arange(len(tris)), grid * grid)
    local = np.concatenate([np.arange(g * g) for g in grid])
    g_of = grid[sample_tri]
    ci, cj = local // g_of, local % g_of
    face_of = face_ids[sample_tri]
    step = np.zeros(len(sample_tri), np.int64)
    for f in range(len(light.faces)):
        sel = face_of == f
        step[sel] = np.arange(sel.sum())

    weight = light.power_weight
    f_est = np.zeros(n_pts)
    num = np.zeros(n_pts)
    den = np.zeros(n_pts)
    tests = np.zeros(n_pts, np.int64)
    qid = np.arange(n_pts)
    batch = max(1, (1 << 20) // max(1, n_pts))
    for lo in range(0, len(sample_tri), batch):
        k = slice(lo, min(len(sample_tri), lo + batch))
        kk = np.arange(len(sample_tri))[k]
        if jitter:
            ju = uniform(seed, qid[:, None], face_of[kk][None], 0, int(Stream.STRATIFIED), 2 * step[kk][None])
            jv = uniform(seed, qid[:, None], face_of[kk][None], 0, int(Stream.STRATIFIED), 2 * step[kk][None] + 1)
        else:
            ju = jv = np.full((n_pts, len(kk)), 0.5)
        su = np.sqrt((ci[kk][None] + ju) / g_of[kk][None])
        v = (cj[kk][None] + jv) / g_of[kk][None]
        t = tris[sample_tri[kk]]  # (B, 3, 3)
        x = ((1.0 - su)[..., None] * t[None, :, 0] + (su * (1.0 - v))[..., None] * t[None, :, 1]
             + (su * v)[..., None] * t[None, :, 2])  # (N, B, 3)
        r = x - points[:, None, :]
        r2 = np.einsum("nbj,nbj->nb", r, r)
        cos_r = np.maximum(np.einsum("nbj,nj->nb", r, normals), 0.0)
        # Light normal dotted with (P - x): positive on the emitting side.
        cos_e = -np.einsum("nbj,bj->nb", r, light.normals[face_of[kk]])
        cos_e = np.maximum(cos_e, 0.0) if light.one_sided else np.abs(cos_e)
        g = cos_r * cos_e / (np.pi * np.maximum(r2, 1e-300) ** 2)
        g *= (areas[sample_tri[kk]] / (g_of[kk] * g_of[kk]))[None]
        need = g > 0.0  # only segments that carry light are tested
        vis = np.ones(g.shape, bool)
        rows, cols = np.nonzero(need)
        tests += need.sum(axis=1)
        if len(rows):
            vis[rows, cols] = ~visibility.occluded(points[rows], x[rows, cols])
        gv = g * vis
        f_est += gv.sum(axis=1)
        wb = weight[face_of[kk]][None]
        num += (gv * wb).sum(axis=1)
        den += (g * wb).sum(axis=1)
    ratio = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), 1.0)
    return f_est, ratio, tests
