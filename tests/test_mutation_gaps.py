"""Tests written where mutation testing (bench/mutation.py, docs/mutation.md)
showed a change to core/ that no test noticed. Each asserts against an
independent reference: a direct definition, an exact answer, or a bound.
"""
import numpy as np
import pytest
from test_finders import IntervalsOnX, make_probe

from penumbra.core.finders.edge_sweep import sweep_edges
from penumbra.core.finders.rsb import rsb
from penumbra.core.finders.tdf import NO_STATE, tdf


def sequential_sweep(lo, hi, prev, eps, nu, seed=0):
    """The paper's sweep, one segment after another in row order: RSB where
    the ends differ, TDF from the previous pixel's final state where they
    agree (Section 2.2). The definition sweep_edges's speculate-and-repair
    rounds must reproduce exactly."""
    m = lo.size
    vis = IntervalsOnX(lo[:, None], hi[:, None])
    probe = make_probe(vis, m, seed=seed)
    v0 = ~((0.0 >= lo) & (0.0 <= hi))
    v1 = ~((1.0 >= lo) & (1.0 <= hi))
    count = np.full(m, NO_STATE, dtype=np.int64)
    p = np.full((m, 2), np.nan)
    for i in range(m):
        idx = np.array([i])
        if v0[i] != v1[i]:
            count[i] = 1
            p[i, 0] = rsb(probe, idx, np.zeros(1), np.ones(1), v0[idx], eps)[0]
        else:
            j = prev[i]
            pc = np.array([count[j] if j >= 0 else NO_STATE])
            pp = p[j][None] if j >= 0 else np.full((1, 2), np.nan)
            pv = np.array([v0[j] if j >= 0 else False])
            c, q = tdf(probe, idx, v0[idx], pc, pp, pv, nu, eps)
            count[i], p[i] = c[0], q[0]
    return count, p, probe.tests.copy()


def _rows_with_everything(rows, cols, seed):
    """Rows of an occluded interval that drifts across the segment, enters
    and leaves through either end, vanishes and comes back: every TDF
    coherence case (P = 0, 1, 2) and RSB segments inside TDF chains."""
    rs = np.random.default_rng(seed)
    t = np.linspace(-1.2, 1.2, cols)[None, :]
    centre = 0.5 + rs.uniform(0.5, 1.0, rows)[:, None] * t * rs.choice([-1, 1], rows)[:, None]
    half = rs.uniform(0.04, 0.3, rows)[:, None] * (1 + 0.5 * np.sin(7 * t + rs.uniform(0, 6, rows)[:, None]))
    gone = rs.random((rows, cols)) < 0.08
    lo = np.where(gone, 5.0, centre - half).ravel()
    hi = np.where(gone, 5.5, centre + half).ravel()
    prev = np.arange(rows * cols) - 1
    prev[::cols] = -1
    return lo, hi, prev


@pytest.mark.parametrize("seed", [0, 1])
def test_batched_sweep_is_the_sequential_sweep(seed):
    lo, hi, prev = _rows_with_everything(24, 40, seed)
    vis = IntervalsOnX(lo[:, None], hi[:, None])
    probe = make_probe(vis, lo.size, seed=seed)
    v0 = ~((0.0 >= lo) & (0.0 <= hi))
    v1 = ~((1.0 >= lo) & (1.0 <= hi))
    count, p = sweep_edges(probe, v0, v1, prev, 0.05, 0.25)
    count_s, p_s, tests_s = sequential_sweep(lo, hi, prev, 0.05, 0.25, seed=seed)
    assert np.array_equal(count, count_s)
    assert np.array_equal(p, p_s, equal_nan=True)
    assert np.array_equal(probe.tests, tests_s)
    # Speculate and repair wastes only what speculation got wrong: round one
    # assumes a TDF predecessor found nothing, so exactly the TDF segments
    # whose TDF predecessor found two discontinuities are recomputed, each
    # once, re-spending the tests of their P = 0 run.
    double = v0 == v1
    parent_double = (prev >= 0) & double & double[np.maximum(prev, 0)]
    wrong_guess = np.flatnonzero(parent_double & (count_s[np.maximum(prev, 0)] == 2))
    probe0 = make_probe(vis, lo.size, seed=seed)
    k = wrong_guess.size
    tdf(probe0, wrong_guess, v0[wrong_guess], np.full(k, NO_STATE), np.full((k, 2), np.nan), np.zeros(k, bool),
        0.25, 0.05)
    assert k > 20
    assert probe.redone == int(probe0.tests[wrong_guess].sum())
    # The scenario reaches every coherence case.
    pc = np.where(prev >= 0, count_s[np.maximum(prev, 0)], NO_STATE)
    tdf_seg = v0 == v1
    for case in (0, 1, 2):
        assert np.any(tdf_seg & (pc == case))


