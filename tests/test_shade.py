"""shade_light end to end: integration, culling, determinism, coherence, input checks."""
import numpy as np
import pytest
from lightplane import LightPlaneOccluder, above_points, exact_visible, plane_light

from penumbra.core.integrate.lambert import form_factor
from penumbra.core.light import PolygonLight
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light, unshadowed_light
from penumbra.core.soft_lights import SphereLight
from penumbra.core.visibility.interface import Unoccluded

SQUARE = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
HEX = [[np.cos(a), np.sin(a)] for a in np.arange(6) * np.pi / 3]


def _ids(n):
    return np.arange(n, dtype=np.int64), np.full(n, -1, dtype=np.int64)


def _lambert_of(geom, pts, nrm):
    """Exact form factor of a shapely polygon in z = 0 (exterior minus holes)."""
    polys = [geom] if geom.geom_type == "Polygon" else list(geom.geoms)
    total = np.zeros(len(pts))
    for g in polys:
        for ring, s in [(g.exterior, 1.0)] + [(h, -1.0) for h in g.interiors]:
            xy = np.asarray(ring.coords)[:-1]
            sgn = 1.0 if ring.is_ccw else -1.0
            v = np.column_stack([xy, np.zeros(len(xy))])
            total += s * sgn * form_factor(pts, nrm, np.broadcast_to(v, (len(pts),) + v.shape),
                                           np.full(len(pts), len(v)))
    return total


def _assert_pieces_within_light(pts, nrm, light, occ, settings, q, prev):
    # Without subdivision, so the pieces are the whole answer.
    settings = settings.with_(max_depth=0)
    res = shade_light(pts, nrm, light, occ, settings, q, prev, keep_pieces=True)
    kept = res.pieces
    raw = np.zeros(len(pts))
    f = kept.domains.form_factor(pts[kept.pair_point], nrm[kept.pair_point])
    np.add.at(raw, kept.pair_point, f)
    un = res.unshadowed[:, 0] / light.radiance[0, 0]
    assert np.all(raw >= -1e-12) and np.all(raw <= un * (1 + 1e-12) + 1e-15)
    np.testing.assert_allclose(raw * light.radiance[0, 0], res.shadowed[:, 0], rtol=1e-12, atol=1e-15)


def test_shadowed_matches_exact_lambert_near_light():
    # Points close to the light (strongly varying cosines): Lambert on the
    # algorithm's polygon vs Lambert on shapely's exact polygon.
    light = plane_light(SQUARE, radiance=(2.0, 1.0, 0.5))
    occ = LightPlaneOccluder(polygons=[[(-3, -3), (4, -3), (-3, 4)]])  # case (b), straight outline
    pts, nrm = above_points([[0.3, 0.4], [1.0, 1.0], [1.7, 0.2], [2.5, 2.5]], 0.7)
    q, prev = _ids(len(pts))
    settings = Settings(epsilon=0.01, nu=0.1, mu=0.1, max_depth=0)
    res = shade_light(pts, nrm, light, occ, settings, q, prev)
    exact = _lambert_of(exact_visible(SQUARE, occ), pts, nrm)
    full = _lambert_of(exact_visible(SQUARE, LightPlaneOccluder()), pts, nrm)
    np.testing.assert_allclose(res.unshadowed, full[:, None] * [2.0, 1.0, 0.5], rtol=1e-12)
    # 3 discontinuities, each within eps * L of the truth: dF <= 3 eps L * max |dF/dx| ~ bounded by 0.03 * F
    np.testing.assert_allclose(res.shadowed[:, 0] / 2.0, exact, atol=0.03 * full.max())
    # shade_faces clips shadowed to [0, unshadowed]; the unclipped sum of the
    # algorithm's pieces must already lie there (and match the result), or
    # the clip would be hiding a polygon that overshoots the light.
    _assert_pieces_within_light(pts, nrm, light, occ, settings, q, prev)


def test_culling_one_and_two_sided():
    light = plane_light(SQUARE, one_sided=True)
    pts = np.array([[1.0, 1.0, -1.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    nrm = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, -1.0]])  # behind; horizon; lit
    q, prev = _ids(3)
    vis = Unoccluded()
    res = shade_light(pts, nrm, light, vis, Settings(), q, prev)
    assert res.tests[0] == 0 and res.tests[1] == 0 and res.tests[2] > 0
    assert np.all(res.unshadowed[:2] == 0) and res.unshadowed[2, 0] > 0
    two = plane_light(SQUARE, one_sided=False)
    res2 = shade_light(pts, nrm, two, vis, Settings(), q, prev)
    assert res2.tests[0] > 0 and res2.tests[1] == 0
    np.testing.assert_allclose(res2.unshadowed[0], res2.unshadowed[2])  # |F| from behind
    np.testing.assert_allclose(res2.shadowed, res2.unshadowed)


