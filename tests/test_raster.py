"""core/points/raster.py: coverage, texel-centre positions, conservative edges, the
TDF row order (prev), UV islands, bake-margin dilation and UV diagnostics."""
import numpy as np
import pytest
import shapely

from penumbra.core.points import raster


def quad(u0, v0, u1, v1, z=0.0):
    """Two CCW triangles covering [u0,u1]x[v0,v1]; positions = (u, v, z)."""
    uv = np.array([[[u0, v0], [u1, v0], [u1, v1]], [[u0, v0], [u1, v1], [u0, v1]]], float)
    pos = np.concatenate([uv, np.full((2, 3, 1), z)], axis=2)
    return uv, pos


def up(n):
    return np.tile([0.0, 0.0, 1.0], (n, 3, 1))


def test_unit_quad_covers_every_texel_at_its_centre():
    uv, pos = quad(0, 0, 1, 1)
    pos = pos * [2.0, 3.0, 1.0]  # positions need not equal the UVs
    w, h = 16, 8
    ts = raster.rasterize(uv, pos, up(2), (w, h))
    assert len(ts) == w * h and ts.coverage_mask.all() and ts.inside.all()
    x, y = ts.xy.T
    np.testing.assert_allclose(ts.points, np.stack([(x + 0.5) / w * 2, (y + 0.5) / h * 3, 0 * x], 1), atol=1e-12)
    np.testing.assert_allclose(ts.normals, np.tile([0, 0, 1.0], (w * h, 1)))
    # Sorted row by row, left to right; query ids are y * w + x.
    np.testing.assert_array_equal(ts.query_ids, np.arange(w * h))
    np.testing.assert_array_equal(ts.xy, np.stack(np.divmod(np.arange(w * h), w)[::-1], 1))
    assert ts.n_islands == 1 and set(ts.face.tolist()) == {0, 1}


def test_prev_chain_follows_rows():
    uv, pos = quad(0, 0, 1, 1)
    ts = raster.rasterize(uv, pos, up(2), (8, 4))
    x = ts.xy[:, 0]
    np.testing.assert_array_equal(ts.prev, np.where(x == 0, -1, np.arange(len(ts)) - 1))


TRI = np.array([[[0.1, 0.1], [0.9, 0.22], [0.33, 0.87]]])


def _tri_pos(uv):
    return np.concatenate([uv, np.zeros(uv.shape[:2] + (1,))], axis=2)


def test_triangle_coverage_matches_centres_inside_and_area():
    w = h = 128
    ts = raster.rasterize(TRI, _tri_pos(TRI), up(1), (w, h), conservative=False)
    poly = shapely.Polygon(TRI[0] * [w, h])
    X, Y = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    expected = shapely.contains_xy(poly, X, Y)
    np.testing.assert_array_equal(ts.coverage_mask, expected)
    assert abs(len(ts) - poly.area) < poly.length  # area within a perimeter of texels
    np.testing.assert_allclose(ts.points[:, :2], (ts.xy + 0.5) / [w, h], atol=1e-12)
    # A mirrored (clockwise) copy covers the same texels.
    cw = TRI[:, ::-1]
    np.testing.assert_array_equal(raster.rasterize(cw, _tri_pos(cw), up(1), (w, h), conservative=False).coverage_mask,
                                  expected)


def test_conservative_adds_exactly_the_overlapping_edge_texels():
    w = h = 64
    ts = raster.rasterize(TRI, _tri_pos(TRI), up(1), (w, h), conservative=True)
    poly = shapely.Polygon(TRI[0] * [w, h])
    X, Y = np.meshgrid(np.arange(w), np.arange(h))
    boxes = shapely.box(X, Y, X + 1, Y + 1)
    expected = shapely.area(shapely.intersection(boxes, poly)) > 1e-9
    np.testing.assert_array_equal(ts.coverage_mask, expected)
    edge = ~ts.inside
    assert edge.sum() > 0
    # Edge texels get the triangle's point nearest to their centre.
    centres = ts.xy[edge] + 0.5
    pts = ts.points[edge, :2] * [w, h]
    d_expected = shapely.distance(shapely.points(centres), poly)
    np.testing.assert_allclose(np.linalg.norm(pts - centres, axis=1), d_expected, atol=1e-9)
    assert np.all(shapely.distance(shapely.points(pts), poly.exterior) < 1e-9)
    # Centre texels keep their exact centre points.
    np.testing.assert_allclose(ts.points[~edge, :2], (ts.xy[~edge] + 0.5) / [w, h], atol=1e-12)