def test_a_sweep_that_starts_with_an_rsb_segment_hands_its_state_on():
    # The very first segment (index 0) has one discontinuity (RSB); the TDF
    # segments after it start from that state (P = 1), as the sequential
    # sweep does: index 0 is a predecessor like any other.
    lo = np.array([0.45, 0.42, 0.40, 0.43, 0.47, 0.50])
    hi = np.array([3.00, 0.47, 0.46, 0.50, 0.55, 0.58])
    prev = np.arange(lo.size) - 1
    vis = IntervalsOnX(lo[:, None], hi[:, None])
    probe = make_probe(vis, lo.size)
    v0 = ~((0.0 >= lo) & (0.0 <= hi))
    v1 = ~((1.0 >= lo) & (1.0 <= hi))
    assert v0[0] != v1[0] and np.all(v0[1:] == v1[1:])
    count, p = sweep_edges(probe, v0, v1, prev, 0.02, 0.25)
    count_s, p_s, tests_s = sequential_sweep(lo, hi, prev, 0.02, 0.25)
    assert count_s[0] == 1 and np.any(count_s[1:] == 2)
    assert np.array_equal(count, count_s)
    assert np.array_equal(p, p_s, equal_nan=True)
    assert np.array_equal(probe.tests, tests_s)


def test_voronoi_search_gives_up_only_below_nu():
    # Section 2.2: VS gives up when the largest gap is below nu, so a gap of
    # exactly nu is still halved. First probe at 1/2, nu = 1/4, nothing to
    # find: 1/2, then 1/4 and 3/4 (gaps of exactly 1/4), then the four
    # eighths (gaps 1/8): 7 probes.
    from penumbra.core.finders.voronoi_search import voronoi_search
    from penumbra.core.rng import Stream

    m = 3
    probe = make_probe(IntervalsOnX(np.full((m, 1), 5.0), np.full((m, 1), 6.0)), m)
    uniform = probe.uniform
    probe.uniform = lambda idx, stream, *a: (np.full(np.shape(idx), 0.5) if stream == Stream.VS_FIRST
                                             else uniform(idx, stream, *a))
    found, _ = voronoi_search(probe, np.arange(m), np.zeros(m), np.ones(m), np.ones(m, bool), 0.25)
    assert not found.any()
    assert probe.tests.tolist() == [7] * m


@pytest.mark.parametrize("width_eps", [2.5, 3.5, 5.0, 9.0])
def test_rsb_worst_case_steps_are_reached(width_eps):
    # max_rsb_steps is RSB's worst case (the random first probe, then
    # halving until the bracket is below 2 eps): over many random first
    # probes and discontinuity positions the most tests spent equals it.
    from penumbra.core.finders.rsb import max_rsb_steps

    eps = 0.01
    w = width_eps * eps
    m = 4000
    d = np.random.default_rng(1).uniform(0.0, w, m)
    vis = IntervalsOnX(d[:, None], np.full((m, 1), 2.0))  # occluded from d on
    probe = make_probe(vis, m)
    rsb(probe, np.arange(m), np.zeros(m), np.full(m, w), np.ones(m, bool), eps)
    assert probe.tests.max() == max_rsb_steps(w, eps)
    assert max_rsb_steps(1.9 * eps, eps) == 0


def test_cubature_refuses_a_degenerate_emitter():
    from penumbra.core.integrate.cubature import form_factor_cubature

    p = np.array([[0.0, 0.0, 0.0]])
    n = np.array([[0.0, 0.0, 1.0]])
    collinear = np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]]])
    with pytest.raises(ValueError, match="degenerate"):
        form_factor_cubature(p, n, collinear, 3)
    good = np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]])
    with pytest.raises(ValueError, match="non-zero"):
        form_factor_cubature(p, n, good, 3, emitter_normals=np.zeros(3))


def test_lambert_refuses_negative_vertex_counts():
    from penumbra.core.integrate.lambert import form_factor

    p = np.zeros((2, 3))
    n = np.tile([0.0, 0.0, 1.0], (2, 1))
    poly = np.tile(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]), (2, 1, 1))
    for bad in ([3, -1], [3, 4]):
        with pytest.raises(ValueError, match="counts must lie in"):
            form_factor(p, n, poly, np.array(bad))