def _grid(rows, cols):
    x = np.linspace(-0.8, 0.8, cols)
    y = np.linspace(-0.8, 0.8, rows)
    xy = np.array([(xi, yi) for yi in y for xi in x])
    pts, nrm = above_points(xy, 2.0)
    prev = np.array([i - 1 if i % cols else -1 for i in range(rows * cols)], dtype=np.int64)
    return pts, nrm, prev


def _chunked(pts, nrm, light, occ, settings, q, prev, n_chunks, rows, cols):
    outs = []
    bounds = np.linspace(0, rows, n_chunks + 1).astype(int)
    for r0, r1 in zip(bounds[:-1], bounds[1:]):
        s, e = r0 * cols, r1 * cols
        local = np.where(prev[s:e] >= 0, prev[s:e] - s, -1)
        outs.append(shade_light(pts[s:e], nrm[s:e], light, occ, settings, q[s:e], local))
    return (np.concatenate([o.shadowed for o in outs]), np.concatenate([o.tests for o in outs]),
            np.concatenate([o.config for o in outs]))


def test_determinism_and_chunking():
    rows, cols = 64, 5
    pts, nrm, prev = _grid(rows, cols)
    light = plane_light(HEX)
    occ = LightPlaneOccluder(discs=[(0.2, 0.1, 0.45)], polygons=[[(-2, 0.55), (2, 0.55), (2, 0.75), (-2, 0.75)]],
                             height=0.6)
    q = np.arange(len(pts), dtype=np.int64) * 7 + 3
    settings = Settings(max_depth=0)  # the paper's pipeline plus outline refinement (subdivision: test_subdivision)
    a = shade_light(pts, nrm, light, occ, settings, q, prev)
    b = shade_light(pts, nrm, light, occ, settings, q, prev)
    np.testing.assert_array_equal(a.shadowed, b.shadowed)
    np.testing.assert_array_equal(a.tests, b.tests)
    for n_chunks in (1, 7, 64):
        sh, tests, cfg = _chunked(pts, nrm, light, occ, settings, q, prev, n_chunks, rows, cols)
        np.testing.assert_array_equal(sh, a.shadowed)
        np.testing.assert_array_equal(tests, a.tests)
        np.testing.assert_array_equal(cfg, a.config)
    assert len(set((a.config & 7).tolist())) >= 3  # a mix of configurations was exercised
    _assert_pieces_within_light(pts, nrm, light, occ, settings, q, prev)


def test_tdf_coherence_saves_tests():
    # A bar at height 1 between the square light and a row of points at
    # height 3: its shadow band crosses the light's bottom and top edges
    # (two discontinuities each, TDF) and moves smoothly along the row.
    light = plane_light(SQUARE)
    occ = LightPlaneOccluder(polygons=[[(0.9, -5), (1.1, -5), (1.1, 5), (0.9, 5)]], height=1.0)
    xy = np.column_stack([np.linspace(0.5, 1.5, 200), np.full(200, 1.0)])
    pts, nrm = above_points(xy, 3.0)
    q = np.arange(200, dtype=np.int64)
    # The edge sweep alone; nu = 0.25 > the band's t-width 0.15: VS alone may miss it.
    settings = Settings(epsilon=0.005, chord_refinement=0, max_depth=0)
    coherent = shade_light(pts, nrm, light, occ, settings, q, np.arange(200, dtype=np.int64) - 1)
    cold = shade_light(pts, nrm, light, occ, settings, q, np.full(200, -1, dtype=np.int64))
    print("coherence: tests/point", coherent.tests.mean(), "vs", cold.tests.mean())
    assert coherent.tests.sum() < 0.85 * cold.tests.sum()
    ratio_c = coherent.shadowed[:, 0] / coherent.unshadowed[:, 0]
    ratio_0 = cold.shadowed[:, 0] / cold.unshadowed[:, 0]
    exact = np.array([exact_visible(SQUARE, occ, eye=p).area for p in pts]) / 4.0
    # Coherence tracks the thin band from point to point; without it VS
    # (gap nu) sometimes misses it. Where both find it they agree closely.
    assert np.abs(ratio_c - exact).max() < 0.07
    assert np.abs(ratio_c - exact).mean() <= np.abs(ratio_0 - exact).mean()
    both = (ratio_0 < 0.999)
    assert np.median(np.abs(ratio_c - ratio_0)[both]) < 0.01


