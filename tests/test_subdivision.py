"""Source subdivision: splitting, convergence with the tolerance, determinism, flags, many lights."""
import numpy as np
import pytest

from penumbra.core.integrate.lambert import form_factor
from penumbra.core.light import PolygonLight
from penumbra.core.parallel.point_baker import PointSet, bake_points
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light, unshadowed_light
from penumbra.core.sources.configurations import SUBDIVIDED
from penumbra.core.sources.subdivision import child_light, split_face
from penumbra.core.visibility.backends import make_visibility
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.procedural_scenes import fig7_scene, merge
from penumbra.dev.reference import exact_shadow_factor


@pytest.mark.parametrize("k", [3, 4, 6])
def test_children_tile_the_face(k):
    ang = 2 * np.pi * np.arange(k) / k
    verts = np.stack([np.cos(ang), np.sin(ang), np.full(k, 2.0)], axis=1)
    light = PolygonLight("l", verts[::-1], (np.arange(k),), np.ones(3))
    child = child_light(light, 0)
    assert len(child.faces) == (4 if k == 3 else k)
    np.testing.assert_allclose(child.area, light.area, rtol=1e-12)
    assert np.all(child.normals @ light.normals[0] > 1 - 1e-12)  # orientation kept
    p = np.array([[0.3, -0.2, 0.0]])
    n = np.array([[0.0, 0.0, 1.0]])
    f = lambda l: sum(form_factor(p, n, l.vertices[fc][None], np.array([len(fc)]))[0] for fc in l.faces)
    np.testing.assert_allclose(f(child), f(light), rtol=1e-12)
    v, faces = split_face(verts)
    assert len(v) == (6 if k == 3 else 2 * k + 1)


def _fig7_box_sphere(n=48):
    sc = fig7_scene("triangle")
    occ = (sc.occluders[0], sc.occluders[2])  # the sphere and the box
    pts, nrm, q, prev = sc.floor_grid(n)
    v, t = merge(occ)
    exact = exact_shadow_factor(pts, nrm, sc.light, [o[0] for o in occ])
    return sc.light, v, t, pts, nrm, q, prev, exact


def _pen_rmse(res, exact):
    sf = res.shadowed.sum(1) / res.unshadowed.sum(1)
    m = (exact > 0.01) & (exact < 0.99)
    return float(np.sqrt(np.mean((sf[m] - exact[m]) ** 2)))


def test_high_preset_error_falls_with_the_tolerance():
    light, v, t, pts, nrm, q, prev, exact = _fig7_box_sphere()
    vis, _ = make_visibility(v, t, "embree")
    ob = OccluderBounds(v, t)
    paper = _pen_rmse(shade_light(pts, nrm, light, vis, Settings.preset("standard"), q, prev), exact)
    errs, tests = [], []
    for tol in (0.5, 0.2, 0.05):
        # Depth and RSB tolerance must follow the outline tolerance down, or
        # their own error floor (~5e-4 at depth 3, epsilon 0.02) shows.
        res = shade_light(pts, nrm, light, vis,
                          Settings.preset("high", subdivision_tolerance=tol, max_depth=4, epsilon=0.01), q, prev,
                          occluder_bounds=ob)
        errs.append(_pen_rmse(res, exact))
        tests.append(res.tests.mean())
        assert res.config_counts["subdivided"] > 0
    assert errs[0] > errs[1] > errs[2], errs
    assert tests[0] < tests[1] < tests[2]
    assert errs[2] < 0.25 * paper, (errs, paper)