def test_light_degeneracy_is_judged_relative_to_the_face_size():
    # A zero-area face is refused by its area against its own size squared,
    # so a 0.1 micron light is a light and a 10 km x 0.1 nm sliver is not.
    from penumbra.core.light import PolygonLight

    tiny = np.array([[0.0, 0.0, 0.0], [1e-7, 0.0, 0.0], [0.0, 1e-7, 0.0]])
    light = PolygonLight("tiny", tiny, ([0, 1, 2],), np.ones(3))
    assert light.areas[0] == pytest.approx(0.5e-14, rel=1e-9)
    sliver = np.array([[0.0, 0.0, 0.0], [1e4, 0.0, 0.0], [0.0, 1e-10, 0.0]])
    with pytest.raises(ValueError, match="degenerate"):
        PolygonLight("sliver", sliver, ([0, 1, 2],), np.ones(3))


@pytest.mark.parametrize("name, value", [("epsilon", 0.0), ("nu", 1.0), ("mu", -0.1), ("mf_inner_ratio", float("nan")),
                                         ("epsilon", "0.05")])
def test_settings_refuse_tolerances_outside_0_1(name, value):
    from penumbra.core.settings import Settings

    with pytest.raises(ValueError, match=f"{name} must be a number in \\(0, 1\\)"):
        Settings(**{name: value})


@pytest.mark.parametrize("value", [1.0, 1.5, -0.01])
def test_settings_refuse_a_light_threshold_outside_0_1(value):
    from penumbra.core.settings import Settings

    with pytest.raises(ValueError, match="light_threshold must be in"):
        Settings(light_threshold=value)


def test_high_preset_follows_one_knob():
    # The high preset's subdivision tolerance drives its depth limit and
    # RSB's tolerance (settings.py): a quarter of the default tolerance
    # (0.1 -> 0.025) is two more levels (each level splits a face in four)
    # and half the RSB tolerance (eps ~ sqrt(tolerance)); the limits clip.
    from penumbra.core.settings import Settings

    base = Settings.preset("high")
    quarter = Settings.preset("high", subdivision_tolerance=0.025)
    assert (base.max_depth, base.epsilon) == (3, 0.005)
    assert quarter.max_depth == base.max_depth + 2
    assert quarter.epsilon == pytest.approx(base.epsilon / 2)
    tiny = Settings.preset("high", subdivision_tolerance=1e-9)
    assert (tiny.max_depth, tiny.epsilon) == (6, 0.001)
    coarse = Settings.preset("high", subdivision_tolerance=0.4)
    assert (coarse.max_depth, coarse.epsilon) == (3, 0.005)
    # Only the high preset has the knob: elsewhere the override is just a field.
    std = Settings.preset("standard", subdivision_tolerance=0.025)
    assert (std.max_depth, std.epsilon, std.subdivision_tolerance) == (2, 0.01, 0.025)


@pytest.mark.parametrize("res", [(65537, 4), (4, 65537), (0, 4), (4.5, 4)])
def test_raster_resolution_limits(res):
    # Lightmap sides lie in [1, 65536] (the raster's stated limit); the
    # check is shared by rasterize and uv_overlap_fraction.
    from penumbra.core.points.raster import uv_overlap_fraction

    uv = np.array([[[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]]])
    with pytest.raises(ValueError, match=r"in \[1, 65536\]"):
        uv_overlap_fraction(uv, res)


def test_mf_count_counts_minimum_finding_only():
    # config_counts["MF"] counts the (point, triangle) pairs where Minimum
    # Finding inserted a point: none when it is switched off (the paper's
    # Fig. 2 comparison), however many pairs carry discontinuities.
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from robustness_scenes import multi_convex

    from penumbra.core.settings import Settings
    from penumbra.core.shade import shade_light
    from penumbra.core.visibility.backends import make_visibility

    sc = multi_convex(12)
    vis, _ = make_visibility(sc.vertices, sc.triangles, "embree")
    paper = Settings.preset("paper")
    off = shade_light(sc.points, sc.normals, sc.light, vis, paper, sc.query_ids, sc.prev, minimum_finding=False)
    on = shade_light(sc.points, sc.normals, sc.light, vis, paper, sc.query_ids, sc.prev)
    with_disc = sum(off.config_counts[k] for k in ("C002", "C022", "C222", "C011", "C112"))
    assert with_disc > 20
    assert off.config_counts["MF"] == 0
    assert 0 < on.config_counts["MF"] < sum(on.config_counts[k] for k in ("C002", "C022", "C222", "C011", "C112"))


