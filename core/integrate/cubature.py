"""Symmetric triangle cubature rules, and the form factor by cubature.

Paper Section "Integration of the visible polygon": when the emitter is not
uniform (textured emission) or the receiver not Lambertian, the visible
sub-triangles are integrated with a low-degree symmetric rule instead of
Lambert's formula. Rules (barycentric points, weights summing to 1):

- degree 1: the centroid;
- degree 2: Strang & Fix's 3-point interior rule (Strang & Fix, "An Analysis
  of the Finite Element Method", 1973, Table 4.1);
- degree 3: Strang & Fix's 6-point rule with positive weights (same table);
- degree 4: Dunavant's 6-point rule (Dunavant, "High degree efficient
  symmetrical Gaussian quadrature rules for the triangle", IJNME 21, 1985);
- degree 5: Dunavant's 7-point rule (closed form, Radon 1948).

All weights are positive and all points interior, so a rule never samples an
edge of the triangle (where a visible polygon's vertices lie).
"""
from __future__ import annotations

import math

import numpy as np

SUPPORTED_DEGREES = (1, 2, 3, 4, 5)
CUBATURE_BLOCK = 1 << 16  # fan triangles per block in domain_emission_mean


def _orbit3(a: float) -> np.ndarray:
    """The 3 permutations of barycentric (a, a, 1-2a)."""
    b = 1.0 - 2.0 * a
    return np.array([[b, a, a], [a, b, a], [a, a, b]])


def _orbit6(a: float, b: float) -> np.ndarray:
    """The 6 permutations of barycentric (a, b, 1-a-b)."""
    c = 1.0 - a - b
    return np.array([[a, b, c], [a, c, b], [b, a, c], [b, c, a], [c, a, b], [c, b, a]])


def _build_rules():
    rules = {1: (np.array([[1.0, 1.0, 1.0]]) / 3.0, np.array([1.0]))}
    rules[2] = (_orbit3(1.0 / 6.0), np.full(3, 1.0 / 3.0))
    rules[3] = (_orbit6(0.659027622374092, 0.231933368553031), np.full(6, 1.0 / 6.0))
    rules[4] = (
        np.vstack([_orbit3(0.445948490915965), _orbit3(0.091576213509771)]),
        np.concatenate([np.full(3, 0.223381589678011), np.full(3, 0.109951743655322)]),
    )
    s15 = math.sqrt(15.0)
    rules[5] = (
        np.vstack([np.array([[1.0, 1.0, 1.0]]) / 3.0, _orbit3((6.0 - s15) / 21.0), _orbit3((6.0 + s15) / 21.0)]),
        np.concatenate([[9.0 / 40.0], np.full(3, (155.0 - s15) / 1200.0), np.full(3, (155.0 + s15) / 1200.0)]),
    )
    for bary, w in rules.values():
        # Tabulated digits: renormalise so the barycentrics and weights sum
        # to one to machine precision.
        bary /= bary.sum(axis=1, keepdims=True)
        w /= w.sum()
        bary.setflags(write=False)
        w.setflags(write=False)
    return rules


_RULES = _build_rules()


def triangle_rule(degree: int):
    """(barycentric points (Q, 3), weights (Q,) summing to 1) of a rule that
    integrates polynomials of total degree <= ``degree`` exactly."""
    if degree not in _RULES:
        raise ValueError(f"no triangle rule of degree {degree!r}; supported degrees are {SUPPORTED_DEGREES}")
    return _RULES[degree]


def _check_triangles(triangles) -> np.ndarray:
    triangles = np.asarray(triangles, dtype=np.float64)
    if triangles.ndim != 3 or triangles.shape[1:] != (3, 3):
        raise ValueError(f"triangles must be an (N, 3, 3) array, got shape {triangles.shape}")
    if not np.all(np.isfinite(triangles)):
        raise ValueError("triangles contain NaN or infinite coordinates")
    return triangles


def quadrature_points(triangles, degree: int):
    """World-space points (N, Q, 3) and weights (Q,) of the rule on each triangle."""
    triangles = _check_triangles(triangles)
    bary, w = triangle_rule(degree)
    return np.einsum("qk,nkj->nqj", bary, triangles), w


