"""Section 4: quad diagonal cases (a)-(d), n-gons and shared edges, against exact areas.

Bound as in test_triangle_source: with straight occluder outlines the
visible area is within 0.5 * n_d * eps * L_max * diam of the exact area.
"""
import numpy as np
import pytest
from lightplane import LightPlaneOccluder, above_points, exact_visible, plane_light, visible_area_per_point

from penumbra.core.light import PolygonLight
from penumbra.core.settings import Settings
from penumbra.core.sources.polygon_source import light_layout

SQUARE = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
SETTINGS = Settings(epsilon=0.01, nu=0.1, mu=0.1, max_depth=0)  # Section 4 with outline refinement, no subdivision
DIAM = np.sqrt(8.0)

QUAD_CASES = {
    # name: (occluder, Section 4 case index, discontinuities in the final polygon)
    "a_band": (LightPlaneOccluder(polygons=[[(0.8, -1), (1.2, -1), (1.2, 3), (0.8, 3)]]), 0, 6),
    "a_clear": (LightPlaneOccluder(), 0, 0),
    "b_corner": (LightPlaneOccluder(polygons=[[(-3, -3), (4, -3), (-3, 4)]]), 1, 3),
    "c_half": (LightPlaneOccluder(polygons=[[(-1, -1), (0.7, -1), (0.7, 3), (-1, 3)]]), 2, 3),
    "d_band": (LightPlaneOccluder(polygons=[[(2.5, -1), (3.5, -1), (-1, 3.5), (-1, 2.5)]]), 3, 6),
}


def _points(n=16, seed=2, lo=0.2, hi=1.6):
    return above_points(np.random.default_rng(seed).uniform(lo, hi, (n, 2)), 1e3)


@pytest.mark.parametrize("name", list(QUAD_CASES))
def test_quad_cases(name):
    occ, case, n_d = QUAD_CASES[name]
    light = plane_light(SQUARE)
    pts, nrm = _points()
    area, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    exact = exact_visible(SQUARE, occ).area
    ld = res.pieces
    assert np.all(ld.quad_case[:, 0] == case)
    assert np.abs(area - exact).max() <= 0.5 * n_d * SETTINGS.epsilon * 2.0 * DIAM + 1e-9
    if case == 1:  # the diagonal through the odd corner q0
        assert np.all(ld.quad_choice[:, 0] == 0)
    if case == 3:  # V(i) occluded, q0 and q2 visible: diagonal q0-q2, two discontinuities
        assert np.all(ld.quad_choice[:, 0] == 0)
        assert res.config_counts["C112"] == 2 * len(pts)
    if case in (0, 2):  # a per-(seed, face, quad) draw: the same diagonal for every point
        assert len(np.unique(ld.quad_choice[:, 0])) == 1


def test_random_diagonal_depends_on_seed_not_point():
    light = plane_light(SQUARE)
    pts, nrm = _points(8)
    choices = set()
    for seed in range(8):
        _, res = visible_area_per_point(light, LightPlaneOccluder(), SETTINGS.with_(seed=seed), pts, nrm)
        assert len(np.unique(res.pieces.quad_choice[:, 0])) == 1
        choices.add(int(res.pieces.quad_choice[0, 0]))
    assert choices == {0, 1}


def test_case_d_reuses_diagonal_discontinuities():
    occ, _, _ = QUAD_CASES["d_band"]
    light = plane_light(SQUARE)
    pts, nrm = _points(4)
    _, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    dom, ld = res.pieces.domains, res.pieces
    # Both triangles of each point carry the same two diagonal points.
    for p in range(len(pts)):
        pieces = [dom.minority[i, 0, : dom.minority_counts[i, 0]] for i in np.flatnonzero(ld.pair_point == p)]
        shared = [r for r in pieces[0] if np.any(np.all(np.isclose(pieces[1], r), axis=1))]
        assert len(shared) == 2


@pytest.mark.parametrize("n_sides", [5, 6, 8])
def test_ngon_source(n_sides):
    ang = np.arange(n_sides) * 2 * np.pi / n_sides
    poly = np.column_stack([np.cos(ang), np.sin(ang)])
    light = plane_light(poly)
    layout = light_layout(light)
    assert len(layout.quads) == (n_sides - 2) // 2 and len(layout.tris) == n_sides % 2
    # A straight-edged occluder: exact up to the RSB bound.
    occ = LightPlaneOccluder(polygons=[[(-0.3, -2), (0.2, -2), (0.2, 2), (-0.3, 2)]])
    pts, nrm = above_points(np.random.default_rng(3).uniform(-0.3, 0.3, (12, 2)), 1e3)
    area, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    exact = exact_visible(poly, occ).area
    n_edges = n_sides + (n_sides - 3)  # boundary + all internal diagonals, 2 each at most
    assert np.abs(area - exact).max() <= 0.5 * 2 * n_edges * SETTINGS.epsilon * 2.0 * 2.0
    assert np.abs(area - exact).max() < 0.04
    # A disc: the polygon joining its edge crossings is inscribed in it (the
    # visible area is over-estimated by the circular caps); MF shrinks the caps.
    occ = LightPlaneOccluder(discs=[(0.3, 0.2, 0.6)])
    area, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    area_no, _ = visible_area_per_point(light, occ, SETTINGS, pts, nrm, minimum_finding=False)
    exact = exact_visible(poly, occ).area
    assert np.abs(area - exact).max() < 0.15 * exact
    assert np.abs(area - exact).mean() <= np.abs(area_no - exact).mean()
    print(n_sides, "disc error with/without MF", np.abs(area - exact).mean(), np.abs(area_no - exact).mean())