@pytest.mark.parametrize("band", ["empty_e01", "empty_e12", "empty_e20"])
def test_c022_with_each_edge_empty(band):
    # C022's rotation puts its empty edge in place; the paper-algorithm
    # tests' C022 outlines all leave e12 empty. A straight band across the
    # two other edges, for each choice of the empty edge, against shapely.
    from shapely.geometry import Polygon
    from test_paper_algorithm import (
        PAPER,
        TRI,
        LightPlaneOccluder,
        _pair_polygons_match,
        _points,
        exact_visible,
        plane_light,
        rsb_area_bound,
        visible_area_per_point,
    )

    from penumbra.core.sources.configurations import Config

    polys = {"empty_e01": [(-1, 0.8), (3, 0.8), (3, 1.4), (-1, 1.4)],  # crosses e12 and e20 (gaps wider than nu)
             "empty_e12": [(-3, 3.5), (3.5, -3), (4, -3), (-3, 4)],  # crosses e01 and e20
             "empty_e20": [(0.8, -1), (1.4, -1), (1.4, 3), (0.8, 3)]}  # crosses e01 and e12
    occ = LightPlaneOccluder(polygons=[polys[band]])
    pts, nrm = _points()
    area, res = visible_area_per_point(plane_light(TRI), occ, PAPER, pts, nrm)
    assert np.all((res.config & 7) == Config.C022)
    visible = exact_visible(TRI, occ)
    bound = rsb_area_bound(TRI, Polygon(TRI).difference(visible), PAPER.epsilon) + 1e-12
    assert np.abs(area - visible.area).max() <= bound
    _pair_polygons_match(res.pieces, occ, PAPER.epsilon)


@pytest.mark.parametrize("rot", [0, 1, 2])
def test_c022_curved_outline_under_each_vertex_labelling(rot):
    # The disc of test_c022_curved_outline_disc near the corner (0, 0), with
    # the triangle's vertices relabelled so that corner is v0, v1 or v2 (the
    # empty edge e12, e20 or e01): Minimum Finding must run on the right
    # edges whatever the labelling. Measured over 128 points: MF is used at
    # about 96 % of them and cuts the chord polygon's mean area error
    # (about 0.36) to about 0.145, for every labelling alike.
    from test_paper_algorithm import (
        MF_USED,
        PAPER,
        TRI,
        LightPlaneOccluder,
        _points,
        exact_visible,
        plane_light,
        visible_area_per_point,
    )

    from penumbra.core.sources.configurations import Config

    tri = TRI[-rot:] + TRI[:-rot] if rot else TRI
    occ = LightPlaneOccluder(discs=[(0.35, 0.35, 0.45)])
    pts, nrm = _points(128, seed=3)
    area, res = visible_area_per_point(plane_light(tri), occ, PAPER, pts, nrm)
    area_no, _ = visible_area_per_point(plane_light(tri), occ, PAPER, pts, nrm, minimum_finding=False)
    exact = exact_visible(tri, occ).area
    assert np.all((res.config & 7) == Config.C022)
    assert np.mean((res.config & MF_USED) != 0) > 0.9
    err, err_no = np.abs(area - exact).mean(), np.abs(area_no - exact).mean()
    assert err_no > 0.3 and err < 0.5 * err_no


def _fallback_scene(n=48, angle_z=0.0, normal=(0.0, 0.0, 1.0)):
    from penumbra.core.light import PolygonLight
    from penumbra.core.visibility.backends import make_visibility
    from penumbra.dev.procedural_scenes import box

    # A 1 x 1 quad light 0.6 above the floor, points off to one side (the
    # geometry term varies several-fold across the light), a box hiding the
    # light's near half from most of them.
    c = np.array([[0.0, 0.0, 0.6], [0.0, 1.0, 0.6], [1.0, 1.0, 0.6], [1.0, 0.0, 0.6]])  # normal -z
    light = PolygonLight("quad", c, ([0, 1, 2, 3],), np.ones(3), one_sided=True)
    occ = box((-0.15, 0.5, 0.35), (0.3, 1.6, 0.05), angle_z)
    vis, _ = make_visibility(*occ, "embree")
    x = np.linspace(-0.9, -0.3, n)
    pts = np.stack([x, np.full(n, 0.5), np.zeros(n)], axis=1)
    nrm = np.tile(np.asarray(normal) / np.linalg.norm(normal), (n, 1))
    return light, occ, vis, pts, nrm


