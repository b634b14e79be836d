"""Reference estimators (dev/reference.py): the exact shadowed form factor
against stratified sampling through an independent visibility backend and
against closed forms; stratified sampling's convergence and determinism."""
import math

import numpy as np
import pytest

from penumbra.core.light import PolygonLight
from penumbra.core.visibility.interface import Unoccluded
from penumbra.dev import analytic_visibility as av
from penumbra.dev import reference as ref

# A 2 x 2 square light at z = 3 facing down (ccw seen from below).
SQUARE = np.array([[-1, -1, 3], [1, -1, 3], [1, 1, 3], [-1, 1, 3.0]])[::-1]
LIGHT = PolygonLight("square", SQUARE, (np.arange(4),), np.ones(3), one_sided=True)
BOX_LO, BOX_HI = np.array([-0.5, -0.4, 1.0]), np.array([0.4, 0.5, 1.6])
BOX = np.array([[x, y, z] for x in (BOX_LO[0], BOX_HI[0]) for y in (BOX_LO[1], BOX_HI[1])
                for z in (BOX_LO[2], BOX_HI[2])])
UP = np.array([0.0, 0.0, 1.0])


def floor_points(xs, y=0.1):
    pts = np.array([[x, y, 0.0] for x in xs])
    return pts, np.tile(UP, (len(pts), 1))


def corner_ff(a, b, c):
    """Point below a corner of an a x b rectangle at distance c, parallel."""
    X, Y = a / c, b / c
    return (X / math.sqrt(1 + X * X) * math.atan(Y / math.sqrt(1 + X * X))
            + Y / math.sqrt(1 + Y * Y) * math.atan(X / math.sqrt(1 + Y * Y))) / (2 * math.pi)


def test_unshadowed_matches_closed_form():
    un, sh = ref.exact_form_factor(np.zeros((1, 3)), UP[None], LIGHT, [])
    assert un[0] == pytest.approx(4 * corner_ff(1, 1, 3), abs=1e-12) and sh[0] == un[0]


def test_exact_against_stratified_box():
    pts, nrm = floor_points([0.0, 0.7, 1.1, 1.6, 2.4])
    # Plus a point on the box's top face and one on its +x side facing +x.
    pts = np.vstack([pts, [[0.1, 0.0, 1.6], [0.4, 0.1, 1.3]]])
    nrm = np.vstack([nrm, [UP, [1.0, 0, 0]]])
    un, sh = ref.exact_form_factor(pts, nrm, LIGHT, [BOX])
    sf = ref.exact_shadow_factor(pts, nrm, LIGHT, [BOX])
    est_f, est_sf, tests = ref.stratified_estimate(pts, nrm, LIGHT, av.ConvexPolytopes.box(BOX_LO, BOX_HI), 4096,
                                                   seed=3)
    assert sf == pytest.approx(sh / un)
    assert np.abs(est_sf - sf).max() < 1e-2
    assert np.abs(est_f - sh).max() < 2e-3
    assert sf[0] == 0.0 and sf[4] == 1.0  # under the box: umbra; far away: fully lit
    assert 0.05 < sf[2] < 0.95  # penumbra
    assert sf[5] == pytest.approx(1.0)  # the top face sees the whole light
    assert np.all(tests <= 4096) and tests[0] > 4000


def test_unshadowed_against_unoccluded_sampling():
    pts, nrm = floor_points([0.0, 1.5, 3.0])
    nrm[1] = [0.6, 0.0, 0.8]  # tilted: part of the light below its horizon
    un, _ = ref.exact_form_factor(pts, nrm, LIGHT, [])
    est, sf, _ = ref.stratified_estimate(pts, nrm, LIGHT, Unoccluded(), 4096, seed=1)
    assert est == pytest.approx(un, abs=5e-4) and np.all(sf == 1.0)