def test_chunking_is_bit_identical_with_subdivision():
    sc = fig7_scene("square")
    n = 20
    pts, nrm, q, prev = sc.floor_grid(n)
    v, t = sc.occluder_mesh()
    vis, _ = make_visibility(v, t, "embree")
    ob = OccluderBounds(v, t)
    s = Settings.preset("high")
    outs = [bake_points(PointSet(pts, nrm, q, prev), [sc.light], vis, s, chunk_points=rows * n, occluder_bounds=ob)
            for rows in (1, 7, 64)]
    assert outs[0].config_counts["subdivided"] > 0
    assert np.any(outs[0].config & SUBDIVIDED)
    for o in outs[1:]:
        assert np.array_equal(o.shadowed, outs[0].shadowed)
        assert np.array_equal(o.tests, outs[0].tests)
        assert np.array_equal(o.config, outs[0].config)
        assert o.config_counts == outs[0].config_counts


def test_bounds_face_blocks_do_not_change_the_bake(monkeypatch):
    # The occluder bounds are asked a block of faces at a time (memory): a
    # light of four quads, one face per block, gives the same bake.
    import penumbra.core.sources.subdivision as subdivision

    sc = fig7_scene("square")
    pts, nrm, q, prev = sc.floor_grid(16)
    v, t = sc.occluder_mesh()
    vis, _ = make_visibility(v, t, "embree")
    ob = OccluderBounds(v, t)
    x0, x1, y0, y1, z = -0.6, 0.6, 0.55, 1.75, 2.4
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    grid = np.array([[x, y, z] for y in (y0, ym, y1) for x in (x0, xm, x1)])
    faces = tuple([r * 3 + c, (r + 1) * 3 + c, (r + 1) * 3 + c + 1, r * 3 + c + 1] for r in range(2) for c in range(2))
    light = PolygonLight("four quads", grid, faces, np.full(3, 10.0), one_sided=True)
    s = Settings.preset("standard")

    def bake():
        return shade_light(pts, nrm, light, vis, s, q, prev, occluder_bounds=ob)

    whole = bake()
    monkeypatch.setattr(subdivision, "BOUNDS_PAIR_BLOCK", len(pts))  # one face per block
    asked = []
    tiles_maybe = ob.tiles_maybe

    def counted(points, *args, **kwargs):
        asked.append(len(points))
        return tiles_maybe(points, *args, **kwargs)

    monkeypatch.setattr(ob, "tiles_maybe", counted)
    blocked = bake()
    assert asked and max(asked) <= len(pts)  # the block bounds each call
    assert 0 < whole.tests.sum()
    assert np.array_equal(whole.tests, blocked.tests) and np.array_equal(whole.shadowed, blocked.shadowed)
    # The bounds do settle pairs here (without them every active pair is traced).
    assert whole.tests.sum() < shade_light(pts, nrm, light, vis, s, q, prev).tests.sum()


def test_depth_zero_is_the_papers_algorithm():
    # The paper preset (max_depth 0, no chord refinement) is Sections 2-4
    # and nothing else: shade_light's answer and tests are exactly those of
    # the paper's per-light pipeline run by hand (light_domains, Lambert on
    # its pieces, clipped), so no validation test, subdivision or fallback
    # sample is added. The standard preset on the same points does add
    # them (its tests differ), so the equality below can fail.
    from penumbra.core.sources.polygon_source import light_domains, light_layout
    from penumbra.core.sources.subdivision import face_geometry

    sc = fig7_scene("triangle")
    pts, nrm, q, prev = sc.floor_grid(16)
    v, t = sc.occluder_mesh()
    vis, _ = make_visibility(v, t, "embree")
    paper = Settings.preset("paper")
    a = shade_light(pts, nrm, sc.light, vis, paper, q, prev)
    active, sign, un = face_geometry(pts, nrm, sc.light)
    ld = light_domains(sc.light, light_layout(sc.light), vis, pts, active, q, prev, paper)
    sh = np.zeros_like(un)
    f = ld.domains.form_factor(pts[ld.pair_point], nrm[ld.pair_point]) * sign[ld.pair_point, ld.pair_face]
    np.add.at(sh, (ld.pair_point, ld.pair_face), f)
    np.testing.assert_array_equal(a.tests, ld.tests)
    np.testing.assert_allclose(a.shadowed, np.clip(sh, 0.0, un) @ sc.light.radiance, rtol=1e-12, atol=0.0)
    assert a.config_counts["subdivided"] == 0 and not np.any(a.config & SUBDIVIDED)
    assert a.config_counts["fallback"] == 0
    std = shade_light(pts, nrm, sc.light, vis, Settings.preset("standard"), q, prev)
    assert std.tests.sum() > a.tests.sum()
    # And the paper's answer is close to the exact one on this in-class scene.
    exact = exact_shadow_factor(pts, nrm, sc.light, sc.occluder_vertices)
    print("paper preset penumbra RMSE", _pen_rmse(a, exact))
    assert _pen_rmse(a, exact) < 0.05


