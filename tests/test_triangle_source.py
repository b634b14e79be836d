"""Section 3 triangle algorithm against exact visible areas (occluders in the light plane).

Bound: RSB leaves every discontinuity within eps * L_edge of the truth (its
final interval is < 2 eps, answer the midpoint). Moving one vertex of a
polygon by delta changes its area by at most delta * diam / 2, so for an
occluder whose outline inside the triangle is straight between the edge
crossings the visible area is within 0.5 * n_d * eps * L_max * diam of
shapely's exact "light minus occluder", n_d = number of discontinuities.
"""
import numpy as np
import pytest
from lightplane import (
    LightPlaneOccluder,
    above_points,
    exact_visible,
    plane_light,
    rsb_area_bound,
    visible_area_per_point,
)

from penumbra.core.settings import Settings
from penumbra.core.sources.configurations import (
    FULLY_OCCLUDED,
    MF_USED,
    Config,
    assemble_minority,
    classify,
    dominant_config,
)

TRI = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]
L_MAX = DIAM = np.sqrt(8.0)
SETTINGS = Settings(epsilon=0.01, nu=0.1, mu=0.1, chord_refinement=0, max_depth=0)  # the paper's polygon, no repairs


def _rect(c0, c1, w):
    c0, c1 = np.array(c0, float), np.array(c1, float)
    d = (c1 - c0) / np.linalg.norm(c1 - c0)
    p = np.array([-d[1], d[0]]) * w
    return [c0 - p, c1 - p, c1 + p, c0 + p]


CASES = {
    # name: (occluder, expected config, discontinuity count, extra flags)
    "C000_visible": (LightPlaneOccluder(), Config.C000, 0),
    "C000_occluded": (LightPlaneOccluder(polygons=[[(-5, -5), (5, -5), (5, 5), (-5, 5)]]), Config.C000, 0),
    "C011": (LightPlaneOccluder(polygons=[[(-3, -3), (4, -3), (-3, 4)]]), Config.C011, 2),
    "C112": (LightPlaneOccluder(polygons=[_rect((-1, -1), (3, 3), 0.3)]), Config.C112, 4),
    "C022": (LightPlaneOccluder(polygons=[[(-3, 3.5), (3.5, -3), (4, -3), (-3, 4)]]), Config.C022, 4),
    "C222": (LightPlaneOccluder(polygons=[[(1.5, 1.5), (-0.5, 0.8), (0.8, -0.5)]]), Config.C222, 6),
}


def _points(n=16, seed=1):
    return above_points(np.random.default_rng(seed).uniform(0.2, 0.6, (n, 2)), 1e3)


@pytest.mark.parametrize("name", list(CASES))
def test_configuration_area_within_bound(name):
    occ, expected, n_d = CASES[name]
    light = plane_light(TRI)
    pts, nrm = _points()
    area, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    exact = exact_visible(TRI, occ).area
    assert np.all((res.config & 7) == expected)
    assert res.config_counts[expected.name] == len(pts)
    # The first-order bound of each crossing's RSB error (lightplane.rsb_area_bound),
    # not the loose 0.5 n_d eps L diam of the module docstring.
    from shapely.geometry import Polygon
    bound = rsb_area_bound(TRI, Polygon(TRI).difference(exact_visible(TRI, occ)), SETTINGS.epsilon) + 1e-12
    assert n_d == 0 or bound < 0.5 * n_d * SETTINGS.epsilon * L_MAX * DIAM
    assert np.abs(area - exact).max() <= bound
    # The Lambert-integrated shadow factor (point far away: ~ area ratio) agrees too.
    ratio = res.shadowed[:, 0] / res.unshadowed[:, 0]
    assert np.abs(ratio * 2.0 - area).max() < 2e-3
    if name == "C000_occluded":
        assert np.all(res.config & FULLY_OCCLUDED) and res.config_counts["occluded"] == len(pts)
        assert np.all(res.shadowed == 0.0)
    else:  # the flag marks a hidden C000 triangle only, never a lit one
        assert not np.any(res.config & FULLY_OCCLUDED) and res.config_counts["occluded"] == 0


def test_c002_split_and_mf_corner():
    # A wedge poking through e01 only: C002, split at m into two C011 halves.
    occ = LightPlaneOccluder(polygons=[[(0.6, -1), (1.4, -1), (1.0, 0.6)]])
    light = plane_light(TRI)
    pts, nrm = _points()
    exact = exact_visible(TRI, occ).area
    a_mf, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    a_no, res_no = visible_area_per_point(light, occ, SETTINGS, pts, nrm, minimum_finding=False)
    assert np.all((res.config & 7) == Config.C002)
    dom = res.pieces.domains
    # Two C011 halves, each (m, d, d) plus, where MF accepts, d(m).
    assert np.all((dom.minority_counts >= 3) & (dom.minority_counts <= 4))
    # Without MF the two halves are cut by chords and miss the wedge's tip;
    # MF recovers it: the error falls below the straight-outline bound.
    err_mf, err_no = np.abs(a_mf - exact).max(), np.abs(a_no - exact).max()
    assert err_mf <= 0.5 * 3 * SETTINGS.epsilon * L_MAX * DIAM
    assert err_mf < 0.5 * err_no
    assert np.all(res.config & MF_USED)