def test_three_occluders_and_a_triangle_light():
    tri = PolygonLight("tri", np.array([[-1.0, -1, 4], [1.5, -0.5, 4], [0, 1.5, 4]])[::-1], (np.arange(3),),
                       [2.0, 1.0, 0.5], one_sided=True)
    cone = av.pyramid_vertices([1.0, 0.4, 1.4], [1.0, 0.4, 0.0], 0.4, 24)
    slab = np.array([[x, y, z] for x in (-1.2, -0.6) for y in (-1.0, 0.8) for z in (0.5, 0.9)])
    occ = [BOX, cone, slab]
    vis = av.ConvexPolytopes.from_vertices(*occ)
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-2.5, 2.5, 24), rng.uniform(-2.5, 2.5, 24), np.zeros(24)])
    nrm = np.tile(UP, (24, 1))
    sf = ref.exact_shadow_factor(pts, nrm, tri, occ)
    _, est, _ = ref.stratified_estimate(pts, nrm, tri, vis, 4096, seed=7)
    assert np.abs(est - sf).max() < 1.5e-2
    assert sf.min() < 0.5 and sf.max() == 1.0


def test_stratified_error_shrinks_and_regular_grid_is_deterministic():
    pts, nrm = floor_points(np.linspace(0.6, 1.8, 13))
    vis = av.ConvexPolytopes.box(BOX_LO, BOX_HI)
    sf = ref.exact_shadow_factor(pts, nrm, LIGHT, [BOX])
    rms = []
    for n in (16, 256, 4096):
        _, est, _ = ref.stratified_estimate(pts, nrm, LIGHT, vis, n, seed=11)
        rms.append(np.sqrt(np.mean((est - sf) ** 2)))
    assert rms[0] > 2 * rms[1] > 4 * rms[2]
    # Regular grid: the same answer whatever the seed; jitter: not.
    a = ref.stratified_estimate(pts, nrm, LIGHT, vis, 64, seed=1, jitter=False)[1]
    b = ref.stratified_estimate(pts, nrm, LIGHT, vis, 64, seed=2, jitter=False)[1]
    c = ref.stratified_estimate(pts, nrm, LIGHT, vis, 64, seed=1)[1]
    d = ref.stratified_estimate(pts, nrm, LIGHT, vis, 64, seed=2)[1]
    assert np.array_equal(a, b) and not np.array_equal(c, d)
    # Jitter is unbiased: the mean over seeds approaches the exact value.
    mean = np.mean([ref.stratified_estimate(pts, nrm, LIGHT, vis, 64, seed=s)[1] for s in range(32)], axis=0)
    assert np.abs(mean - sf).max() < 0.02


def test_sphere_shadow_closed_form_and_sampling():
    # On the axis below a sphere the shadow on the light plane is a disc of
    # radius h tan(alpha), sin(alpha) = r / D: visible = square - disc.
    c, r = np.array([0.0, 0.0, 1.5]), 0.3
    D, h = 1.5, 3.0
    rho = h * math.tan(math.asin(r / D))
    visible = 4 * corner_ff(1, 1, 3) - rho * rho / (h * h + rho * rho)
    ratio, un, sh = ref.exact_shadow_factor_spheres(np.zeros((1, 3)), UP[None], LIGHT, [c], [r],
                                                    return_form_factors=True)
    assert sh[0] == pytest.approx(visible, abs=1e-6)
    pts, nrm = floor_points([0.3, 0.8, 1.2, 2.0])
    sf = ref.exact_shadow_factor_spheres(pts, nrm, LIGHT, [c, [0.9, 0.5, 2.0]], [r, 0.2])
    _, est, _ = ref.stratified_estimate(pts, nrm, LIGHT, av.SphereOccluders([c, [0.9, 0.5, 2.0]], [r, 0.2]),
                                        4096, seed=5)
    assert np.abs(est - sf).max() < 1e-2


