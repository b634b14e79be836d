"""Occluder bounds: conservative frustum tests, and fully lit points at zero tests."""
import numpy as np

from penumbra.core.bake import PointSet, bake_points
from penumbra.core.lambert import form_factor
from penumbra.core.occluder_bounds import OccluderBounds
from penumbra.core.procedural_scenes import box, fig7_scene, merge
from penumbra.core.settings import Settings
from penumbra.core.visibility_backends import make_visibility


def _random_boxes(rng, k=40):
    return merge([box(rng.uniform(-1, 1, 3), rng.uniform(0.02, 0.3, 3), rng.uniform(0, np.pi)) for _ in range(k)])


def test_frustum_test_is_conservative_against_segment_sampling():
    rng = np.random.default_rng(7)
    v, t = _random_boxes(rng)
    vis, _ = make_visibility(v, t, "embree")
    for max_leaves in (1, 16, 256):
        ob = OccluderBounds(v, t, max_leaves=max_leaves)
        n = 300
        pts = rng.uniform(-1.5, 1.5, (n, 3))
        k = 3 + (np.arange(n) % 2)  # triangles and quads
        c = rng.uniform(-1.5, 1.5, (n, 3))
        a1, a2 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
        a1 *= rng.uniform(0.05, 0.5, (n, 1)) / np.linalg.norm(a1, axis=1, keepdims=True)
        a2 = np.cross(a1, a2)
        a2 *= np.linalg.norm(a1, axis=1, keepdims=True) / np.linalg.norm(a2, axis=1, keepdims=True)
        quad = np.stack([c + a1, c + a2, c - a1, c - a2], axis=1)
        for kk in (3, 4):
            sel = np.flatnonzero(k == kk)
            poly = quad[sel, :kk]
            for tri_level in (False, True):
                maybe = ob.frustum_maybe(pts[sel], poly, triangles=tri_level)
                # Brute force: 400 segments from the point to random points of the polygon.
                w = rng.dirichlet(np.ones(kk), size=(len(sel), 400))
                y = np.einsum("nsk,nkj->nsj", w, poly)
                blocked = vis.occluded(np.repeat(pts[sel], 400, axis=0), y.reshape(-1, 3)).reshape(len(sel), 400)
                hit = blocked.any(axis=1)
                assert not np.any(hit & ~maybe), "said 'no occluder' where a segment is blocked"
                assert maybe.mean() < 1.0  # and it does say "no" somewhere
    assert OccluderBounds(v, t, max_leaves=64).n_boxes == 64


def test_fully_lit_points_spend_zero_tests_and_get_lambert():
    sc = fig7_scene("square")
    pts, nrm, q, prev = sc.floor_grid(24)
    v, t = sc.occluder_mesh()
    vis, _ = make_visibility(v, t, "embree")
    ob = OccluderBounds(v, t)
    for settings in (Settings.preset("standard"), Settings.preset("high")):
        res = bake_points(PointSet(pts, nrm, q, prev), [sc.light], vis, settings, occluder_bounds=ob)
        f = sc.light.faces[0]
        poly = np.broadcast_to(sc.light.vertices[f], (len(pts), 4, 3))
        lam = form_factor(pts, nrm, poly, np.full(len(pts), 4))[:, None] * sc.light.radiance[0][None]
        lam = np.maximum(lam, 0.0)
        free = ~ob.frustum_maybe(pts, sc.light.vertices[f])
        assert free.sum() > 100
        assert np.all(res.tests[free] == 0)
        np.testing.assert_allclose(res.shadowed[0][free], lam[free], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(res.unshadowed[0][free], lam[free], rtol=1e-12, atol=1e-15)
        assert res.config_counts["bounds_lit"] >= free.sum()


def _clip_meets(p, poly, tri) -> bool:
    """Independent reference: clip the triangle by the frustum's half-spaces
    (Sutherland-Hodgman in 3-D); it meets the frustum iff something is left."""
    cen = poly.mean(axis=0)
    planes = []  # (n, d): keep n . x <= d
    for i in range(len(poly)):
        n = np.cross(poly[i] - p, poly[(i + 1) % len(poly)] - p)
        if n @ (cen - p) > 0:
            n = -n
        planes.append((n, n @ p))
    nb = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    if nb @ (p - poly[0]) < 0:
        nb = -nb
    planes.append((-nb, -nb @ poly[0]))  # on the point's side of the light's plane
    pts = [np.asarray(v, float) for v in tri]
    for n, d in planes:
        out = []
        for a, b in zip(pts, pts[1:] + pts[:1]):
            da, db = n @ a - d, n @ b - d
            if da <= 0:
                out.append(a)
            if (da < 0) != (db < 0) and da != db:
                out.append(a + (b - a) * (da / (da - db)))
        pts = out
        if not pts:
            return False
    return True


def test_triangle_level_test_is_exact_against_clipping():
    # With every separating axis the answer is exact: "maybe" exactly where
    # an occluder triangle meets the frustum (the clipping reference). Frusta
    # are placed near the triangle so near misses across edges and corners
    # (the cases a partial axis set gets wrong) are common.
    rng = np.random.default_rng(11)
    disagree = 0
    near_misses = 0
    for trial in range(40):
        tri = rng.uniform(-0.5, 0.5, (3, 3))
        ob = OccluderBounds(tri, np.array([[0, 1, 2]]))
        n = 60
        pts = rng.uniform(-1.5, 1.5, (n, 3))
        kk = 3 + trial % 2
        c = rng.uniform(-1.0, 1.0, (n, 3))
        a1 = rng.normal(size=(n, 3))
        a1 *= rng.uniform(0.1, 0.8, (n, 1)) / np.linalg.norm(a1, axis=1, keepdims=True)
        a2 = np.cross(a1, rng.normal(size=(n, 3)))
        a2 *= np.linalg.norm(a1, axis=1, keepdims=True) / np.linalg.norm(a2, axis=1, keepdims=True)
        quad = np.stack([c + a1, c + a2, c - a1, c - a2], axis=1)[:, :kk]
        exact = ob.frustum_maybe(pts, quad)
        boxes = ob.frustum_maybe(pts, quad, triangles=False)
        ref = np.array([_clip_meets(pts[i], quad[i], tri) for i in range(n)])
        disagree += int(np.count_nonzero(exact != ref))
        near_misses += int(np.count_nonzero(boxes & ~ref))
    assert disagree == 0
    assert near_misses > 50  # the boxes alone would have said "maybe" there
