"""The visible domain of a triangular source, over batches of (point, triangle) pairs (paper Section 3).

Input per pair: the triangle (v0, v1, v2) oriented like its light face, the
visibility at its vertices, and the discontinuities its three edges carry
(from RSB/TDF, Section 2, found once per light edge by ``polygon_source``).
Output: the pair's configuration code, and its visible domain as

    visible = [base_visible] * triangle  +  sign * (minority_0 + minority_1)

where the minority polygons (``configurations.assemble_minority``) hold the
part of the triangle whose visibility is the opposite of the majority
vertices', sign = +1 when that part is visible and -1 when it is occluded.
Because Lambert's formula is a contour integral (and clipping to the
horizon distributes over the sum), integrating the pieces and adding them
with these signs is exact for the polygon the algorithm built.

Per configuration (Section 3.1-3.3):
- C000: fully visible or fully occluded from the vertices (no minority);
- C112, C222: minority = the odd vertex plus all discontinuities in boundary
  order, i.e. each crossing joined to its neighbour along the occluder;
- C011, C022: as above plus the Minimum Finding point d(m) between d1 and d2
  when MF accepts it (Section 3.3, ``minimum_finding``);
- C002: m = midpoint(d0, d1), RSB on m -> v2 gives d2, and the triangle
  splits into the two C011 triangles (m, v2, v0) and (m, v1, v2), each with
  odd vertex m and its own MF; hence two minority slots per pair.

Random-number keys (edge argument of ``rng.uniform``, with the pair's
query and face): ``KEY_SPLIT + tri_key`` for the C002 split RSB,
``KEY_MF + 2 * tri_key + half`` for MF (half = 0 for an unsplit triangle,
0/1 for the halves of a split C002); MF's k-th D(f) evaluation seeds its RSB
with salt k (``minimum_finding``), its random mid-point uses Stream.MF_MID.

Pieces are stored with a fixed capacity: ``minority`` (P, 2, K, 3) with
``minority_counts`` (P, 2) (slot 1 is used only by split C002 pairs), plus
the per-pair flags ``base_visible`` / ``minority_visible``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..finders.minimum_finding import minimum_finding
from ..finders.rsb import rsb
from ..finders.segment_probe import SegmentProbe
from ..vec3 import cross, dot, gather, norm, take_slots
from .configurations import FULLY_OCCLUDED, MF_USED, MINORITY_CAPACITY, Config, assemble_minority, classify
from .outline_refinement import refine_outline

KEY_SPLIT = 1 << 40
KEY_MF = 1 << 41
KEY_REFINE = 1 << 39  # times 64 plus level and chord slot: stays below 2**46


@dataclass
class TriangleDomains:
    config: np.ndarray  # (P,) uint8 code with flags
    base_visible: np.ndarray  # (P,) bool: the whole triangle counts +1
    minority: np.ndarray  # (P, 2, K, 3) minority polygons (padded with the last vertex)
    minority_counts: np.ndarray  # (P, 2) vertex counts, 0 = no polygon
    minority_visible: np.ndarray  # (P,) bool: minority counts +1 (else -1)
    triangles: np.ndarray  # (P, 3, 3) the input triangles
    tests: np.ndarray  # (P,) int64 tests spent here (C002 split + MF)
    mf_accepted: np.ndarray  # (P,) bool

    def form_factor(self, points, normals) -> np.ndarray:
        """Signed visible form factor per pair (positive for a triangle
        counter-clockwise seen from its point), from ``lambert.form_factor``."""
        from ..integrate.lambert import form_factor

        points = np.asarray(points, dtype=np.float64)
        normals = np.asarray(normals, dtype=np.float64)
        p = len(points)
        f = np.zeros(p)
        b = np.flatnonzero(self.base_visible)
        if b.size:
            f[b] += form_factor(gather(points, b), gather(normals, b), gather(self.triangles, b), np.full(b.size, 3))
        sign = np.where(self.minority_visible, 1.0, -1.0)
        for slot in range(2):
            r = np.flatnonzero(self.minority_counts[:, slot] >= 3)
            if r.size:
                f[r] += sign[r] * form_factor(gather(points, r), gather(normals, r), gather(self.minority[:, slot], r),
                                              self.minority_counts[r, slot])
        return f

    def visible_area(self, normal=None) -> np.ndarray:
        """Signed area of the visible domain per pair (for tests and
        diagnostics), measured against ``normal`` (P, 3) or (3,) (default:
        each pair's own triangle normal, so the triangle counts +1 and a
        minority polygon traversed against it counts negative)."""
        tri = self.triangles
        if normal is None:
            normal = cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal = np.broadcast_to(np.asarray(normal, dtype=np.float64), tri.shape[:1] + (3,))
        unit = normal / np.maximum(norm(normal), 1e-300)[:, None]
        area = np.where(self.base_visible, _polygon_area(tri, np.full(len(tri), 3), unit), 0.0)
        sign = np.where(self.minority_visible, 1.0, -1.0)
        for slot in range(2):
            area = area + sign * _polygon_area(self.minority[:, slot], self.minority_counts[:, slot], unit)
        return area


def _polygon_area(polys, counts, unit_normal):
    """Signed area of planar polygons (P, K, 3) with ``counts`` real
    vertices: half the Newell vector projected on ``unit_normal`` (P, 3), so
    a polygon traversed clockwise about the normal is negative (the sign
    Lambert's contour integral gives it too)."""
    k = polys.shape[1]
    nxt = np.where(np.arange(k)[None, :] + 1 < counts[:, None], np.arange(k)[None, :] + 1, 0)
    real = np.arange(k)[None, :] < counts[:, None]
    q = np.where(real[:, :, None], polys, 0.0)
    q1 = take_slots(q, nxt)
    newell = np.where(real[:, :, None], cross(q, q1), 0.0).sum(axis=1)
    return np.where(counts >= 3, 0.5 * dot(newell, unit_normal), 0.0)


def _rotate(a, shift):
    """Relabel per-vertex / per-edge arrays (P, 3, ...) by the rotation ``shift``."""
    return take_slots(a, (np.arange(3)[None, :] + shift[:, None]) % 3)


def triangle_domains(visibility, points, verts, vis, edge_counts, edge_points, query, face, tri_key,
                     settings, use_minimum_finding: bool = True) -> TriangleDomains:
    """Section 3 over P pairs.

    ``points`` (P, 3); ``verts`` (P, 3, 3); ``vis`` (P, 3) bool; edge
    arrays for e01, e12, e20 in the triangle's own orientation:
    ``edge_counts`` (P, 3) in {0, 1, 2} and ``edge_points`` (P, 3, 2, 3)
    world positions ordered from v_k to v_k+1 (NaN beyond the count);
    ``query``, ``face``, ``tri_key`` (P,) random-number keys.
    """
    points = np.asarray(points, dtype=np.float64)
    verts = np.asarray(verts, dtype=np.float64)
    vis = np.asarray(vis, dtype=bool)
    edge_counts = np.asarray(edge_counts, dtype=np.int64)
    edge_points = np.asarray(edge_points, dtype=np.float64)
    p = len(points)
    query = np.broadcast_to(np.asarray(query, dtype=np.int64), (p,))
    face = np.broadcast_to(np.asarray(face, dtype=np.int64), (p,))
    tri_key = np.broadcast_to(np.asarray(tri_key, dtype=np.int64), (p,))
    even = (edge_counts % 2 == 0)
    ends_equal = vis == np.roll(vis, -1, axis=1)
    if np.any(even != ends_equal) or np.any((edge_counts < 0) | (edge_counts > 2)):
        raise ValueError("edge discontinuity counts do not match the vertex visibilities")
    config, shift = classify(vis, edge_counts)
    rv, rvis = _rotate(verts, shift), _rotate(vis, shift)
    rc, rp = _rotate(edge_counts, shift), _rotate(edge_points, shift)
    majority = rvis[:, 1]  # after relabelling v1 is never the odd vertex
    tests = np.zeros(p, dtype=np.int64)

    # --- C002: split along m -> v2 into two C011 triangles with odd vertex m.
    split = np.flatnonzero(config == Config.C002)
    whole = np.flatnonzero(config != Config.C002)
    m = 0.5 * (rp[split, 0, 0] + rp[split, 0, 1])
    v0s, v1s, v2s = rv[split, 0], rv[split, 1], rv[split, 2]
    d2 = np.zeros((split.size, 3))
    if split.size:
        probe = SegmentProbe(visibility, gather(points, split), m, v2s, query[split], face[split],
                             KEY_SPLIT + tri_key[split], settings.seed)
        # V(m) != V(v2) for the paper's occluder class: no test needed at m.
        t = rsb(probe, np.arange(split.size), np.zeros(split.size), np.ones(split.size),
                ~majority[split], settings.epsilon)
        d2 = m + t[:, None] * (v2s - m)
        tests[split] += probe.tests
    nan2 = np.full((split.size, 2, 3), np.nan)

    def one(pt):
        out = nan2.copy()
        out[:, 0] = pt
        return out

    empty = nan2
    # Unit A = (m, v2, v0): e01 = m->v2 [d2], e12 = v2->v0 [], e20 = v0->m [d0].
    a_verts = np.stack([m, v2s, v0s], axis=1)
    a_pts = np.stack([one(d2), empty, one(rp[split, 0, 0])], axis=1)
    # Unit B = (m, v1, v2): e01 = m->v1 [d1], e12 = v1->v2 [], e20 = v2->m [d2].
    b_verts = np.stack([m, v1s, v2s], axis=1)
    b_pts = np.stack([one(rp[split, 0, 1]), empty, one(d2)], axis=1)
    split_counts = np.tile(np.array([1, 0, 1]), (split.size, 1))

    # --- Units: every non-C002 pair once, every C002 pair twice.
    unit_pair = np.concatenate([whole, split, split])
    unit_slot = np.concatenate([np.zeros(whole.size, int), np.zeros(split.size, int), np.ones(split.size, int)])
    unit_half = unit_slot
    u_verts = np.concatenate([rv[whole], a_verts, b_verts])
    u_counts = np.concatenate([rc[whole], split_counts, split_counts])
    u_pts = np.concatenate([rp[whole], a_pts, b_pts])
    u_config = np.concatenate([config[whole], np.full(2 * split.size, int(Config.C011))])
    u_odd = (u_config == Config.C011) | (u_config == Config.C112)
    n_units = len(unit_pair)

    # --- Minimum Finding on C011 / C022 units (empty edge v1v2).
    mf_point = np.full((n_units, 3), np.nan)
    mf_valid = np.zeros(n_units, dtype=bool)
    ill = (np.flatnonzero((u_config == Config.C011) | (u_config == Config.C022)) if use_minimum_finding
           else np.zeros(0, int))
    if ill.size:
        last01 = u_counts[ill, 0] - 1
        d1 = u_pts[ill, 0][np.arange(ill.size), last01]
        d2u = u_pts[ill, 2, 0]
        pair = unit_pair[ill]
        res = minimum_finding(visibility, gather(points, pair), gather(u_verts, ill), d1, d2u, majority[pair],
                              query[pair], face[pair], KEY_MF + 2 * tri_key[pair] + unit_half[ill],
                              settings.seed, settings.mu, settings.mf_inner_ratio)
        mf_valid[ill] = res.accepted
        mf_point[ill] = res.point
        tests += np.bincount(pair, weights=res.tests, minlength=p).astype(np.int64)

    polys, counts = assemble_minority(u_verts, u_odd, u_counts, u_pts, mf_point, mf_valid)
    polys = np.where(np.isfinite(polys), polys, 0.0)
    levels = getattr(settings, "chord_refinement", 0)
    if levels:
        # Beyond the paper: refine each chord of the outline (outline_refinement.py),
        # on the units that have an outline at all.
        has = np.flatnonzero(counts >= 3)
        pair = unit_pair[has]
        r_polys, r_counts, refine_tests = refine_outline(
            visibility, gather(points, pair), gather(u_verts, has), gather(polys, has), counts[has], ~majority[pair],
            u_odd[has], query[pair], face[pair], KEY_REFINE + 2 * tri_key[pair] + unit_half[has], settings.seed,
            settings.epsilon, levels)
        grown = np.repeat(polys[:, -1:], r_polys.shape[1], axis=1)
        grown[:, : polys.shape[1]] = polys
        grown[has] = r_polys
        polys, counts = grown, counts.copy()
        counts[has] = r_counts
        tests += np.bincount(pair, weights=refine_tests, minlength=p).astype(np.int64)
    k = max(MINORITY_CAPACITY, polys.shape[1])
    minority = np.zeros((p, 2, k, 3))
    minority_counts = np.zeros((p, 2), dtype=np.int64)
    minority[unit_pair, unit_slot, : polys.shape[1]] = polys
    minority[unit_pair, unit_slot, polys.shape[1]:] = polys[:, -1:]
    minority_counts[unit_pair, unit_slot] = counts
    mf_accepted = np.zeros(p, dtype=bool)
    mf_accepted[unit_pair[mf_valid]] = True

    code = config.astype(np.int64)
    code |= np.where(mf_accepted, MF_USED, 0)
    code |= np.where((config == Config.C000) & ~majority, FULLY_OCCLUDED, 0)
    return TriangleDomains(
        config=code.astype(np.uint8),
        base_visible=majority.copy(),
        minority=minority,
        minority_counts=minority_counts,
        minority_visible=~majority,
        triangles=verts,
        tests=tests,
        mf_accepted=mf_accepted,
    )
