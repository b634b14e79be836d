"""Adaptive source subdivision and out-of-class repair (issues 6 and 7; beyond the paper's Sections 3-4).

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
      the centroid of each predicted piece covering at least 10 % of its
      triangle and at three points spread towards its corners (the minority
      polygon(s); for the rest of the triangle its centroid and the points
      halfway to the triangle's corners outside the minority), and one test
      at the centroid of a fully occluded C000 triangle. A test that disagrees with the
      prediction means more visibility changes than the configuration
      allows (e.g. more than two along an edge, a hole, a thin occluder).
      The 1-D finders report at most two changes per edge, so these tests
      are how extra changes are detected;
    - the C000 blind spot: a C000 triangle seen fully lit whose frustum
      meets an occluder box (``occluder_bounds``) may hide an occluder
      wholly inside it: it is subdivided (children whose frusta meet no box
      are then exactly lit).

At ``max_depth`` a face whose validation still fails falls back to jittered
stratified sampling of that child (``FALLBACK_GRID``^2 samples per fan
triangle, ratio estimator against its exact unshadowed form factor, random
numbers ``Stream.STRATIFIED`` keyed by the query id). Subdivided pairs are
flagged ``SUBDIVIDED``, fallen-back ones ``FALLBACK``.

With ``occluder_bounds`` given, a (point, face) pair whose frustum meets no
occluder box is fully lit: shadowed = unshadowed with zero visibility tests.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import rng
from .configurations import CONFIG_MASK, FALLBACK, FULLY_OCCLUDED, MF_USED, SUBDIVIDED, Config
from .lambert import form_factor
from .light import PolygonLight
from .polygon_source import light_domains, light_layout

FALLBACK_GRID = 4  # jittered g x g samples per fan triangle of a fallen-back child
MIN_PIECE_SHARE = 0.1  # validate only pieces covering >= 10 % of their triangle
VALIDATION_SPREAD = 0.6  # extra validation points: this far from a piece's centroid towards a corner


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
    side = np.stack([(points - X[f[0]]) @ light.normals[fi] for fi, f in enumerate(light.faces)], axis=1)
    above = np.stack([((X[f] @ normals.T).T - np.einsum("ij,ij->i", points, normals)[:, None] > 0.0).any(axis=1)
                      for f in light.faces], axis=1)
    facing = side > 0.0 if light.one_sided else side != 0.0
    active = above & facing
    sign = np.where(side > 0.0, 1.0, -1.0)
    un = np.zeros((n, n_faces))
    for fi, f in enumerate(light.faces):
        r = np.flatnonzero(active[:, fi])
        if r.size:
            poly = np.broadcast_to(X[f], (r.size, len(f), 3))
            un[r, fi] = sign[r, fi] * form_factor(points[r], normals[r], poly, np.full(r.size, len(f)))
    return active, sign, np.maximum(un, 0.0)


def _fan_area_centroid(poly, counts, nrm):
    """Signed area (along ``nrm``) and centroid of padded polygons (P, K, 3)."""
    k = poly.shape[1]
    v0 = poly[:, :1]
    a = poly[:, 1:k - 1] - v0
    b = poly[:, 2:k] - v0
    real = (np.arange(1, k - 1)[None, :] + 1) < counts[:, None]
    ar = 0.5 * np.einsum("pkj,pj->pk", np.cross(a, b), nrm) * real
    cen = (v0 + poly[:, 1:k - 1] + poly[:, 2:k]) / 3.0
    area = ar.sum(axis=1)
    c = np.einsum("pk,pkj->pj", ar, cen) / np.where(np.abs(area) > 0, area, 1.0)[:, None]
    return area, c


def _inside_convex(poly, counts, nrm, x):
    """Is x (P, 3) inside the (padded, planar, convex) polygon (P, K, 3)?"""
    nxt = np.roll(poly, -1, axis=1)
    k = poly.shape[1]
    # Edge from the last real vertex wraps to vertex 0: padding repeats the last one.
    c = np.einsum("pkj,pj->pk", np.cross(nxt - poly, x[:, None, :] - poly), nrm)
    return (counts >= 3) & (np.all(c >= 0.0, axis=1) | np.all(c <= 0.0, axis=1))


def _validate_pairs(ld, points, visibility):
    """Section 3's prediction checked at its surest points: (bad (P,) bool, tests (P,))."""
    dom = ld.domains
    p = len(ld.pair_point)
    tri = dom.triangles
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a_tri = 0.5 * np.linalg.norm(nrm, axis=1)
    nrm_u = nrm / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
    c_tri = tri.mean(axis=1)
    targets, owner, expect = [], [], []
    base = dom.config & CONFIG_MASK
    # Fully occluded C000: the centroid should be occluded too.
    occ = np.flatnonzero((base == Config.C000) & ~dom.base_visible)
    targets.append(c_tri[occ]); owner.append(occ); expect.append(np.zeros(occ.size, bool))
    rest_area = a_tri.copy()
    rest_moment = a_tri[:, None] * c_tri
    any_min = np.zeros(p, bool)
    inside_any = np.zeros(p, bool)
    cents = []
    for slot in range(2):
        cnt = dom.minority_counts[:, slot]
        has = cnt >= 3
        area, cen = _fan_area_centroid(dom.minority[:, slot], np.maximum(cnt, 1), nrm_u)
        area = np.abs(np.where(has, area, 0.0))
        rest_area = rest_area - area
        rest_moment = rest_moment - area[:, None] * cen
        any_min |= has
        cents.append((has, area, cen))
        sel = np.flatnonzero(has & (area >= MIN_PIECE_SHARE * a_tri))
        targets.append(cen[sel]); owner.append(sel); expect.append(dom.minority_visible[sel])
        # Three more points spread over the piece (towards three of its
        # corners), so a piece straddling several thin occluders is caught.
        for j in range(3):
            corner = dom.minority[sel, slot][np.arange(sel.size), (j * cnt[sel]) // 3]
            targets.append(cen[sel] + VALIDATION_SPREAD * (corner - cen[sel]))
            owner.append(sel); expect.append(dom.minority_visible[sel])
    c_rest = rest_moment / np.maximum(rest_area, 1e-300)[:, None]
    for slot in range(2):
        inside_any |= _inside_convex(dom.minority[:, slot], dom.minority_counts[:, slot], nrm_u, c_rest)
    sel = np.flatnonzero(any_min & (rest_area >= MIN_PIECE_SHARE * a_tri) & ~inside_any)
    targets.append(c_rest[sel]); owner.append(sel); expect.append(dom.base_visible[sel])
    # And halfway from the rest's centroid to each triangle corner outside
    # every minority piece.
    for k in range(3):
        x = 0.5 * (c_rest + tri[:, k])
        out = any_min & (rest_area >= MIN_PIECE_SHARE * a_tri)
        for slot in range(2):
            out &= ~_inside_convex(dom.minority[:, slot], dom.minority_counts[:, slot], nrm_u, x)
        sel = np.flatnonzero(out)
        targets.append(x[sel]); owner.append(sel); expect.append(dom.base_visible[sel])
    owner = np.concatenate(owner)
    bad = np.zeros(p, bool)
    tests = np.zeros(p, np.int64)
    if owner.size:
        pp = ld.pair_point[owner]
        seen = ~visibility.occluded(points[pp], np.concatenate(targets))
        np.logical_or.at(bad, owner, seen != np.concatenate(expect))
        np.add.at(tests, owner, 1)
    return bad, tests


def _fallback(points, normals, light, faces_of, visibility, query, seed):
    """Jittered stratified visible fraction of face ``faces_of[i]`` at point i:
    (ratio (M,), tests (M,)). Samples per fan triangle: FALLBACK_GRID^2."""
    g = FALLBACK_GRID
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
    for t in range(1, k_max - 1):
        ok = t + 1 < kf[faces_of]
        a, b, c = P[:, 0], P[:, t], P[:, t + 1]
        step = (t - 1) * g * g + cell
        ju = rng.uniform(seed, query[:, None], faces_of[:, None], 0, int(rng.Stream.STRATIFIED), 2 * step[None])
        jv = rng.uniform(seed, query[:, None], faces_of[:, None], 0, int(rng.Stream.STRATIFIED), 2 * step[None] + 1)
        su = np.sqrt((ci[None] + ju) / g)
        v = (cj[None] + jv) / g
        x = ((1 - su)[..., None] * a[:, None] + (su * (1 - v))[..., None] * b[:, None] + (su * v)[..., None] * c[:, None])
        r = x - points[:, None]
        r2 = np.einsum("mbj,mbj->mb", r, r)
        cos_r = np.maximum(np.einsum("mbj,mj->mb", r, normals), 0.0)
        cos_e = np.abs(np.einsum("mbj,mj->mb", r, light.normals[faces_of]))
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        w = cos_r * cos_e / np.maximum(r2, 1e-300) ** 2 * (area * ok)[:, None]
        need = w > 0
        vis = np.ones(w.shape, bool)
        rr, cc = np.nonzero(need)
        if rr.size:
            vis[rr, cc] = ~visibility.occluded(points[rr], x[rr, cc])
        tests += need.sum(axis=1)
        num += (w * vis).sum(axis=1)
        den += w.sum(axis=1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0), tests


def shade_faces(points, normals, light, visibility, settings, query, prev, *, total=None, depth: int = 0,
                bounds=None, minimum_finding: bool = True) -> FaceShading:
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
    if bounds is not None:
        for fi, f in enumerate(light.faces):
            r = np.flatnonzero(active[:, fi])
            if r.size:
                run[r, fi] = bounds.frustum_maybe(points[r], light.vertices[f])
        counts["bounds_lit"] = int(np.count_nonzero(active & ~run))
    sh = np.where(active & ~run, un, 0.0)
    if not run.any():
        return FaceShading(un, sh, tests, flags, None, counts)
    ld = light_domains(light, light_layout(light), visibility, points, run, query, prev, settings,
                       use_minimum_finding=minimum_finding)
    tests += ld.tests
    dom = ld.domains
    f_pair = dom.form_factor(points[ld.pair_point], normals[ld.pair_point]) * sign[ld.pair_point, ld.pair_face]
    np.add.at(sh, (ld.pair_point, ld.pair_face), f_pair)
    sh = np.clip(sh, 0.0, un)
    if settings.max_depth <= 0:
        return FaceShading(un, sh, tests, flags, ld, counts)

    # --- Triggers per (point, triangle) pair, then per (point, face).
    base = dom.config & CONFIG_MASK
    disc = (base != Config.C000) | ((dom.config & MF_USED) != 0)
    bad, v_tests = _validate_pairs(ld, points, visibility)
    np.add.at(tests, ld.pair_point, v_tests)
    blind = np.zeros(len(base), bool)
    if bounds is not None:
        lit = np.flatnonzero((base == Config.C000) & dom.base_visible)
        if lit.size:
            blind[lit] = bounds.frustum_maybe(points[ld.pair_point[lit]], dom.triangles[lit])
    key = (ld.pair_point, ld.pair_face)
    f_bad = np.zeros((n, n_faces), bool)
    f_disc = np.zeros((n, n_faces), bool)
    f_blind = np.zeros((n, n_faces), bool)
    np.logical_or.at(f_bad, key, bad)
    np.logical_or.at(f_disc, key, disc)
    np.logical_or.at(f_blind, key, blind)
    refine = f_bad | f_blind
    if settings.subdivision_tolerance > 0.0:
        share = un / np.where(total > 0, total, 1.0)[:, None]
        refine |= f_disc & (share > settings.subdivision_tolerance)
    refine &= run

    for fi in range(n_faces):
        if depth < settings.max_depth:
            sel = np.flatnonzero(refine[:, fi])
            if not sel.size:
                continue
            sub_settings = settings.with_(seed=_child_seed(settings.seed, depth, fi))
            sub = shade_faces(points[sel], normals[sel], child_light(light, fi), visibility, sub_settings,
                              query[sel], _restrict_prev(prev, sel), total=total[sel], depth=depth + 1,
                              bounds=bounds, minimum_finding=minimum_finding)
            sh[sel, fi] = np.clip(sub.shadowed.sum(axis=1), 0.0, un[sel, fi])
            tests[sel] += sub.tests
            flags[sel] |= np.uint8(SUBDIVIDED) | sub.flags
            counts["subdivided"] += int(sel.size) + sub.counts["subdivided"]
            counts["fallback"] += sub.counts["fallback"]
            counts["bounds_lit"] += sub.counts["bounds_lit"]
        else:
            sel = np.flatnonzero(f_bad[:, fi] & run[:, fi])
            if not sel.size:
                continue
            seed = _child_seed(settings.seed, depth, 1000 + fi)
            ratio, f_tests = _fallback(points[sel], normals[sel], light, np.full(sel.size, fi), visibility,
                                       query[sel], seed)
            sh[sel, fi] = un[sel, fi] * ratio
            tests[sel] += f_tests
            flags[sel] |= np.uint8(FALLBACK)
            counts["fallback"] += int(sel.size)
    return FaceShading(un, sh, tests, flags, ld, counts)
