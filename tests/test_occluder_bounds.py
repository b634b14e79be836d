"""Occluder bounds: conservative frustum tests, and fully lit points at zero tests."""
import numpy as np
import pytest

from penumbra.core.integrate.lambert import form_factor
from penumbra.core.parallel.point_baker import PointSet, bake_points
from penumbra.core.settings import Settings
from penumbra.core.visibility.backends import make_visibility
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.procedural_scenes import box, fig7_scene, merge


def _random_boxes(rng, k=40):
    return merge([box(rng.uniform(-1, 1, 3), rng.uniform(0.02, 0.3, 3), rng.uniform(0, np.pi)) for _ in range(k)])


def test_frustum_test_is_conservative_against_segment_sampling():
    rng = np.random.default_rng(7)
    v, t = _random_boxes(rng)
    vis, _ = make_visibility(v, t, "embree")
    for max_leaves in (1, 8, 16, 256, 512):  # 8, 512: boxes with fewer children than the hierarchy's fan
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
        # A fully lit point spends its light-vertex rays (Phase 1, which
        # every point needs) and nothing else.
        assert np.all(res.tests[free] == len(f))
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


def test_many_sided_polygons_are_exact_against_clipping():
    # A light face of many vertices: its side planes and the polygon's
    # plane are more half-spaces than one 64-bit word of the vertex test
    # holds (K = 70), or one word past a byte (K = 16).
    rng = np.random.default_rng(12)
    for k in (16, 70):
        ang = 2 * np.pi * np.arange(k) / k
        counts = np.zeros(2, int)
        for _ in range(12):
            tri = rng.uniform(-0.5, 0.5, (3, 3))
            ob = OccluderBounds(tri, np.array([[0, 1, 2]]))
            n = 40
            pts = rng.uniform(-1.5, 1.5, (n, 3))
            c = rng.uniform(-1.0, 1.0, (n, 3))
            a1 = rng.normal(size=(n, 3))
            a1 /= np.linalg.norm(a1, axis=1, keepdims=True)
            a2 = np.cross(a1, rng.normal(size=(n, 3)))
            a2 /= np.linalg.norm(a2, axis=1, keepdims=True)
            rad = rng.uniform(0.1, 0.8, (n, 1, 1))
            ring = np.cos(ang)[None, :, None] * a1[:, None] + np.sin(ang)[None, :, None] * a2[:, None]
            poly = c[:, None] + rad * ring
            exact = ob.frustum_maybe(pts, poly)
            ref = np.array([_clip_meets(pts[i], poly[i], tri) for i in range(n)])
            assert np.array_equal(exact, ref), k
            counts += np.bincount(ref.astype(int), minlength=2)
        assert counts.min() > 20  # both answers, often


def test_per_point_polygons_past_one_block_of_points_are_exact_against_clipping():
    # More points than one walk of the box hierarchy takes (4096): each
    # block must test its own points' polygons.
    rng = np.random.default_rng(13)
    tri = rng.uniform(-0.5, 0.5, (3, 3))
    ob = OccluderBounds(tri, np.array([[0, 1, 2]]))
    n = 4096 + 700
    pts = rng.uniform(-1.5, 1.5, (n, 3))
    c = rng.uniform(-1.0, 1.0, (n, 3))
    a1 = rng.normal(size=(n, 3))
    a1 *= rng.uniform(0.1, 0.8, (n, 1)) / np.linalg.norm(a1, axis=1, keepdims=True)
    a2 = np.cross(a1, rng.normal(size=(n, 3)))
    a2 *= np.linalg.norm(a1, axis=1, keepdims=True) / np.linalg.norm(a2, axis=1, keepdims=True)
    quad = np.stack([c + a1, c + a2, c - a1, c - a2], axis=1)
    ref = np.array([_clip_meets(pts[i], quad[i], tri) for i in range(n)])
    assert np.array_equal(ob.frustum_maybe(pts, quad), ref)
    assert 50 < np.count_nonzero(ref[4096:]) < 650  # both answers in the last block


def test_a_glowing_mesh_never_blocks_its_own_frustum():
    # Blender's default: a glowing mesh keeps casting shadows, so its faces
    # are in the occluder set. The frusta are trimmed like the rays
    # (Visibility.occluded), so the light's own face, and the faces of the
    # same mesh that touch it only along its edges, never make a frustum
    # "maybe"; an occluder just in front of the light (beyond the trim)
    # still does, and the ray tracer agrees on both.
    cube_v, cube_t = box((0.0, 0.0, 2.0), (0.6, 0.6, 0.6))
    bottom = cube_v[[0, 2, 3, 1]]  # z = 1.7, the face the floor sees
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(-2, 2, (200, 2)), np.zeros(200)]
    ob = OccluderBounds(cube_v, cube_t)
    assert not ob.frustum_maybe(pts, bottom).any()
    assert OccluderBounds(cube_v, cube_t, segment_epsilon=0.0).frustum_maybe(pts, bottom).all()
    vis, _ = make_visibility(cube_v, cube_t, "embree")
    w = rng.dirichlet(np.ones(4), size=(200, 50))
    y = np.einsum("nsk,kj->nsj", w, bottom).reshape(-1, 3)
    assert not vis.occluded(np.repeat(pts, 50, axis=0), y).any()
    # A thin sheet 1 mm below the light's face: inside every frustum, blocked by rays too.
    sheet_v = np.array([[-0.2, -0.2, 1.699], [0.2, -0.2, 1.699], [0.0, 0.3, 1.699]])
    v, t = merge([(cube_v, cube_t), (sheet_v, np.array([[0, 1, 2]]))])
    centre = np.zeros((1, 3))
    assert OccluderBounds(v, t).frustum_maybe(centre, bottom).all()
    assert make_visibility(v, t, "embree")[0].occluded(centre, [[0.0, 0.0, 1.7]]).all()