def test_two_islands_ids_and_prev_breaks():
    # Island A: u in [0, .5]; island B: u in [.5, 1], same UV edge at u = .5
    # but different geometry (z = 1): not connected.
    uva, pa = quad(0, 0, 0.5, 1)
    uvb, pb = quad(0.5, 0, 1, 1, z=1.0)
    uv, pos = np.concatenate([uva, uvb]), np.concatenate([pa, pb])
    ts = raster.rasterize(uv, pos, up(4), (8, 2))
    np.testing.assert_array_equal(ts.triangle_island, [0, 0, 1, 1])
    assert ts.n_islands == 2
    x = ts.xy[:, 0]
    np.testing.assert_array_equal(ts.island, (x >= 4).astype(int))
    expected_prev = np.where((x == 0) | (x == 4), -1, np.arange(len(ts)) - 1)
    np.testing.assert_array_equal(ts.prev, expected_prev)
    np.testing.assert_allclose(ts.points[:, 2], (x >= 4).astype(float))
    # Islands given by the caller (e.g. from mesh topology) are used as is.
    joined = raster.rasterize(uv, pos, up(4), (8, 2), islands=np.zeros(4, int))
    assert joined.n_islands == 1 and np.count_nonzero(joined.prev == -1) == 2
    with pytest.raises(ValueError, match="islands"):
        raster.rasterize(uv, pos, up(4), (8, 2), islands=np.zeros(3, int))


def test_gap_breaks_prev_and_islands_share_vertices():
    # Two quads with an empty column between them (16 wide: texels 0-5, 8-15).
    uva, pa = quad(0, 0, 6 / 16, 1)
    uvb, pb = quad(0.5, 0, 1, 1)
    ts = raster.rasterize(np.concatenate([uva, uvb]), np.concatenate([pa, pb]), up(4), (16, 1), conservative=False)
    x = ts.xy[:, 0]
    assert set(x.tolist()) == set(range(6)) | set(range(8, 16))
    assert np.all(ts.prev[(x == 0) | (x == 8)] == -1)
    # A fan of triangles sharing only one vertex is one island.
    fan = np.array([[[0.5, 0.5], [0.9, 0.5], [0.9, 0.9]], [[0.5, 0.5], [0.1, 0.1], [0.4, 0.1]]])
    np.testing.assert_array_equal(raster.triangle_islands(fan, _tri_pos(fan)), [0, 0])


def test_batches_give_the_same_result(monkeypatch):
    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 1, (40, 3, 2))
    pos = _tri_pos(uv)
    nrm = rng.normal(size=(40, 3, 3))
    one = raster.rasterize(uv, pos, nrm, (48, 40))
    monkeypatch.setattr(raster, "_BATCH", 257)
    monkeypatch.setattr(raster, "_ROWS", 7)  # groups of a few triangles' rows
    many = raster.rasterize(uv, pos, nrm, (48, 40))
    for f in ("xy", "points", "normals", "face", "prev", "island", "coverage_mask", "query_ids"):
        np.testing.assert_array_equal(getattr(one, f), getattr(many, f), err_msg=f)
    np.testing.assert_allclose(np.linalg.norm(one.normals, axis=1), 1.0)
    # Overlapping random triangles: a texel is marked "not inside" (nearest
    # point) only when no triangle contains its centre.
    union = shapely.union_all([shapely.Polygon(t * [48, 40]) for t in uv])
    centres = one.xy + 0.5
    contained = shapely.contains_xy(union, centres[:, 0], centres[:, 1])
    assert np.all(one.inside[contained]) and not np.any(one.inside[~contained & (shapely.distance(
        shapely.points(centres), union.boundary) > 1e-6)])


@pytest.mark.parametrize("conservative", [True, False])
def test_many_triangles_cover_exactly_their_texels(conservative):
    # A soup of large, tiny, sliver, axis-parallel and off-image triangles on
    # a non-square map, against shapely: texel centres inside a triangle, or
    # texel squares overlapping one (conservative).
    rng = np.random.default_rng(11)
    big = rng.uniform(-0.3, 1.3, (12, 3, 2))
    tiny = rng.uniform(0, 1, (12, 1, 2)) + rng.uniform(-0.02, 0.02, (12, 3, 2))
    a = rng.uniform(0, 1, (12, 1, 2))
    d = rng.uniform(-0.6, 0.6, (12, 1, 2))
    sliver = np.concatenate([a, a + d, a + 1.01 * d + rng.uniform(-0.01, 0.01, (12, 1, 2))], axis=1)
    flat = rng.uniform(0, 1, (12, 3, 2))
    flat[:, 1, 1] = flat[:, 0, 1]  # an edge along a texel row
    uv = np.concatenate([big, tiny, sliver, flat])
    w, h = 53, 37
    ts = raster.rasterize(uv, _tri_pos(uv), up(len(uv)), (w, h), conservative=conservative)
    polys = [shapely.Polygon(t * [w, h]) for t in uv]
    X, Y = np.meshgrid(np.arange(w), np.arange(h))
    if conservative:
        boxes = shapely.box(X, Y, X + 1, Y + 1)
        expected = np.any([shapely.area(shapely.intersection(boxes, p)) > 1e-9 for p in polys], axis=0)
    else:
        expected = np.any([shapely.contains_xy(p, X + 0.5, Y + 0.5) for p in polys], axis=0)
    np.testing.assert_array_equal(ts.coverage_mask, expected)