def test_c011_disc_mf_reduces_error():
    occ = LightPlaneOccluder(discs=[(0.0, 0.0, 0.9)])
    light = plane_light(TRI)
    pts, nrm = _points()
    exact = exact_visible(TRI, occ).area
    a_mf, res = visible_area_per_point(light, occ, SETTINGS, pts, nrm)
    a_no, _ = visible_area_per_point(light, occ, SETTINGS, pts, nrm, minimum_finding=False)
    assert np.all((res.config & 7) == Config.C011) and np.all(res.config & MF_USED)
    # Chord-only polygon misses the circular cap; with one MF vertex the
    # polygon (v0, d1, d(m), d2) misses two smaller caps.
    assert np.abs(a_mf - exact).max() < 0.35 * np.abs(a_no - exact).min()


def test_fig2_sweep_continuity():
    """Paper Fig. 2: a disc covering v0 moves towards the empty edge v1v2
    until it pierces it (C011 -> C112). With MF the visible area changes
    continuously; without MF it jumps when the edge is pierced."""
    light = plane_light(TRI)
    settings = Settings(epsilon=0.01, nu=0.05, mu=0.05, chord_refinement=0, max_depth=0)  # the paper's polygon
    dists = np.linspace(0.30, 0.85, 56)
    pts, nrm = above_points([[0.4, 0.4]], 1e3)
    q = np.zeros(1, dtype=np.int64)  # same random numbers at every step
    curves, configs = {}, []
    for mf in (True, False):
        areas = []
        for d in dists:
            c = d / np.sqrt(2.0)
            occ = LightPlaneOccluder(discs=[(c, c, 0.9)])
            a, res = visible_area_per_point(light, occ, settings, pts, nrm, minimum_finding=mf, query_ids=q)
            areas.append(a[0])
            if mf:
                configs.append(int(res.config[0]) & 7)
        curves[mf] = np.array(areas)
    assert Config.C011 in configs and Config.C112 in configs
    jump_mf = np.abs(np.diff(curves[True])).max()
    jump_no = np.abs(np.diff(curves[False])).max()
    print("Fig. 2 sweep: largest step with MF", jump_mf, "without", jump_no)
    assert jump_mf < 0.08, jump_mf
    assert jump_no > 0.3, jump_no
    assert jump_no > 5 * jump_mf


def test_classify_and_dominant():
    vis = np.array([[1, 1, 1], [0, 1, 1], [1, 0, 0], [1, 1, 1], [0, 0, 0], [1, 1, 1]], bool)
    counts = np.array([[0, 0, 0], [1, 0, 1], [1, 2, 1], [2, 0, 2], [2, 2, 2], [0, 2, 0]])
    cfg, shift = classify(vis, counts)
    assert cfg.tolist() == [Config.C000, Config.C011, Config.C112, Config.C022, Config.C222, Config.C002]
    assert shift[1] == 0 and shift[2] == 0 and shift[3] == 0 and shift[5] == 1
    codes = np.array([[Config.C000, Config.C011 | MF_USED], [Config.C222, Config.C112],
                      [Config.C002, Config.C000 | FULLY_OCCLUDED]])
    assert dominant_config(codes).tolist() == [Config.C011 | MF_USED, Config.C222, Config.C002 | FULLY_OCCLUDED]


def test_minority_assembly_order():
    v = np.array([[[0, 0, 0], [2, 0, 0], [0, 2, 0]]], float)
    pts = np.full((1, 3, 2, 3), np.nan)
    pts[0, 0, 0] = [1, 0, 0]
    pts[0, 2, 0] = [0, 1, 0]
    polys, n = assemble_minority(v, np.array([True]), np.array([[1, 0, 1]]), pts,
                                 np.array([[0.6, 0.6, 0]]), np.array([True]))
    assert n[0] == 4
    np.testing.assert_allclose(polys[0, :4], [[0, 0, 0], [1, 0, 0], [0.6, 0.6, 0], [0, 1, 0]])
    np.testing.assert_allclose(polys[0, 4:], [[0, 1, 0]] * 3)


def test_dominant_config_keeps_flags_out_of_the_base_code():
    # Flags are the bits above CONFIG_MASK; OR-ing them in must never touch
    # the base configuration (C002 = 1 with C022 = 2 must stay C022, not 3).
    rows = np.array([[Config.C002, Config.C022], [Config.C002, Config.C011], [Config.C222 | MF_USED, Config.C000]])
    assert dominant_config(rows).tolist() == [Config.C022, Config.C011, Config.C222 | MF_USED]
    assert dominant_config(np.zeros((3, 0), np.uint8)).tolist() == [0, 0, 0]  # no triangles: C000
    assert dominant_config(np.zeros((0, 2), np.uint8)).shape == (0,)
    one = np.array([Config.C011 | MF_USED, Config.C000])  # (N,): one triangle per point
    assert dominant_config(one).tolist() == one.tolist()
    with pytest.raises(ValueError, match="an \\(N, T\\) array"):
        dominant_config(np.zeros((2, 2, 2), np.uint8))