def test_light_in_the_occluder_set_changes_neither_pixels_nor_cost():
    # The Fig. 7 triangle light is a glowing mesh: with its own triangle in
    # the occluder set (as Blender leaves it) the bake must give the same
    # pixels at the same number of tests as without it.
    sc = fig7_scene("triangle")
    assert sc.light_is_mesh
    pts, nrm, q, prev = sc.floor_grid(32)
    results = []
    for v, t in (sc.occluder_mesh(), merge(sc.occluders)):
        vis, _ = make_visibility(v, t, "embree")
        res = bake_points(PointSet(pts, nrm, q, prev), [sc.light], vis, Settings.preset("standard"),
                          occluder_bounds=OccluderBounds(v, t))
        results.append(res)
    with_light, without = results
    assert len(sc.occluder_mesh()[1]) == len(merge(sc.occluders)[1]) + 1
    assert np.array_equal(with_light.tests, without.tests)
    np.testing.assert_allclose(with_light.shadowed, without.shadowed, rtol=0, atol=1e-12)


def test_tile_test_is_conservative_and_ignores_its_neighbours():
    # Against the exact per-point test on random boxes: a point whose tile is
    # clear must have a clear frustum. The tiles are fixed in space, so asking
    # about a point alone or among others gives the same answer (chunking
    # can never change a bake).
    rng = np.random.default_rng(5)
    v, t = _random_boxes(rng, 25)
    ob = OccluderBounds(v, t, tile_size=0.2)
    pts = rng.uniform(-2, 2, (3000, 3))
    poly = np.array([[-0.3, -0.3, 2.5], [0.3, -0.3, 2.5], [0.0, 0.4, 2.5]])
    exact = ob.frustum_maybe(pts, poly)
    tiles = ob.tiles_maybe(pts, poly)
    assert not np.any(exact & ~tiles)
    assert (~tiles).sum() > 100 and (tiles & ~exact).sum() > 0  # settles many, and is not exact
    # A receiver's own surface never makes its tiles "maybe": the tile hugs
    # the points above it.
    floor_v = np.array([[-3.0, -3.0, 0.0], [3.0, -3.0, 0.0], [3.0, 3.0, 0.0], [-3.0, 3.0, 0.0]])
    floor = OccluderBounds(floor_v, np.array([[0, 1, 2], [0, 2, 3]]), tile_size=0.5)
    on_floor = np.c_[rng.uniform(-2, 2, (500, 2)), np.full(500, 1e-4)]
    assert not floor.tiles_maybe(on_floor, poly).any()
    # A sloping floor (no axis-aligned box separates it) under a light whose
    # plane does not separate it either: a tile's apex is its points' flat
    # box, which the floor's plane separates from the frustum as it
    # separates each point's, where a ball about the tile's points would
    # straddle it.
    c, s_ = np.cos(0.3), np.sin(0.3)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]])
    slope = OccluderBounds(floor_v @ rot.T, np.array([[0, 1, 2], [0, 2, 3]]), tile_size=0.5)
    on_slope = on_floor @ rot.T
    tilted = np.array([[-0.3, -0.3, 2.0], [0.3, -0.3, 2.6], [0.0, 0.4, 2.3]])
    assert not slope.frustum_maybe(on_slope, tilted).any()
    assert not slope.tiles_maybe(on_slope, tilted).any()


def test_a_ball_apex_frustum_holds_every_point_of_the_ball():
    # A frustum whose apex is a ball of radius r (every plane pushed out by
    # r, before a tile hugs its own points) is conservative: "no occluder"
    # only where no point of the ball has a frustum an occluder meets.
    from penumbra.core.visibility.occluder_bounds import _Frusta

    rng = np.random.default_rng(6)
    v, t = _random_boxes(rng, 25)
    ob = OccluderBounds(v, t)
    m, per = 400, 40
    centre = rng.uniform(-2, 2, (m, 3))
    radius = rng.uniform(0.05, 0.4, m)
    poly = np.array([[-0.3, -0.3, 2.5], [0.3, -0.3, 2.5], [0.0, 0.4, 2.5]])
    ball = _Frusta(centre, np.broadcast_to(poly, (m, 3, 3)), 0.0, radius)
    said = ob._meets(ball, *ob._walk(ball, np.arange(m)))
    d = rng.normal(size=(m, per, 3))
    reach = radius[:, None] * rng.uniform(0.0, 1.0, (m, per)) ** (1 / 3)  # uniform in the ball
    d *= (reach / np.linalg.norm(d, axis=2))[..., None]
    inside = (centre[:, None] + d).reshape(-1, 3)
    exact = ob.frustum_maybe(inside, poly).reshape(m, per).any(axis=1)
    assert not np.any(exact & ~said)
    assert (~said).sum() > 50 and (exact & said).sum() > 50  # both answers, often