def test_mesh_light_shares_vertices_and_edges():
    # Two triangles sharing an edge: 4 vertex tests, shared edge searched once.
    v = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0]], float)
    light = PolygonLight("mesh", v, (np.array([0, 1, 2]), np.array([0, 2, 3])), np.ones(3), one_sided=True)
    layout = light_layout(light)
    assert len(layout.edges) == 5
    pts, nrm = _points(6)
    occ = LightPlaneOccluder(polygons=[[(-3, -3), (4, -3), (-3, 4)]])
    area, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    assert np.abs(area - exact_visible(SQUARE, occ).area).max() <= 0.5 * 3 * SETTINGS.epsilon * DIAM * DIAM
    counts = res.config_counts
    assert counts["C011"] + counts["C000"] == 2 * len(pts)


def test_quad_with_every_vertex_occluded_is_case_a():
    # Four corner occluders hide every vertex, the centre stays lit: no
    # vertex tells a diagonal apart (Section 4, case a), so the diagonal is
    # the per-(seed, face, quad) draw, the same for every point.
    corners = [[(-1, -1), (1.2, -1), (-1, 1.2)], [(3, -1), (0.8, -1), (3, 1.2)],
               [(3, 3), (0.8, 3), (3, 0.8)], [(-1, 3), (1.2, 3), (-1, 0.8)]]
    occ = LightPlaneOccluder(polygons=corners)
    light = plane_light(SQUARE)
    pts, nrm = _points(8)
    area, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    ld = res.pieces
    assert np.all(ld.quad_case[:, 0] == 0)
    assert len(np.unique(ld.quad_choice[:, 0])) == 1
    exact = exact_visible(SQUARE, occ).area
    n_d = 8 + 2  # two crossings on each boundary edge, two on the diagonal
    assert np.abs(area - exact).max() <= 0.5 * n_d * SETTINGS.epsilon * 2.0 * DIAM + 1e-9
    choices = {int(visible_area_per_point(light, occ, SETTINGS.with_(seed=s), pts[:1], nrm[:1])[1]
                   .pieces.quad_choice[0, 0]) for s in range(8)}
    assert choices == {0, 1}


def test_case_d_on_a_quad_whose_diagonals_do_not_halve_each_other():
    # Case (d) splits the chosen diagonal at the diagonals' crossing i. On a
    # square the crossing is at the middle of both; here it lies at 0.39 of
    # q0 -> q2 and 0.53 of q1 -> q3, so each diagonal must use its own
    # parameter. A band along q1 -> q3 hides q1, q3 and i.
    quad = np.array([[0.0, 0.0], [2.0, 0.0], [2.4, 2.2], [0.0, 1.6]])
    q1, q3 = quad[1], quad[3]
    d = q3 - q1
    nrm2 = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    band = [q1 - 0.5 * d - 0.3 * nrm2, q3 + 0.5 * d - 0.3 * nrm2, q3 + 0.5 * d + 0.3 * nrm2, q1 - 0.5 * d + 0.3 * nrm2]
    occ = LightPlaneOccluder(polygons=[band])
    light = plane_light(quad)
    pts, nrm = _points(12, lo=0.4, hi=1.4)
    area, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    assert np.all(res.pieces.quad_case[:, 0] == 3)
    exact = exact_visible(quad, occ).area
    diam = np.linalg.norm(quad[2] - quad[0])
    assert np.abs(area - exact).max() <= 0.5 * 6 * SETTINGS.epsilon * diam * diam + 1e-9
    # That bound (0.32) is loose: the error here is 0.006, and 0.29 when i is
    # placed by the other diagonal's parameter.
    assert np.abs(area - exact).max() < 0.03


def test_every_triangle_of_a_point_has_its_own_slot():
    # A triangle's slot keys its validation points' random shift (per seed,
    # query and slot): two triangles of one point sharing a slot would share
    # the shift. A triangle face first makes the quad's slots start odd.
    ang = np.arange(5) * 2 * np.pi / 5
    pentagon = np.column_stack([5 + np.cos(ang), 1 + np.sin(ang)])
    xy = np.vstack([[(-3, 0), (-2, 0), (-2.5, 1)], SQUARE, pentagon, [(-3, 3), (-2, 3), (-2.5, 4)]])
    v = np.column_stack([xy, np.zeros(len(xy))])
    faces = (np.arange(0, 3), np.arange(3, 7), np.arange(7, 12), np.arange(12, 15))
    light = PolygonLight("mesh", v, faces, np.ones(3), one_sided=True)
    pts, nrm = _points(5)
    _, res = visible_area_per_point(light, LightPlaneOccluder(), SETTINGS, pts, nrm)
    ld = res.pieces
    layout = light_layout(light)
    assert len(ld.pair_point) == len(pts) * int(np.sum(layout.triangles_per_face))
    pairs = np.stack([ld.pair_point, ld.pair_slot], axis=1)
    assert len(np.unique(pairs, axis=0)) == len(pairs)