@pytest.mark.parametrize("spread", [3, 10 ** 7])
def test_one_candidate_per_texel_is_the_nearest_then_the_lowest_triangle(spread):
    # Against a direct definition, with contested keys, tied distances and
    # keys close together (a table over their range) or far apart (a sort).
    from penumbra.core.points.raster import _best_per_texel

    rng = np.random.default_rng(5)
    n = 3000
    key = rng.integers(0, n // 3, n) * spread
    dist = rng.choice([0.0, 0.25, 0.5], n)
    tri = rng.permutation(n)
    extra = rng.normal(size=(n, 3))
    k, d, t, e = _best_per_texel(key, dist, tri, extra)
    best = {}
    for i in range(n):
        if key[i] not in best or (dist[i], tri[i]) < (dist[best[key[i]]], tri[best[key[i]]]):
            best[key[i]] = i
    want = [best[kk] for kk in sorted(best)]
    assert len(want) < n  # some keys are contested
    assert k.tolist() == key[want].tolist() and t.tolist() == tri[want].tolist()
    assert np.array_equal(d, dist[want]) and np.array_equal(e, extra[want])


def test_dilate_fills_margin_and_not_beyond():
    img = np.zeros((21, 21, 2), np.float32)
    mask = np.zeros((21, 21), bool)
    img[10, 10] = (0.25, 0.75)
    mask[10, 10] = True
    out, grown = raster.dilate(img, mask, 3, return_mask=True)
    inside = np.zeros((21, 21), bool)
    inside[7:14, 7:14] = True
    np.testing.assert_array_equal(grown, inside)
    np.testing.assert_allclose(out[inside], np.tile([0.25, 0.75], (49, 1)))
    assert np.all(out[~inside] == 0)
    assert raster.dilate(img, mask, 0).tolist() == img.tolist()
    # Averages of the filled neighbours; 2-D images work too.
    flat = np.array([[1.0, 0.0, 3.0]])
    np.testing.assert_allclose(raster.dilate(flat, np.array([[True, False, True]]), 1), [[1.0, 2.0, 3.0]])


def test_overlap_detection_and_out_of_range():
    a, _ = quad(0, 0, 0.5, 1)
    b, _ = quad(0.25, 0, 0.75, 1)
    assert raster.uv_overlap_fraction(a, (64, 64)) == 0.0  # shared diagonal is not overlap
    assert raster.uv_overlap_fraction(np.concatenate([a, a]), (64, 64)) == 1.0
    np.testing.assert_allclose(raster.uv_overlap_fraction(np.concatenate([a, b]), (64, 64)), 1 / 3)
    # A sliver whose box holds texel centres, none of them in it: nothing
    # is covered, so nothing overlaps.
    sliver = np.array([[[0.05, 0.05], [0.95, 0.2], [0.95, 0.21]]])
    assert raster.uv_overlap_fraction(sliver, (8, 8)) == 0.0
    c, _ = quad(0.5, 0, 1.2, 1)
    np.testing.assert_array_equal(raster.uv_out_of_range(np.concatenate([a, c])), [False, False, True, True])
    # Parts outside [0, 1] are simply not baked.
    ts = raster.rasterize(c, _tri_pos(c), up(2), (10, 10))
    assert ts.coverage_mask[:, 5:].all() and not ts.coverage_mask[:, :5].any()


def test_offset_points_and_validation():
    p = np.zeros((2, 3))
    n = np.array([[0, 0, 1.0], [1.0, 0, 0]])
    np.testing.assert_allclose(raster.offset_points(p, n, 100.0), n * 1e-3)
    assert raster.scene_scale(np.array([[0, 0, 0], [3, 4, 0.0]])) == 5.0
    with pytest.raises(ValueError, match="scale"):
        raster.offset_points(p, n, 0.0)
    uv, pos = quad(0, 0, 1, 1)
    with pytest.raises(ValueError, match="resolution"):
        raster.rasterize(uv, pos, up(2), (0, 4))
    with pytest.raises(ValueError, match="uv must be"):
        raster.rasterize(uv[..., :1], pos, up(2), (4, 4))
    with pytest.raises(ValueError, match="NaN"):
        raster.rasterize(uv * np.nan, pos, up(2), (4, 4))
    with pytest.raises(ValueError, match="margin"):
        raster.rasterize(uv, pos, up(2), (4, 4), margin=-1)
    empty = raster.rasterize(np.zeros((0, 3, 2)), np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), (4, 4))
    assert len(empty) == 0 and not empty.coverage_mask.any()
    ts = raster.rasterize(uv, pos, up(2), (4, 4), margin=2)
    assert ts.scatter(np.ones(len(ts))).shape == (4, 4) and ts.dilate(np.ones((4, 4))).shape == (4, 4)


