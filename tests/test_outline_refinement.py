"""Chord refinement of the visible-domain outline against exact visible areas.

Occluders lie in the light's plane (tests/lightplane.py), so shapely's
"light minus occluder" is the exact visible domain. Each refinement level
adds a point of the true outline to every chord, so for convex occluders
(outline bulging outwards) and convex holes (bulging inwards) the error must
shrink level by level, well below the paper's polygon (level 0).
"""
import numpy as np
import pytest
from lightplane import LightPlaneOccluder, above_points, exact_visible, plane_light, visible_area_per_point

from penumbra.core.settings import Settings
from penumbra.core.sources.outline_refinement import chord_mask

TRI = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]


def test_chord_mask_marks_only_interior_edges():
    tri = np.array([[[0, 0, 0], [2, 0, 0], [0, 2, 0]]], float)
    # v0, a point on e01, an interior point, a point on e20: two chords.
    poly = np.array([[[0, 0, 0], [1, 0, 0], [0.8, 0.8, 0], [0, 1, 0]]], float)
    mask = chord_mask(poly, np.array([4]), tri)
    assert mask.tolist() == [[False, True, True, False]]


def test_exit_point_is_where_the_ray_leaves_through_an_edge():
    # Hand-solved exits from the triangle (0,0), (2,0), (0,2): from (0.5, 0.2)
    # along (1, 0.1) through the hypotenuse x + y = 2 at s = 1.3 / 1.1; from
    # (0.5, 0.4) along (-1, -0.5) through x = 0 at s = 0.5 (the line y = 0
    # lies farther on); from (0.5, 0.2) along (1, -1) through y = 0 at (0.7, 0).
    from penumbra.core.sources.outline_refinement import _exit_point, _triangle_edges

    tri = np.array([[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]] * 3)
    c = np.array([[0.5, 0.2, 0.0], [0.5, 0.4, 0.0], [0.5, 0.2, 0.0]])
    n = np.array([[1.0, 0.1, 0.0], [-1.0, -0.5, 0.0], [1.0, -1.0, 0.0]])
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    x = _exit_point(c, n, _triangle_edges(tri), np.arange(3), normal)
    np.testing.assert_allclose(x, [c[0] + (1.3 / 1.1) * n[0], [0.0, 0.15, 0.0], [0.7, 0.0, 0.0]], atol=1e-12)


def test_compact_keeps_vertices_in_order_and_pads_with_the_last_kept():
    # Rows of 5 slots (vertex id in x): keep 0, 2, 3 of the first row, 1 of
    # the second, none of the third; capacity 4.
    from penumbra.core.sources.outline_refinement import _compact

    polys = np.zeros((3, 5, 3))
    polys[..., 0] = np.arange(5)[None, :] + 10 * np.arange(3)[:, None]
    keep = np.array([[True, False, True, True, False], [False, True, False, False, False], [False] * 5])
    counts = keep.sum(axis=1)
    tag = polys[..., :1] + 100.0  # an aligned array, compacted alike
    out, out_counts, out_tag = _compact(polys, keep, counts, 4, tag)
    assert out_counts.tolist() == [3, 1, 0]
    assert out[..., 0].tolist() == [[0, 2, 3, 3], [11, 11, 11, 11], [20, 20, 20, 20]]
    assert np.array_equal(out_tag[..., 0], out[..., 0] + 100.0)


CASES = {
    # A disc over v0: the occluded minority bulges outwards (C011).
    "C011 convex occluder": LightPlaneOccluder(discs=[(0.0, 0.0, 1.2)]),
    # A disc over the empty edge's side: the visible minority around v0 is
    # concave (the outline bulges inwards), C011 with a visible odd vertex.
    "C011 concave visible": LightPlaneOccluder(discs=[(1.6, 1.6, 1.6)]),
    # A disc across e12 only: C002, split into two C011.
    "C002": LightPlaneOccluder(discs=[(1.15, 1.15, 0.3)]),
    # A disc inside crossing all three edges: C222.
    "C222": LightPlaneOccluder(discs=[(0.65, 0.65, 0.72)]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_refinement_converges_to_the_exact_area(name):
    occ = CASES[name]
    light = plane_light(TRI)
    exact = exact_visible(TRI, occ).area
    pts, nrm = above_points(np.tile([[0.6, 0.6]], (64, 1)), 1e3)
    errors = []
    for levels in (0, 1, 2, 3):
        s = Settings(epsilon=0.002, nu=0.05, mu=0.05, chord_refinement=levels)
        area, _ = visible_area_per_point(light, occ, s, pts, nrm)
        errors.append(np.abs(area - exact).mean())
    print(name, "mean |area error| by level", errors, "exact", exact)
    assert errors[1] < 0.5 * errors[0]
    assert errors[2] < 0.6 * errors[1]
    assert errors[3] < 0.01 * exact + 1e-3


def test_refinement_alone_keeps_the_fig2_sweep_continuous():
    """Without MF, the paper's polygon jumps when the occluder pierces the
    empty edge (Fig. 2); refined chords follow the outline, so they do not."""
    light = plane_light(TRI)
    pts, nrm = above_points([[0.4, 0.4]], 1e3)
    q = np.zeros(1, dtype=np.int64)
    s = Settings(epsilon=0.01, nu=0.05, mu=0.05, chord_refinement=2)
    areas = []
    for d in np.linspace(0.30, 0.85, 56):
        c = d / np.sqrt(2.0)
        a, _ = visible_area_per_point(light, LightPlaneOccluder(discs=[(c, c, 0.9)]), s, pts, nrm,
                                      minimum_finding=False, query_ids=q)
        areas.append(a[0])
    assert np.abs(np.diff(areas)).max() < 0.08