def test_sidedness_and_multi_face_lights():
    below = np.array([[0.2, 0.1, 5.0]])  # above the light: behind a one-sided emitter
    un, _ = ref.exact_form_factor(below, -UP[None], LIGHT, [])
    assert un[0] == 0.0
    two = PolygonLight("two-sided", SQUARE, (np.arange(4),), np.ones(3), one_sided=False)
    un2, _ = ref.exact_form_factor(below, -UP[None], two, [])
    # Off-centre: the four corner rectangles around the point's foot.
    expect = sum(corner_ff(a, b, 2.0) for a in (1.2, 0.8) for b in (1.1, 0.9))
    assert un2[0] == pytest.approx(expect, abs=1e-12)
    halves = PolygonLight("halves", SQUARE, (np.array([0, 1, 2]), np.array([0, 2, 3])), np.ones(3), one_sided=True)
    pts, nrm = floor_points([0.0, 0.9, 1.3])
    a = ref.exact_form_factor(pts, nrm, LIGHT, [BOX])
    b = ref.exact_form_factor(pts, nrm, halves, [BOX])
    assert a[0] == pytest.approx(b[0]) and a[1] == pytest.approx(b[1])
    per_face = ref.exact_form_factor(pts, nrm, halves, [BOX], per_face=True)[1]
    assert per_face.shape == (3, 2) and per_face.sum(axis=1) == pytest.approx(b[1])


def test_hull_edges_of_a_cube():
    e = ref.hull_edges(BOX)
    assert len(e) == 12  # no face diagonals
    d = np.linalg.norm(BOX[e[:, 0]] - BOX[e[:, 1]], axis=1)
    assert np.all(np.isin(np.round(d, 12), np.round(BOX_HI - BOX_LO, 12)))


def test_hull_edges_euler_count():
    # Points in general position on a sphere: a triangulated hull, so
    # E = 3V - 6 (Euler); points well inside add no edges.
    rng = np.random.default_rng(8)
    shell = rng.normal(size=(200, 3))
    shell /= np.linalg.norm(shell, axis=1)[:, None]
    inner = 0.4 * rng.uniform(-1, 1, (50, 3))
    e = ref.hull_edges(np.vstack([shell, inner]))
    assert len(e) == 3 * 200 - 6 and e.max() < 200


def test_bad_input():
    with pytest.raises(ValueError, match="points"):
        ref.exact_form_factor(np.full((1, 3), np.nan), UP[None], LIGHT, [BOX])
    with pytest.raises(ValueError, match="normals"):
        ref.exact_form_factor(np.zeros((2, 3)), UP[None], LIGHT, [BOX])
    with pytest.raises(ValueError, match="occluder"):
        ref.exact_form_factor(np.zeros((1, 3)), UP[None], LIGHT, [np.zeros((3, 3))])
    with pytest.raises(ValueError, match="outside"):
        ref.exact_shadow_factor_spheres(np.zeros((1, 3)), UP[None], LIGHT, [[0, 0, 0.1]], [0.5])
    with pytest.raises(ValueError, match="n_samples"):
        ref.stratified_estimate(np.zeros((1, 3)), UP[None], LIGHT, Unoccluded(), 0)


def test_two_sided_light_random_points_and_clipped_occluders():
    # Occluders crossing the light's plane and the points' planes, points on
    # both sides of a two-sided light with random normals.
    two = PolygonLight("two", SQUARE, (np.arange(4),), np.ones(3), one_sided=False)
    boxes = [(np.array([0.3, -0.2, 2.5]), np.array([0.9, 0.4, 3.5])),
             (np.array([-1.5, -0.3, -1]), np.array([-1.0, 0.3, 2.0]))]
    verts = [np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
             for lo, hi in boxes]
    vis = av.ConvexPolytopes([av.box_planes(lo, hi) for lo, hi in boxes])
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-2, 2, 30), rng.uniform(-2, 2, 30), rng.uniform(-1, 5, 30)])
    nrm = rng.normal(size=(30, 3))
    un, sh = ref.exact_form_factor(pts, nrm, two, verts)
    est, _, _ = ref.stratified_estimate(pts, nrm, two, vis, 4096, seed=1)
    assert np.abs(est - sh).max() < 5e-4
    assert np.any(sh < 0.9 * un)  # some shadowing actually happens


def test_a_light_hidden_from_every_point_is_zero_not_an_error():
    # A slab wider than the light, between it and every point: nothing visible.
    slab = np.array([[x, y, z] for x in (-3, 3) for y in (-3, 3) for z in (1.0, 1.5)], dtype=float)
    pts, nrm = floor_points([0.0, 0.3])
    un, sh = ref.exact_form_factor(pts, nrm, LIGHT, [slab])
    assert np.all(un > 0.1) and np.array_equal(sh, np.zeros(2))