def triangle_areas(triangles) -> np.ndarray:
    triangles = _check_triangles(triangles)
    return 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1)


def integrate_over_triangles(f, triangles, degree: int) -> np.ndarray:
    """Integral of ``f`` over each triangle: area * sum_q w_q f(x_q).

    ``f`` maps world points (N, Q, 3) to values (N, Q) (or (N, Q, C) for
    C channels, giving (N, C)).
    """
    pts, w = quadrature_points(triangles, degree)
    values = np.asarray(f(pts), dtype=np.float64)
    if values.shape[:2] != pts.shape[:2]:
        raise ValueError(f"f must return values of shape (N, Q[, C]) = {pts.shape[:2]}, got {values.shape}")
    return triangle_areas(triangles).reshape((-1,) + (1,) * (values.ndim - 2)) * np.einsum("nq...,q->n...", values, w)


def form_factor_cubature(points, normals, triangles, degree: int, emitter_normals=None, emission=None) -> np.ndarray:
    """Point-to-triangle form factor by cubature, (N,) (or (N, C)).

    Integrates cos(theta_r) cos(theta_e) / (pi r^2) over each triangle, times
    ``emission(light points (N, Q, 3)) -> (N, Q[, C])`` if given. The receiver
    cosine is clamped at 0 (P's upper hemisphere only, as Lambert's formula
    after clipping). The emitter cosine is SIGNED, n_e . (P - x) / r, with
    n_e = ``emitter_normals`` ((N, 3) or (3,), normalised here) or, by
    default, the triangle's own normal (v1-v0) x (v2-v0): so the result has
    the sign convention of ``lambert.form_factor`` (positive when the
    triangle is counter-clockwise seen from P). Accurate only when P is not
    close to the triangle relative to its size; subdivide otherwise.
    """
    triangles = _check_triangles(triangles)
    n_tri = len(triangles)
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.shape != (n_tri, 3) or normals.shape != (n_tri, 3):
        raise ValueError(f"points and normals must be ({n_tri}, 3) like triangles, "
                         f"got {points.shape} and {normals.shape}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise ValueError("points or normals contain NaN or infinite values")
    if emitter_normals is None:
        emitter_normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    emitter_normals = np.broadcast_to(np.asarray(emitter_normals, dtype=np.float64), (n_tri, 3))
    n_len = np.linalg.norm(normals, axis=1)
    e_len = np.linalg.norm(emitter_normals, axis=1)
    if np.any(n_len == 0.0) or np.any(e_len == 0.0) or not np.all(np.isfinite(e_len)):
        raise ValueError("normals and emitter normals must be finite and non-zero (degenerate triangle?)")
    n = normals / n_len[:, None]
    ne = emitter_normals / e_len[:, None]

    def integrand(x):
        r = points[:, None, :] - x  # light point -> receiver
        r2 = np.einsum("nqj,nqj->nq", r, r)
        cos_r = np.maximum(-np.einsum("nqj,nj->nq", r, n), 0.0)
        cos_e = np.einsum("nqj,nj->nq", r, ne)
        # cos_r cos_e / (pi r^2) with both cosines unnormalised: / r^4.
        g = cos_r * cos_e / (np.pi * np.maximum(r2, 1e-300) ** 2)
        if emission is None:
            return g
        e = np.asarray(emission(x), dtype=np.float64)
        if e.shape[:2] != g.shape:
            raise ValueError(f"emission must return shape (N, Q[, C]) = {g.shape}, got {e.shape}")
        return g.reshape(g.shape + (1,) * (e.ndim - 2)) * e

    return integrate_over_triangles(integrand, triangles, degree)


def _fan(polygons, counts):
    """Fan triangles (P, K-2, 3, 3) of padded polygons (P, K, 3) from their
    first vertex, and the mask of the real ones. The oriented fan of ANY
    closed polygon (non-convex, or traversed clockwise) sums to its winding
    number function, so signed integrals over the fan are the polygon's."""
    k = polygons.shape[1]
    j = np.arange(1, max(k - 1, 1))
    tri = np.stack([np.broadcast_to(polygons[:, :1], (len(polygons), j.size, 3)),
                    polygons[:, j], polygons[:, np.minimum(j + 1, k - 1)]], axis=2)
    return tri, (j[None, :] + 1) < counts[:, None]


def _signed_geometry(points, normals, triangles, degree):
    """Per triangle and rule point: world points x (M, Q, 3) and the signed
    form-factor weights (M, Q) whose sum is the triangle's form factor by
    the rule, cos_r+ cos_e / (pi r^2) dA with the emitter cosine taken
    against the triangle's own orientation (so a triangle counter-clockwise
    seen from its point counts positive, as in ``lambert.form_factor``).
    The vector area replaces area x normal, so degenerate (padding)
    triangles weigh exactly zero instead of failing."""
    bary, w = triangle_rule(degree)
    x = np.einsum("qk,mkj->mqj", bary, triangles)
    area_vec = 0.5 * np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    r = points[:, None, :] - x  # light point -> receiver
    r2 = np.maximum(np.einsum("mqj,mqj->mq", r, r), 1e-300)
    cos_r = np.maximum(-np.einsum("mqj,mj->mq", r, normals), 0.0)
    cos_e = np.einsum("mqj,mj->mq", r, area_vec)
    return x, w[None, :] * cos_r * cos_e / (np.pi * r2 * r2)


def _split4(tri, rows):
    """Each triangle (M, 3, 3) into its 4 midpoint children (same orientation)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    kids = np.stack([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], axis=1)
    return kids.reshape(-1, 3, 3), np.repeat(rows, 4)


def domain_emission_mean(points, normals, pieces, emission, degree: int = 3, levels=0,
                         footprint: bool = False, target_area=None) -> np.ndarray:
    """Form-factor-weighted mean emission over signed polygonal domains (paper
    Section 4's cubature path, for emitters whose radiance varies over the
    surface): (N, C) = sum_pieces sign * int E g / sum_pieces sign * int g,
    with g the point-to-area form-factor kernel, each piece integrated with
    the degree-``degree`` rule on its fan triangles.

    ``points``, ``normals`` (N, 3) (normals unit length); ``pieces`` a list of
    (owner (M,) point index, polygons (M, K, 3), counts (M,), sign (M,));
    ``emission(owner (R,), x (R, Q, 3)) -> (R, Q, C)``; ``levels`` midpoint
    splits of every fan triangle first (for emission with kinks, e.g. a
    spot's cone edge, where a single rule on a sliver is coarse), one number
    or one per point (N,) (a textured face's own detail); with ``footprint``
    the emission is called as ``emission(owner, x, triangles (R, 3, 3),
    weights (Q,))``, each row's sub-triangle and the rule's weights, for
    prefiltered texture lookups. ``target_area`` (N,), with ``levels`` the
    most splits: each fan triangle is split until its sub-triangles are no
    larger (a small piece of a face needs fewer splits than the whole face
    for sub-triangles of the same size). Rows whose weights sum
    to zero (nothing visible) get NaN: the caller multiplies by a zero form
    factor there. Used as a RATIO against Lambert's exact form factor of the
    same domain, so the rule's error in the geometry term cancels to first
    order and a uniform emitter gets its radiance back exactly."""
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    n = len(points)
    num, den = None, np.zeros(n)
    per_point = np.ndim(levels) > 0
    if per_point:
        levels = np.asarray(levels, dtype=np.int64)
        if levels.shape != (n,) or np.any(levels < 0):
            raise ValueError(f"levels must be a non-negative integer or one per point ({n},)")
    for owner, polys, counts, sign in pieces:
        owner = np.asarray(owner, dtype=np.int64)
        polys = np.asarray(polys, dtype=np.float64)
        counts = np.asarray(counts, dtype=np.int64)
        sign = np.broadcast_to(np.asarray(sign, dtype=np.float64), owner.shape)
        if per_point:
            groups = [(int(lv), np.flatnonzero(levels[owner] == lv)) for lv in np.unique(levels[owner])]
        else:
            groups = [(int(levels), None)]
        for lv, sel in groups:
            if sel is None:
                g_owner, g_polys, g_counts, g_sign = owner, polys, counts, sign
            else:
                g_owner, g_polys, g_counts, g_sign = owner[sel], polys[sel], counts[sel], sign[sel]
            num = _accumulate(points, normals, g_owner, g_polys, g_counts, g_sign, emission, degree, lv,
                              footprint, num, den, target_area)
    if num is None:
        return np.full((n, 1), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den[:, None] != 0.0, num / np.where(den != 0.0, den, 1.0)[:, None], np.nan)


def _accumulate(points, normals, owner, polys, counts, sign, emission, degree, levels, footprint, num, den,
                target_area=None):
    """Add one piece list's (all at ``levels`` splits, or with
    ``target_area`` at most that many) numerators and denominators into
    num (N, C) (made on first use, returned) and den (N,)."""
    n = len(points)
    # Blocks of pieces bound the rule-point arrays' memory.
    per_piece = max(polys.shape[1] - 2, 1) * 4 ** levels
    block = max(1, CUBATURE_BLOCK // per_piece)
    for b0 in range(0, owner.size, block):
        sl = slice(b0, b0 + block)
        tri, real = _fan(polys[sl], counts[sl])
        m, t = real.shape
        rows = np.repeat(np.arange(m), t)[real.ravel()]
        tri = tri.reshape(-1, 3, 3)[real.ravel()]
        if target_area is None:
            for _ in range(levels):
                tri, rows = _split4(tri, rows)
        else:
            area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
            ratio = area / np.maximum(target_area[owner[sl][rows]], 1e-300)
            want = np.clip(np.ceil(0.5 * np.log2(np.maximum(ratio, 1.0)) - 1e-9), 0, levels).astype(np.int64)
            parts_t, parts_r, parts_src = [], [], []
            for lv in np.unique(want):
                t_, r_ = tri[want == lv], rows[want == lv]
                for _ in range(int(lv)):
                    t_, r_ = _split4(t_, r_)
                parts_t.append(t_)
                parts_r.append(r_)
                parts_src.append(np.repeat(np.flatnonzero(want == lv), 4 ** int(lv)))
            # Back in fan-triangle order (children stay after their parent's
            # earlier siblings): each point's sum then runs in the same order
            # wherever the block boundaries fall, so chunking keeps the bytes.
            order = np.argsort(np.concatenate(parts_src), kind="stable")
            tri, rows = np.concatenate(parts_t)[order], np.concatenate(parts_r)[order]
        pt = owner[sl][rows]
        x, g = _signed_geometry(points[pt], normals[pt], tri, degree)
        g = g * sign[sl][rows][:, None]
        if footprint:
            e = np.asarray(emission(pt, x, tri, triangle_rule(degree)[1]), dtype=np.float64)
        else:
            e = np.asarray(emission(pt, x), dtype=np.float64)
        if e.ndim == 2:
            e = e[:, :, None]
        if num is None:
            num = np.zeros((n, e.shape[2]))
        np.add.at(num, pt, np.einsum("rq,rqc->rc", g, e))
        np.add.at(den, pt, g.sum(axis=1))
    return num


def visible_domain_pieces(domains, owner):
    """The signed pieces of ``triangle_source.TriangleDomains`` (base
    triangles counted +1 where ``base_visible``; minority polygons with
    +1 / -1 by ``minority_visible``) in ``domain_emission_mean``'s format;
    ``owner`` (P,) the point of each pair."""
    owner = np.asarray(owner, dtype=np.int64)
    b = np.flatnonzero(domains.base_visible)
    pieces = [(owner[b], domains.triangles[b], np.full(b.size, 3), np.ones(b.size))]
    sign = np.where(domains.minority_visible, 1.0, -1.0)
    for slot in range(domains.minority_counts.shape[1]):
        r = np.flatnonzero(domains.minority_counts[:, slot] >= 3)
        pieces.append((owner[r], domains.minority[r, slot], domains.minority_counts[r, slot], sign[r]))
    return pieces