def test_bands_of_rows_are_the_full_raster_cut_in_pieces():
    from penumbra.core.points.raster import rasterize

    rng = np.random.default_rng(7)
    uv = rng.uniform(0.05, 0.95, (40, 3, 2))
    pos = np.concatenate([uv, np.zeros((40, 3, 1))], axis=2)
    nrm = np.tile([0.0, 0.0, 1.0], (40, 3, 1))
    full = rasterize(uv, pos, nrm, (37, 29))
    parts = [rasterize(uv, pos, nrm, (37, 29), rows=(r0, min(29, r0 + 6))) for r0 in range(0, 29, 6)]
    assert np.array_equal(np.concatenate([p.xy for p in parts]), full.xy)
    assert np.array_equal(np.concatenate([p.points for p in parts]), full.points)
    # prev links point inside each band, to the same neighbours as in the full raster
    offsets = np.cumsum([0] + [len(p) for p in parts[:-1]])
    prev = np.concatenate([np.where(p.prev >= 0, p.prev + o, -1) for p, o in zip(parts, offsets)])
    assert np.array_equal(prev, full.prev)


def test_texel_centres_on_a_shared_edge_are_covered_once():
    # At 8 x 8 the quad's diagonal u = v runs through 8 texel centres: each
    # belongs to one of the two triangles (on the edge counts as inside).
    uv, pos = quad(0, 0, 1, 1)
    ts = raster.rasterize(uv, pos, up(2), (8, 8), conservative=False)
    assert len(ts) == 64 and ts.coverage_mask.all() and ts.inside.all()
    assert len(np.unique(ts.xy, axis=0)) == 64


def test_islands_split_at_uv_seams_and_join_where_uv_and_position_are_shared():
    # Two triangles sharing an edge in space: one island where their UVs share
    # it too, two where the UVs are cut apart there (a seam).
    uv, pos = quad(0.1, 0.1, 0.4, 0.4)
    np.testing.assert_array_equal(raster.triangle_islands(uv, pos), [0, 0])
    seam = uv.copy()
    seam[1] += [0.5, 0.0]
    np.testing.assert_array_equal(raster.triangle_islands(seam, pos), [0, 1])
    np.testing.assert_array_equal(raster.triangle_islands(seam), [0, 1])


def test_zero_normals_fall_back_to_the_geometric_normal():
    # A triangle in the plane x = 0 whose corner normals are all zero: its
    # texels get the face normal, (V1 - V0) x (V2 - V0) normalised = +x.
    uv = np.array([[[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]]])
    pos = np.array([[[0.0, 0.1, 0.1], [0.0, 0.9, 0.1], [0.0, 0.1, 0.9]]])
    ts = raster.rasterize(uv, pos, np.zeros((1, 3, 3)), (16, 16))
    assert len(ts) > 0
    np.testing.assert_allclose(ts.normals, np.tile([1.0, 0.0, 0.0], (len(ts), 1)))


def test_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match="mask shape"):
        raster.dilate(np.zeros((4, 4)), np.zeros((5, 5), bool), 2)
    with pytest.raises(ValueError, match="mask shape"):
        raster.dilate(np.zeros((4, 4)), np.zeros((3, 3), bool), 2)
    with pytest.raises(ValueError, match="points and normals"):
        raster.offset_points(np.zeros((3, 3)), np.zeros((2, 3)), 1.0)
    with pytest.raises(ValueError, match="points and normals"):
        raster.offset_points(np.zeros((2, 3)), np.zeros((3, 3)), 1.0)