def test_weak_light_is_skipped_at_zero_tests():
    sc = fig7_scene("triangle")
    pts, nrm, q, prev = sc.floor_grid(16)
    v, t = sc.occluder_mesh()
    vis, _ = make_visibility(v, t, "embree")
    weak = PolygonLight("weak", sc.light.vertices + [0.0, 0.0, 0.1], sc.light.faces, np.full(3, 1e-3))
    s = Settings.preset("standard", light_threshold=0.01)
    both = bake_points(PointSet(pts, nrm, q, prev), [sc.light, weak], vis, s)
    alone = bake_points(PointSet(pts, nrm, q, prev), [sc.light], vis, s)
    assert np.array_equal(both.tests, alone.tests)  # the weak light costs nothing
    assert np.array_equal(both.shadowed[0], alone.shadowed[0])
    assert np.array_equal(both.shadowed[1], both.unshadowed[1])  # counted unshadowed
    assert both.config_counts["light_skipped"] == len(pts)
    full = bake_points(PointSet(pts, nrm, q, prev), [sc.light, weak], vis, s.with_(light_threshold=0.0))
    assert full.tests.sum() > alone.tests.sum()


def test_each_light_is_skipped_where_it_is_below_the_threshold_of_the_strongest():
    """Two dim lights over opposite halves of the floor: each is skipped
    (unshadowed, no test) exactly where its unshadowed irradiance is below
    light_threshold x the point's strongest light's, and the count adds
    both lights' skipped points."""
    sc = fig7_scene("triangle")
    pts, nrm, q, prev = sc.floor_grid(16)
    v, t = sc.occluder_mesh()
    vis, _ = make_visibility(v, t, "embree")
    x0, x1 = pts[:, 0].min(), pts[:, 0].max()
    dims = []
    for i, x in enumerate((x0, x1)):
        square = np.array([[x - 0.2, -0.2, 0.3], [x + 0.2, -0.2, 0.3], [x + 0.2, 0.2, 0.3], [x - 0.2, 0.2, 0.3]])
        dims.append(PolygonLight(f"dim{i}", square, [[0, 1, 2, 3]], np.full(3, 0.1)))
    lights = [sc.light] + dims
    s = Settings.preset("standard", light_threshold=0.05)
    out = bake_points(PointSet(pts, nrm, q, prev), lights, vis, s)
    un = np.stack([unshadowed_light(pts, nrm, light) for light in lights]).mean(axis=2)  # (L, N)
    below = un < 0.05 * un.max(axis=0)
    assert 0 < below[1].sum() < len(pts) and 0 < below[2].sum() < len(pts)  # each dim light is skipped somewhere
    assert out.config_counts["light_skipped"] == int(below.sum())
    for li in (1, 2):
        assert np.array_equal(out.shadowed[li, below[li]], out.unshadowed[li, below[li]])
    alone = bake_points(PointSet(pts, nrm, q, prev), [sc.light], vis, s)
    both_skipped = below[1] & below[2]
    assert np.array_equal(out.tests[both_skipped], alone.tests[both_skipped])  # a skipped light costs no test
    assert out.tests[~both_skipped].sum() > alone.tests[~both_skipped].sum()
