"""Quadrilateral and n-gon sources: diagonal choice and shared edges (paper Section 4).

A light face is cut by a *fixed* decomposition into quads and at most one
triangle: a fan of quads (0, 1, 2, 3), (0, 3, 4, 5), ... from the face's first
vertex, plus the triangle (0, n-2, n-1) when n is odd. Its internal
diagonals (0,3), (0,5), ... are ordinary light edges (RSB or TDF like the
boundary). Each quad then picks, per shading point, the diagonal that
splits it into two triangles (Section 4, from its vertex visibilities):

(a) all four alike: a random diagonal, TDF on it. The draw is keyed by
    (seed, face, quad) only, NOT by the point, so neighbouring points use the
    same diagonal and TDF's pixel-to-pixel coherence carries along it;
(b) one odd vertex: the diagonal through it (its ends differ: RSB);
(c) two adjacent alike: both diagonals have differing ends (RSB); we take
    the same per-(seed, face, quad) random diagonal as in (a), again so that
    neighbours share the diagonal and their answers vary smoothly;
(d) opposite pairs alike: test the diagonals' intersection i and take the
    diagonal whose ends differ from V(i); RSB on [v_i, i] and [i, v_j]
    gives its two discontinuities.

This realises Section 4.1's rules inside each quad of the fixed fan: rule 1
(prefer diagonals with differing ends) is cases (b)/(c), rule 2 (crossing
diagonals, one with both ends visible, one with both occluded) is case (d).
The fan's own diagonals are not chosen by visibility; they are shared by two
quads, so each is searched once, like a boundary edge.

All edges of the light (boundary, fan diagonals, the quads' two candidate
diagonals) are keyed by their vertex pair (a < b) and oriented a -> b, so t
means the same at every point and TDF coherence reads the previous point's
answer on the same edge. Every needed (point, edge) segment goes into ONE
SegmentProbe and one ``sweep_edges`` call. Random-number edge keys:

- ``a * V + b`` (< V^2): vertex-pair edges (boundary, fan and quad diagonals),
  with face key -1 (they are light-level: shared between faces);
- ``KEY_HALF + 2 * (a * V + b) + h``: the two halves of a case-(d) diagonal;
- ``triangle_source.KEY_SPLIT + tri_key`` / ``KEY_MF + 2 * tri_key + half``
  (with the face's own key) for C002 splits and Minimum Finding, where
  ``tri_key = 4 * quad + 2 * diagonal + side`` for a quad's triangles and
  ``4 * n_quads`` for the face's trailing triangle.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import rng
from ..finders.edge_sweep import sweep_edges
from ..finders.segment_probe import SegmentProbe
from ..vec3 import count_last, gather
from .triangle_source import TriangleDomains, triangle_domains

KEY_HALF = 1 << 32
LIGHT_LEVEL_FACE = -1  # face key of edges shared by a light's faces


@dataclass(frozen=True)
class LightLayout:
    """Fixed decomposition of a light into quads and triangles."""

    n_vertices: int
    quads: np.ndarray  # (Q, 4) light vertex ids, oriented like their face
    quad_face: np.ndarray  # (Q,) face of each quad
    quad_local: np.ndarray  # (Q,) index of the quad within its face
    tris: np.ndarray  # (T, 3) fixed triangles (odd n-gon tails, triangle faces)
    tri_face: np.ndarray  # (T,)
    tri_key: np.ndarray  # (T,)
    edges: np.ndarray  # (E, 2) unique vertex pairs a < b
    slot_of: np.ndarray  # (V, V) edge slot of a vertex pair (-1 if none)
    quad_diagonals: np.ndarray  # (Q, 2) edge slots of (q0,q2) and (q1,q3)
    fixed_edges: np.ndarray  # (Ef,) slots of boundary and fan edges
    fixed_edge_faces: tuple  # per fixed slot: the faces that use it
    triangles_per_face: np.ndarray  # (F,) triangle slots per point

    @property
    def n_triangle_slots(self) -> int:
        return int(self.triangles_per_face.sum())


def light_layout(light) -> LightLayout:
    n_v = np.shape(light.vertices)[-2]
    quads, quad_face, quad_local, tris, tri_face, tri_key = [], [], [], [], [], []
    fixed = {}
    per_face = []
    for fi, f in enumerate(light.faces):
        f = [int(x) for x in f]
        n = len(f)
        nq = (n - 2) // 2
        for j in range(nq):
            quads.append([f[0], f[2 * j + 1], f[2 * j + 2], f[2 * j + 3]])
            quad_face.append(fi)
            quad_local.append(j)
        if n % 2 == 1:
            tris.append([f[0], f[n - 2], f[n - 1]])
            tri_face.append(fi)
            tri_key.append(4 * nq)
        per_face.append(2 * nq + (n % 2))
        # Boundary edges and the fan's diagonals (0, 3), (0, 5), ...
        ring = [(f[i], f[(i + 1) % n]) for i in range(n)] + [(f[0], f[2 * j + 3]) for j in range(nq - 1 + (n % 2))]
        for a, b in ring:
            fixed.setdefault((min(a, b), max(a, b)), set()).add(fi)
    edges = list(fixed.keys())
    quad_diag = []
    for q in quads:
        row = []
        for a, b in ((q[0], q[2]), (q[1], q[3])):
            key = (min(a, b), max(a, b))
            if key not in edges:
                edges.append(key)
            row.append(edges.index(key))
        quad_diag.append(row)
    slot_of = np.full((n_v, n_v), -1, dtype=np.int64)
    for s, (a, b) in enumerate(edges):
        slot_of[a, b] = slot_of[b, a] = s
    return LightLayout(
        n_vertices=n_v,
        quads=np.array(quads, dtype=np.int64).reshape(-1, 4),
        quad_face=np.array(quad_face, dtype=np.int64),
        quad_local=np.array(quad_local, dtype=np.int64),
        tris=np.array(tris, dtype=np.int64).reshape(-1, 3),
        tri_face=np.array(tri_face, dtype=np.int64),
        tri_key=np.array(tri_key, dtype=np.int64),
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        slot_of=slot_of,
        quad_diagonals=np.array(quad_diag, dtype=np.int64).reshape(-1, 2),
        fixed_edges=np.arange(len(fixed), dtype=np.int64),
        fixed_edge_faces=tuple(sorted(v) for v in fixed.values()),
        triangles_per_face=np.array(per_face, dtype=np.int64),
    )


@dataclass
class LightDomains:
    domains: TriangleDomains  # over all (point, triangle) pairs
    pair_point: np.ndarray  # (P,)
    pair_face: np.ndarray  # (P,)
    pair_slot: np.ndarray  # (P,) triangle slot within the light (for per-point tables)
    tests: np.ndarray  # (N,) int64 all tests of this light per point
    quad_case: np.ndarray  # (N, Q) int8 Section 4 case 0..3 = (a)..(d), -1 where inactive
    quad_choice: np.ndarray  # (N, Q) int8 chosen diagonal 0 = (q0,q2), 1 = (q1,q3)


def _quad_crossing(x):
    """Diagonal intersection of convex quads x (Q, 4, 3): (point (Q,3), s, u)
    with point = q0 + s (q2 - q0) = q1 + u (q3 - q1)."""
    d0 = x[:, 2] - x[:, 0]
    d1 = x[:, 3] - x[:, 1]
    r = x[:, 1] - x[:, 0]
    n = np.cross(d0, d1)
    nn = np.einsum("ij,ij->i", n, n)
    s = np.einsum("ij,ij->i", np.cross(r, d1), n) / nn
    u = np.einsum("ij,ij->i", np.cross(r, d0), n) / nn
    return x[:, 0] + s[:, None] * d0, s, u


def vertex_positions(X, point_ids, vertex_ids):
    """World positions of light vertices ``vertex_ids`` as seen from the
    points ``point_ids`` (broadcast together). ``X`` is (V, 3) for a light
    whose vertices every point shares, or (N, V, 3) for a light whose
    polygon depends on the point (a sphere's outline, ``soft_lights``):
    the topology (faces, edges, vertex ids) is the same at every point, so
    everything keyed by vertex ids -- edge slots, TDF coherence along a
    row, random-number keys -- works unchanged."""
    return gather(X, vertex_ids) if X.ndim == 2 else X[point_ids, vertex_ids]


def vertex_visibility(light, visibility, points, face_active):
    """Phase 1: visibility at every unique light vertex an active face uses
    (the edges and faces share these results, Section 3.1): (visible (N, V)
    bool, tests (N,) int64)."""
    n, n_v = len(points), np.shape(light.vertices)[-2]
    incidence = np.zeros((len(light.faces), n_v), dtype=bool)
    for fi, f in enumerate(light.faces):
        incidence[fi, f] = True
    need_v = (face_active.astype(np.int64) @ incidence.astype(np.int64)) > 0
    vp, vv = np.nonzero(need_v)
    vis = np.zeros((n, n_v), dtype=bool)
    vis[vp, vv] = ~visibility.occluded(gather(points, vp), vertex_positions(np.asarray(light.vertices), vp, vv))
    return vis, np.bincount(vp, minlength=n).astype(np.int64)


def light_domains(light, layout: LightLayout, visibility, points, face_active, query, prev, settings,
                  use_minimum_finding: bool = True, vertex_vis=None) -> LightDomains:
    """Phases 1-4 of shading one light for N points (``face_active`` (N, F)).
    ``light.vertices`` is (V, 3), or (N, V, 3) for a polygon per point with
    the same topology at every point (``soft_lights``; ``vertex_positions``).
    ``vertex_vis``: Phase 1's answer when the caller has traced it already
    (at least for every vertex of an active face; its tests are the
    caller's), else it is traced here."""
    X = np.asarray(light.vertices)
    n = len(points)
    n_v = layout.n_vertices
    tests = np.zeros(n, dtype=np.int64)

    # --- Phase 1: visibility at every unique light vertex any active face uses.
    if vertex_vis is None:
        vis, tests = vertex_visibility(light, visibility, points, face_active)
    else:
        vis = vertex_vis

    # --- Phase 2: Section 4 diagonal choice for every (point, quad).
    n_q = len(layout.quads)
    quad_case = np.full((n, n_q), -1, dtype=np.int8)
    quad_choice = np.zeros((n, n_q), dtype=np.int8)
    per_point = X.ndim == 3
    if not n_q:
        cross_pt, cross_s, cross_u = (np.zeros((0, 3)),) * 3
    elif per_point:
        # Each point's own quads: (N, Q) crossings, read back at [point, quad].
        c_pt, c_s, c_u = _quad_crossing(X[:, layout.quads].reshape(-1, 4, 3))
        cross_pt, cross_s, cross_u = c_pt.reshape(n, n_q, 3), c_s.reshape(n, n_q), c_u.reshape(n, n_q)
    else:
        cross_pt, cross_s, cross_u = _quad_crossing(X[layout.quads])

    def at_quad(a, pts, quads):
        return a[pts, quads] if per_point else a[quads]
    quad_active = face_active[:, layout.quad_face] if n_q else np.zeros((n, 0), bool)
    r_diag = (rng.uniform(settings.seed, 0, layout.quad_face, layout.quad_local,
                          int(rng.Stream.QUAD_DIAGONAL), 0) < 0.5).astype(np.int8)
    qv = vis[:, layout.quads] if n_q else np.zeros((n, 0, 4), bool)  # (N, Q, 4)
    nv = count_last(qv)
    case_b = (nv == 1) | (nv == 3)
    case_d = (nv == 2) & (qv[:, :, 0] == qv[:, :, 2])
    case_c = (nv == 2) & ~case_d
    odd_corner = np.argmax(qv == (nv == 1)[:, :, None], axis=2)
    quad_case[:] = np.where(case_b, 1, np.where(case_c, 2, np.where(case_d, 3, 0)))
    quad_case[~quad_active] = -1
    quad_choice[:] = np.where(case_b, odd_corner % 2, r_diag[None, :])
    dp, dq = np.nonzero(case_d & quad_active)
    v_cross = ~visibility.occluded(points[dp], at_quad(cross_pt, dp, dq))
    np.add.at(tests, dp, 1)
    # Diagonal 0 joins q0, q2 (visibility qv[..., 0]); take the one whose ends differ from V(i).
    quad_choice[dp, dq] = np.where(v_cross != qv[dp, dq, 0], 0, 1)

    # --- Phase 3: one probe over every needed (point, edge) segment.
    n_e = len(layout.edges)
    need_e = np.zeros((n, n_e), dtype=bool)
    for slot, faces in zip(layout.fixed_edges, layout.fixed_edge_faces):
        need_e[:, slot] = face_active[:, faces].any(axis=1)
    for qi in range(n_q):
        for c in range(2):
            need_e[:, layout.quad_diagonals[qi, c]] |= quad_active[:, qi] & ~case_d[:, qi] & (quad_choice[:, qi] == c)
    seg_index = np.full((n, n_e), -1, dtype=np.int64)
    # Edge-major order, (point, slot) sorted by slot then point: np.nonzero
    # lists the transposed table's entries row by row, i.e. in that order.
    sp, se = np.nonzero(need_e.T)[::-1]
    n_full = sp.size
    seg_index[sp, se] = np.arange(n_full)
    ea, eb = layout.edges[se, 0], layout.edges[se, 1]
    seg_a, seg_b = [vertex_positions(X, sp, ea)], [vertex_positions(X, sp, eb)]
    seg_v0, seg_v1 = [vis[sp, ea]], [vis[sp, eb]]
    seg_point, seg_face, seg_key = [sp], [np.full(n_full, LIGHT_LEVEL_FACE)], [ea * n_v + eb]
    prev_pt = prev[sp]
    seg_prev = [np.where(prev_pt >= 0, seg_index[np.maximum(prev_pt, 0), se], -1)]
    # Case (d): the chosen diagonal a -> b (a < b) as two halves a -> i, i -> b.
    dc = quad_choice[dp, dq].astype(np.int64)
    d_slot = layout.quad_diagonals[dq, dc]
    da, db = layout.edges[d_slot, 0], layout.edges[d_slot, 1]
    first = layout.quads[dq, dc]  # q0 for diagonal 0, q1 for diagonal 1
    s_along = np.where(dc == 0, at_quad(cross_s, dp, dq), at_quad(cross_u, dp, dq)) if dq.size else np.zeros(0)
    t_cross = np.where(da == first, s_along, 1.0 - s_along)  # i on the a -> b axis
    ci = at_quad(cross_pt, dp, dq)
    for h in range(2):
        seg_a.append(vertex_positions(X, dp, da) if h == 0 else ci)
        seg_b.append(ci if h == 0 else vertex_positions(X, dp, db))
        seg_v0.append(vis[dp, da] if h == 0 else v_cross)
        seg_v1.append(v_cross if h == 0 else vis[dp, db])
        seg_point.append(dp)
        seg_face.append(np.full(dp.size, LIGHT_LEVEL_FACE))
        seg_key.append(KEY_HALF + 2 * (da * n_v + db) + h)
        seg_prev.append(np.full(dp.size, -1))
    cat = np.concatenate
    seg_point_all = cat(seg_point)
    seg_query, seg_face_all, seg_key_all = query[seg_point_all], cat(seg_face), cat(seg_key)
    # The sweep draws on every segment several times (RSB, VS, TDF's halves):
    # hash the segments' keys once, up front, instead of per draw.
    probe = SegmentProbe(visibility, gather(points, seg_point_all), cat(seg_a), cat(seg_b), seg_query, seg_face_all,
                         seg_key_all, settings.seed,
                         key_prefix=rng.hash_keys(settings.seed, seg_query, seg_face_all, seg_key_all))
    count, p = sweep_edges(probe, cat(seg_v0), cat(seg_v1), cat(seg_prev), settings.epsilon, settings.nu)
    np.add.at(tests, seg_point_all, probe.tests)

    cnt_tab = np.full((n, n_e), -1, dtype=np.int64)
    t_tab = np.full((n, n_e, 2), np.nan)
    cnt_tab[sp, se] = count[:n_full]
    t_tab[sp, se] = p[:n_full]
    k_d = dp.size
    h0 = p[n_full:n_full + k_d, 0]
    h1 = p[n_full + k_d:n_full + 2 * k_d, 0]
    cnt_tab[dp, d_slot] = 2
    t_tab[dp, d_slot, 0] = t_cross * h0
    t_tab[dp, d_slot, 1] = t_cross + (1.0 - t_cross) * h1

    # --- Phase 4: (point, triangle) pairs.
    slot_base = np.concatenate([[0], np.cumsum(layout.triangles_per_face)[:-1]])
    ids, pp, pf, pk, ps = [], [], [], [], []
    for qi in range(n_q):
        pts_q = np.flatnonzero(quad_active[:, qi])
        q = layout.quads[qi]
        c = quad_choice[pts_q, qi].astype(np.int64)
        fi = layout.quad_face[qi]
        for side in range(2):
            tri0 = [q[0], q[1], q[2]] if side == 0 else [q[0], q[2], q[3]]
            tri1 = [q[1], q[2], q[3]] if side == 0 else [q[1], q[3], q[0]]
            ids.append(np.where(c[:, None] == 0, np.array(tri0)[None, :], np.array(tri1)[None, :]))
            pp.append(pts_q)
            pf.append(np.full(pts_q.size, fi))
            pk.append(4 * layout.quad_local[qi] + 2 * c + side)
            ps.append(np.full(pts_q.size, slot_base[fi] + 2 * layout.quad_local[qi] + side))
    for ti in range(len(layout.tris)):
        fi = layout.tri_face[ti]
        pts_t = np.flatnonzero(face_active[:, fi])
        ids.append(np.broadcast_to(layout.tris[ti], (pts_t.size, 3)))
        pp.append(pts_t)
        pf.append(np.full(pts_t.size, fi))
        pk.append(np.full(pts_t.size, layout.tri_key[ti]))
        ps.append(np.full(pts_t.size, slot_base[fi] + layout.triangles_per_face[fi] - 1))
    ids = cat(ids).astype(np.int64) if ids else np.zeros((0, 3), np.int64)
    pair_point = cat(pp).astype(np.int64) if pp else np.zeros(0, np.int64)
    pair_face = cat(pf).astype(np.int64) if pf else np.zeros(0, np.int64)
    pair_key = cat(pk).astype(np.int64) if pk else np.zeros(0, np.int64)
    pair_slot = cat(ps).astype(np.int64) if ps else np.zeros(0, np.int64)
    n_pairs = len(pair_point)
    tri_vis = vis[pair_point[:, None], ids]
    e_counts = np.zeros((n_pairs, 3), dtype=np.int64)
    e_points = np.full((n_pairs, 3, 2, 3), np.nan)
    for k in range(3):
        u, w = ids[:, k], ids[:, (k + 1) % 3]
        slot = layout.slot_of[u, w]
        cnt = cnt_tab[pair_point, slot]
        if np.any(cnt < 0):
            raise RuntimeError("internal: a triangle edge was not searched")
        t = t_tab[pair_point, slot]
        flip = u > w  # the edge's stored axis runs from the lower vertex id
        t = np.where(flip[:, None], 1.0 - t[:, ::-1], t)
        # Reversing puts NaN pads first on a one-discontinuity edge: re-sort them last.
        t = np.where(np.isnan(t[:, :1]) & ~np.isnan(t[:, 1:]), t[:, ::-1], t)
        e_counts[:, k] = cnt
        xu, xw = vertex_positions(X, pair_point, u), vertex_positions(X, pair_point, w)
        e_points[:, k] = xu[:, None, :] + t[:, :, None] * (xw - xu)[:, None, :]
    tri_verts = vertex_positions(X, pair_point[:, None], ids)
    domains = triangle_domains(visibility, gather(points, pair_point), tri_verts, tri_vis, e_counts, e_points,
                               query[pair_point], pair_face, pair_key, settings, use_minimum_finding)
    np.add.at(tests, pair_point, domains.tests)
    return LightDomains(domains, pair_point, pair_face, pair_slot, tests, quad_case, quad_choice)