def test_finer_tiles_settle_lit_points_next_to_a_shadow(monkeypatch):
    # A tile that grazes an occluder is split: its halves and quarters that
    # miss it settle their points, which the whole tile could not. Still
    # conservative: no point whose own frustum meets an occluder is settled.
    from penumbra.core.visibility import occluder_bounds

    rng = np.random.default_rng(12)
    v, t = _random_boxes(rng, 12)
    ob = OccluderBounds(v, t, tile_size=0.4)
    g = np.linspace(-1.8, 1.8, 90)
    pts = np.c_[np.repeat(g, g.size), np.tile(g, g.size), np.full(g.size ** 2, -1.5)]
    poly = np.array([[-0.3, -0.3, 2.5], [0.3, -0.3, 2.5], [0.0, 0.4, 2.5]])
    exact = ob.frustum_maybe(pts, poly)
    finer = ob.tiles_maybe(pts, poly)
    monkeypatch.setattr(occluder_bounds, "_TILE_LEVELS", 1)
    coarse = ob.tiles_maybe(pts, poly)
    assert not np.any(exact & ~finer)
    assert not np.any(~coarse & finer)  # the finer levels only settle more
    assert (coarse & ~finer).sum() > 0.2 * (coarse & ~exact).sum() > 50


def test_tiles_of_several_polygons_in_one_call_are_each_polygons_own():
    # shade_faces asks about every face of a light at once: the tiles are
    # keyed by polygon as well as by cell, so each point gets the answer it
    # gets when its polygon is asked about alone.
    rng = np.random.default_rng(9)
    v, t = _random_boxes(rng, 25)
    ob = OccluderBounds(v, t, tile_size=0.2)
    pts = rng.uniform(-2, 2, (2000, 3))
    polys = np.array([[[-0.3, -0.3, 2.5], [0.3, -0.3, 2.5], [0.0, 0.4, 2.5]],
                      [[0.5, 0.5, 2.2], [1.1, 0.4, 2.6], [0.7, 1.2, 2.4]]])
    which = rng.integers(0, 2, len(pts))
    together = ob.tiles_maybe(pts, polys[which], polygon_id=which)
    for k in range(2):
        alone = ob.tiles_maybe(pts[which == k], polys[k])
        assert np.array_equal(together[which == k], alone)
    assert together.any() and not together.all()
    with pytest.raises(ValueError, match="polygon_id"):
        ob.tiles_maybe(pts, polys[which])


def test_tile_keys_group_and_order_points_as_rows_do():
    # The tiles' cells are numbered as numpy's unique rows number them, also
    # where the cells span more than one 64-bit number holds.
    from penumbra.core.visibility.occluder_bounds import _row_keys

    rng = np.random.default_rng(4)
    for span in (3, 40, 10**15):
        key = rng.integers(-span, span, (500, 4))
        key[250:] = key[:250]  # repeated rows
        want = np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)
        got = np.unique(_row_keys(key), return_inverse=True)[1]
        assert np.array_equal(got, want)


def test_chunking_changes_neither_pixels_nor_tests():
    sc = fig7_scene("square")
    pts, nrm, q, prev = sc.floor_grid(40)
    v, t = sc.occluder_mesh()
    vis, _ = make_visibility(v, t, "embree")
    runs = [bake_points(PointSet(pts, nrm, q, prev), [sc.light], vis, Settings.preset("standard"), chunk_points=c,
                        occluder_bounds=OccluderBounds(v, t)) for c in (40, 7 * 40, 10**6)]
    for r in runs[1:]:
        assert np.array_equal(r.tests, runs[0].tests)
        assert np.array_equal(r.shadowed, runs[0].shadowed)


def test_no_occluders_block_nothing_and_bad_leaf_counts_are_refused():
    # With no triangles no frustum can meet one: every point is fully lit.
    ob = OccluderBounds(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    rng = np.random.default_rng(2)
    pts = rng.uniform(-1, 1, (50, 3))
    poly = np.repeat(np.array([[[0.0, 0, 2], [1, 0, 2], [1, 1, 2], [0, 1, 2]]]), 50, axis=0)
    for k in (3, 4):
        for tri_level in (False, True):
            maybe = ob.frustum_maybe(pts, poly[:, :k], triangles=tri_level)
            assert maybe.shape == (50,) and not maybe.any()
    assert not ob.tiles_maybe(pts, poly[0, :3]).any()
    v, t = box(np.zeros(3), np.full(3, 0.2), 0.0)
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="max_leaves"):
            OccluderBounds(v, t, max_leaves=bad)