def test_box_over_square_light_3d():
    from penumbra.dev.analytic_visibility import ConvexPolytopes
    from penumbra.dev.reference import exact_shadow_factor

    v = np.array([[-1, -1, 3.0], [1, -1, 3.0], [1, 1, 3.0], [-1, 1, 3.0]])
    # Emitting downwards: counter-clockwise seen from below.
    light = PolygonLight("sq", v[::-1].copy(), (np.arange(4),), np.ones(3), one_sided=True)
    lo, hi = np.array([-0.4, -0.4, 1.0]), np.array([0.4, 0.4, 1.6])
    box = ConvexPolytopes.box(lo, hi)
    x = np.linspace(-2.5, 2.5, 41)
    pts = np.column_stack([x, 0.3 * np.ones_like(x), np.zeros_like(x)])
    nrm = np.tile([0, 0, 1.0], (len(x), 1))
    q, prev = np.arange(len(x), dtype=np.int64), np.arange(len(x), dtype=np.int64) - 1
    res = shade_light(pts, nrm, light, box, Settings(epsilon=0.02, nu=0.1, mu=0.2, max_depth=0), q, prev)
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
    truth = exact_shadow_factor(pts, nrm, light, [corners])
    ours = res.shadowed[:, 0] / res.unshadowed[:, 0]
    print("box: max |error|", np.abs(ours - truth).max(), "mean", np.abs(ours - truth).mean(),
          "tests/point", res.tests.mean())
    # The paper's polygon alone (chord_refinement=0) cuts a shadow corner
    # that is not MF's point nearest the empty edge: max error ~0.07, mean
    # ~0.03 whatever the tolerances. Chord refinement (the default) follows
    # the outline.
    assert np.abs(ours - truth).max() < 0.03
    assert np.abs(ours - truth).mean() < 0.008


@pytest.mark.parametrize("problem,kwargs", [
    ("NaN", dict(points=np.array([[np.nan, 0, 1.0]]))),
    ("normals", dict(normals=np.zeros((2, 3)))),
    ("shape", dict(query_ids=np.zeros(2, dtype=np.int64))),
    ("EARLIER", dict(prev=np.array([0], dtype=np.int64))),
    ("zero-length", dict(normals=np.zeros((1, 3)))),
])
def test_bad_input_raises(problem, kwargs):
    base = dict(points=np.array([[1.0, 1.0, 1.0]]), normals=np.array([[0, 0, -1.0]]),
                query_ids=np.zeros(1, dtype=np.int64), prev=np.full(1, -1, dtype=np.int64))
    base.update(kwargs)
    with pytest.raises(ValueError, match=problem):
        shade_light(base["points"], base["normals"], plane_light(SQUARE), Unoccluded(), Settings(),
                    base["query_ids"], base["prev"])


def test_empty_input():
    res = shade_light(np.zeros((0, 3)), np.zeros((0, 3)), plane_light(SQUARE), Unoccluded(), Settings(),
                      np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    assert res.shadowed.shape == (0, 3) and res.tests.shape == (0,) and res.config.shape == (0,)
    assert set(res.config_counts) >= {"C000", "C002", "C022", "C222", "C011", "C112", "MF"}
    assert unshadowed_light(np.zeros((0, 3)), np.zeros((0, 3)), plane_light(SQUARE)).shape == (0, 3)


def test_normals_of_any_length_are_taken_as_their_directions():
    # The exact form factor is computed on unit normals; the same normals
    # scaled (as interpolated vertex normals are) must give the same light.
    light = plane_light(SQUARE)
    pts, nrm = above_points([[0.3, 0.4], [1.0, 1.0], [1.7, 0.2], [2.5, 2.5]], 0.7)
    nrm = nrm + [[0.2, 0.0, 0.0], [0.0, -0.3, 0.0], [0.1, 0.1, 0.0], [0.0, 0.0, 0.0]]  # tilted
    unit = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    q, prev = _ids(len(pts))
    full = _lambert_of(exact_visible(SQUARE, LightPlaneOccluder()), pts, unit)
    scaled = unit * np.array([0.3, 2.0, 5.0, 1.0])[:, None]
    res = shade_light(pts, scaled, light, LightPlaneOccluder(), Settings(max_depth=0), q, prev)
    np.testing.assert_allclose(res.unshadowed[:, 0], full, rtol=1e-12)
    np.testing.assert_allclose(unshadowed_light(pts, scaled, light)[:, 0], full, rtol=1e-12)
    # A sphere lamp too, below the points like the square (its cone's form
    # factor uses the normal directly).
    lamp = SphereLight("sphere", [1.0, 1.0, -0.5], 0.25, [1, 1, 1], soft_falloff=False)
    a = shade_light(pts, unit, lamp, LightPlaneOccluder(), Settings(), q, prev)
    b = shade_light(pts, scaled, lamp, LightPlaneOccluder(), Settings(), q, prev)
    assert np.all(a.unshadowed > 0)
    np.testing.assert_allclose(b.unshadowed, a.unshadowed, rtol=1e-12)
    np.testing.assert_allclose(b.shadowed, a.shadowed, rtol=1e-12)