def test_fallback_estimates_the_exact_visible_fraction():
    # The depth limit's fallback is a ratio estimator (jittered samples
    # weighted by the geometry term over its exact sum) of the face's
    # visible fraction of light: against the exact reference.
    from penumbra.core.sources.subdivision import _fallback
    from penumbra.dev.reference import exact_form_factor

    light, occ, vis, pts, nrm = _fallback_scene()
    n = len(pts)
    ratio, tests = _fallback(pts, nrm, light, np.zeros(n, np.int64), vis, np.arange(n), 7, grid=16)
    un, sh = exact_form_factor(pts, nrm, light, [occ[0]])
    exact = sh / un
    assert 0.1 < exact.min() and exact.max() < 0.9  # a real penumbra
    err = np.abs(ratio - exact)
    assert err.mean() < 0.01 and err.max() < 0.04
    assert np.all(tests == 2 * 16 * 16)  # every sample above the horizon is tested


def test_fallback_weighs_samples_by_a_tilted_receivers_cosine():
    # A receiver tilted in x and y and a box edge across the light's y axis:
    # every coordinate of the receiver's cosine changes which samples weigh
    # most (with +z receivers and an edge along y, a wrong y term cancels).
    from penumbra.core.sources.subdivision import _fallback
    from penumbra.dev.reference import exact_form_factor

    light, occ, vis, pts, nrm = _fallback_scene(angle_z=0.6, normal=(0.35, -0.5, 1.0))
    n = len(pts)
    ratio, tests = _fallback(pts, nrm, light, np.zeros(n, np.int64), vis, np.arange(n), 7, grid=16)
    un, sh = exact_form_factor(pts, nrm, light, [occ[0]])
    exact = sh / un
    assert 0.2 < exact.min() and exact.max() < 0.5
    err = np.abs(ratio - exact)
    assert err.mean() < 0.01 and err.max() < 0.04


def test_fallback_draws_one_stratified_sample_per_cell_with_its_own_jitter():
    # Each fan triangle is cut into g x g cells of (sqrt(u), v), one
    # jittered sample in each; every sample of a point draws its own pair of
    # random numbers (two fan triangles reading the same stream would place
    # their samples alike). The samples are read back from the rays traced.
    from penumbra.core.sources.subdivision import _fallback

    light, occ, vis, pts, nrm = _fallback_scene(3)
    g = 6
    calls = []

    class Recording:
        def occluded(self, origins, targets):
            calls.append(np.array(targets))
            return vis.occluded(origins, targets)

    n = len(pts)
    _fallback(pts, nrm, light, np.zeros(n, np.int64), Recording(), np.arange(n), 5, grid=g)
    assert len(calls) == 2  # one call per fan triangle (0, 1, 2), (0, 2, 3)
    X = light.vertices
    for i in range(n):
        jitter = []
        for t, x in zip((1, 2), calls):
            a, b, c = X[0], X[t], X[t + 1]
            x = x.reshape(n, g * g, 3)[i]
            (wb, wc), *_ = np.linalg.lstsq(np.stack([b - a, c - a], axis=1), (x - a).T, rcond=None)
            su = wb + wc
            cell_u, cell_v = su * su * g, wc / su * g
            ci, cj = np.floor(cell_u), np.floor(cell_v)
            assert sorted(zip(ci.astype(int), cj.astype(int))) == [(u, v) for u in range(g) for v in range(g)]
            jitter.append(np.stack([cell_u - ci, cell_v - cj], axis=1))
        jitter = np.round(np.concatenate(jitter), 9)
        assert len(np.unique(jitter, axis=0)) == len(jitter)


def test_fallback_is_the_same_however_its_points_are_batched(monkeypatch):
    import penumbra.core.sources.subdivision as subdivision

    light, occ, vis, pts, nrm = _fallback_scene(40)
    n = len(pts)
    args = (pts, nrm, light, np.zeros(n, np.int64), vis, np.arange(n) * 3 + 1, 11)
    whole = subdivision._fallback(*args, grid=4)
    monkeypatch.setattr(subdivision, "FALLBACK_BLOCK", 16 * 7)  # 7 points per batch at grid 4
    batched = subdivision._fallback(*args, grid=4)
    assert np.array_equal(whole[0], batched[0]) and np.array_equal(whole[1], batched[1])


def test_fallback_of_a_face_below_the_horizon_is_fully_lit_with_no_tests():
    from penumbra.core.sources.subdivision import _fallback

    light, occ, vis, pts, nrm = _fallback_scene(5)
    ratio, tests = _fallback(pts, -nrm, light, np.zeros(5, np.int64), vis, np.arange(5), 0, grid=4)
    assert np.all(ratio == 1.0) and np.all(tests == 0)
