"""The paper's algorithm on its own: every repair off, against independent references.

Everything here runs with ``chord_refinement=0, max_depth=0`` (the "paper"
preset's repairs: none), so outline refinement, validation, subdivision and
the stratified fallback cannot hide a broken finder. References are closed
forms (a known D(f) for Minimum Finding, known occluded intervals for
TDF/VS) or shapely's exact "light minus occluder" (``lightplane``), never
the code's own output.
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
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import unary_union

import penumbra.core.finders.minimum_finding as mf_mod
from penumbra.core.finders.segment_probe import SegmentProbe
from penumbra.core.finders.tdf import tdf
from penumbra.core.finders.voronoi_search import voronoi_search
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light
from penumbra.core.sources.configurations import MF_USED, Config
from penumbra.core.visibility.interface import Visibility
from penumbra.dev.analytic_visibility import SphereOccluders
from penumbra.dev.reference import exact_shadow_factor_spheres

PAPER = Settings.preset("paper")


# ---------------------------------------------------------------------------
# Minimum Finding (Section 3.3, Fig. 4) on closed-form D(f)
# ---------------------------------------------------------------------------

class _KnownD:
    """Stands in for ``minimum_finding._BoundaryDistance``: D(f) is a given
    closed form, so Fig. 4's control flow is checked against the true
    minimum. Records every f it is asked for."""

    fn = None

    def __init__(self, visibility, points, verts, d1, d2, v_edge, query, face, key, seed, inner_eps):
        self.query, self.face, self.key = query, face, key
        self.inner_eps = 0.0
        self.h = np.ones(len(points))
        self.d0 = self.fn(np.zeros(len(points)))
        self.d1 = self.fn(np.ones(len(points)))
        self.tests = np.zeros(len(points), dtype=np.int64)
        self.asked = []

    def __call__(self, idx, f, step):
        self.tests[idx] += 1
        self.asked.append(np.array(f))
        pts = np.zeros((len(idx), 3))
        pts[:, 0] = f  # the point's x is its f, so the answer's f can be read back
        return self.fn(f), pts


def _mf(monkeypatch, fn, n=400, mu=0.333, seed=0):
    cls = type("D", (_KnownD,), {"fn": staticmethod(fn)})
    monkeypatch.setattr(mf_mod, "_BoundaryDistance", cls)
    z = np.zeros((n, 3))
    return mf_mod.minimum_finding(None, z, np.zeros((n, 3, 3)), z, z, np.ones(n, bool), np.arange(n),
                                  np.zeros(n, int), np.zeros(n, int), seed, mu, 0.1)


@pytest.mark.parametrize("f_star", [0.08, 0.3, 0.5, 0.62, 0.93])
def test_mf_finds_the_minimum_of_a_concave_upward_d(monkeypatch, f_star):
    # D(f) = 0.2 + (f - f*)^2 + 0.05: concave upward with its minimum at f*,
    # below both ends. Fig. 4 returns TRUE and shrinks [lo, hi] around f*
    # (for a convex D each branch keeps the minimum inside) until hi - lo
    # <= mu, so the answer is within mu of f*.
    res = _mf(monkeypatch, lambda f: 0.25 + (f - f_star) ** 2)
    mu = 0.333
    ends = 0.25 + min(f_star, 1 - f_star) ** 2
    assert res.returned_true.all()
    np.testing.assert_array_equal(res.accepted, res.distance < ends)
    f = res.point[:, 0]
    assert np.abs(f - f_star).max() <= mu
    assert res.distance.max() <= 0.25 + mu ** 2
    # The random first mid-point (Fig. 4's first line): answers spread over
    # the units, centred on the truth; a fixed 0.5 would give one answer.
    assert f.std() > 0.01
    assert abs(f.mean() - f_star) < 0.06


def test_mf_tests_per_unit_follow_fig4(monkeypatch):
    # D(f) = |f - 0.7| + 0.1: each loop pass costs one D (branch A) or two
    # (branch B: midlo, then midhi); the first mid costs one. With mu = 0.333
    # the loop runs at most 3 passes from [0, 1]: 1 + 2 * 3 = 7 at most.
    res = _mf(monkeypatch, lambda f: np.abs(f - 0.7) + 0.1)
    assert res.tests.max() <= 7 and res.tests.min() >= 2


def test_mf_probes_midhi_when_the_minimum_is_right_of_mid(monkeypatch):
    # mid drawn near 0.5, minimum at 0.8: D(midlo) >= D(mid), D(midhi) <
    # D(mid) -> Fig. 4's "lo = mid; mid = midhi" branch. Without the midhi
    # probe the interval would collapse to [midlo, midhi] and miss f*.
    res = _mf(monkeypatch, lambda f: np.abs(f - 0.8) + 0.1, mu=0.1)
    assert np.abs(res.point[:, 0] - 0.8).max() <= 0.1
    assert res.returned_true.all()


def test_mf_midlo_branch(monkeypatch):
    res = _mf(monkeypatch, lambda f: np.abs(f - 0.2) + 0.1, mu=0.1)
    assert np.abs(res.point[:, 0] - 0.2).max() <= 0.1


def test_mf_middle_branch(monkeypatch):
    # Minimum between midlo and midhi: both probes are above D(mid).
    res = _mf(monkeypatch, lambda f: np.abs(f - 0.5) + 0.1, mu=0.05)
    assert np.abs(res.point[:, 0] - 0.5).max() <= 0.05


def test_mf_rejects_d_above_both_ends(monkeypatch):
    # Fig. 4 first test: D(mid) > D(lo) and D(mid) > D(hi) -> FALSE (concave
    # downward), after the single D(mid) evaluation.
    res = _mf(monkeypatch, lambda f: 1.0 - 0.5 * (f - 0.5) ** 2)
    assert not res.returned_true.any() and not res.accepted.any()
    assert np.all(res.tests == 1)


def test_mf_rejects_d_above_the_line_between_its_ends(monkeypatch):
    # Fig. 4 second test (maxMid read as lineMid, ALGORITHM.md): D monotone
    # and concave downward, D(1) < D(mid) < D(0) for most mids, and D(mid)
    # above the line through (0, D(0)), (1, D(1)) -> FALSE. Read as
    # max(D(lo), D(hi)) (the typo) this never fires, and the search would run.
    fn = lambda f: 1.0 - 0.5 * f * f  # noqa: E731  concave downward, decreasing
    res = _mf(monkeypatch, fn)
    assert not res.returned_true.any()
    assert np.all(res.tests == 1)


def test_mf_keeps_a_d_below_the_line(monkeypatch):
    # Monotone and concave upward (D(mid) > min(ends) but below the line):
    # Fig. 4 goes on to the loop and ends at the lower end; not nearer than
    # d2, so MF does not add a vertex (accepted False), but it returned TRUE.
    res = _mf(monkeypatch, lambda f: 0.5 + 0.5 * (1.0 - f) ** 2)
    assert res.returned_true.all() and not res.accepted.any()
    assert np.all(res.point[:, 0] >= 1.0 - 0.333)


class _StarOutline(Visibility):
    """Occluder in the plane z = 0 around the apex v0 of a triangle (v0, v1,
    v2): a point x = v0 + s (v(f) - v0), v(f) = v1 + f (v2 - v1) on the
    empty edge, is occluded iff s < S(f). So d(f) = v0 + S(f) (v(f) - v0)
    and D(f) = h (1 - S(f)) exactly (h: v0's height over v1v2), seen from
    any point above the plane."""

    def __init__(self, S, tri, hole=False):
        super().__init__(segment_epsilon=0.0)
        self.S = S
        self.hole = hole  # True: the star is a visible hole in an occluder
        self.v0, self.v1, self.v2 = (np.asarray(v, float)[:2] for v in tri)

    def _blocked(self, origins, targets):
        d = targets - origins
        t = -origins[:, 2] / d[:, 2]
        x = (origins + t[:, None] * d)[:, :2] - self.v0
        # x = a (v1 - v0) + b (v2 - v1) with a = s, b = s f.
        m = np.column_stack([self.v1 - self.v0, self.v2 - self.v1])
        a, b = np.linalg.solve(m, x.T)
        f = np.where(a > 0, b / np.where(a > 0, a, 1.0), 0.0)
        inside = a < self.S(f)
        return ~inside if self.hole else inside


@pytest.mark.parametrize("hole", [False, True])  # True: v0 visible, the empty edge occluded
@pytest.mark.parametrize("tri", [[(0.0, 0.0), (2.0, 0.0), (0.0, 2.0)],
                                 [(0.5, 0.3), (3.0, 0.1), (1.0, 2.5)]])  # not at the origin, no symmetry
def test_mf_on_a_real_outline_finds_the_nearest_point(tri, hole):
    # Real D(f) evaluations (V(i) test and inner RSB at mu/10), outline
    # S(f) = 0.5 + 0.3 sin(pi f): nearest the edge at f = 0.5, D = 0.2 h.
    S = lambda f: 0.5 + 0.3 * np.sin(np.pi * f)  # noqa: E731
    n = 64
    V = np.column_stack([np.asarray(tri, float), np.zeros(3)])
    edge = V[2] - V[1]
    h = abs(np.cross(V[0] - V[1], edge)[2]) / np.linalg.norm(edge)
    pts = np.tile(np.r_[V.mean(axis=0)[:2], 1e3], (n, 1))
    d1 = V[0] + S(0.0) * (V[1] - V[0])
    d2 = V[0] + S(1.0) * (V[2] - V[0])
    res = mf_mod.minimum_finding(_StarOutline(S, tri, hole), pts, np.broadcast_to(V, (n, 3, 3)),
                                 np.tile(d1, (n, 1)), np.tile(d2, (n, 1)), np.full(n, not hole), np.arange(n),
                                 np.zeros(n, int), np.zeros(n, int), 0, 0.333, 0.1)
    # A random mid drawn within ~0.01 of an end puts D(midlo) and D(mid)
    # within the inner RSB's noise of each other, and Fig. 4 may then shrink
    # onto that end: a few of these 64 units (decided by the seed) do.
    assert res.returned_true.all() and res.accepted.sum() >= 60
    ok = res.accepted
    # f and s of each answer, from the geometry alone.
    m = np.column_stack([V[1] - V[0], V[2] - V[1]])[:2]
    a, b = np.linalg.solve(m, (res.point[:, :2] - V[0, :2]).T)
    f = b / a
    assert np.abs(f[ok] - 0.5).max() <= 0.333
    # d(m) lies on the outline to within the inner RSB's tolerance (mu/10 of |i v(f)|) ...
    assert np.abs(a - S(f)).max() <= 0.0333 * 0.5 + 1e-9
    # ... and D(m) is its distance to the edge line.
    np.testing.assert_allclose(res.distance, h * (1.0 - a), rtol=1e-9)
    assert res.distance[ok].max() < h * (1 - 0.5 - 0.3 * np.sin(np.pi * (0.5 - 0.333)))


def test_mf_with_no_units():
    z = np.zeros((0, 3))
    res = mf_mod.minimum_finding(None, z, np.zeros((0, 3, 3)), z, z, np.zeros(0, bool), np.zeros(0, int),
                                 np.zeros(0, int), np.zeros(0, int), 0, 0.333, 0.1)
    assert res.accepted.shape == res.returned_true.shape == res.distance.shape == res.tests.shape == (0,)
    assert res.point.shape == (0, 3) and res.tests.dtype == np.int64 and res.accepted.dtype == bool


# ---------------------------------------------------------------------------
# TDF coherence (Section 2.2): which interval each state searches
# ---------------------------------------------------------------------------

class _Recording(Visibility):
    """Segments along x from 0 to 1 (row in the origin's y); occluded where
    x lies in [lo_i, hi_i]. Records every probed (row, x)."""

    def __init__(self, lo, hi, hole=False):
        super().__init__(segment_epsilon=0.0)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.hole = hole  # True: visible only in [lo, hi] (a "visibility hole")
        self.log = []

    def _blocked(self, origins, targets):
        row = origins[:, 1].astype(int)
        x = targets[:, 0]
        self.log.append((row.copy(), x.copy()))
        inside = (x >= self.lo[row]) & (x <= self.hi[row])
        return ~inside if self.hole else inside

    def probes(self):
        rows = np.concatenate([r for r, _ in self.log])
        xs = np.concatenate([x for _, x in self.log])
        return rows, xs


def _probe(vis, m, seed=0):
    pts = np.zeros((m, 3))
    pts[:, 1] = np.arange(m)
    pts[:, 2] = 1.0
    a, b = np.zeros((m, 3)), np.zeros((m, 3))
    b[:, 0] = 1.0
    return SegmentProbe(vis, pts, a, b, np.arange(m), 0, 0, seed)


def _first_calls(vis, m):
    """(row, x) of the probes each segment made, in order."""
    rows, xs = vis.probes()
    return [xs[rows == i] for i in range(m)]


def test_tdf_p0_searches_the_whole_segment():
    m = 400
    # Occluded [0.35, 0.65], wider than nu: VS always finds it (Section 2.2's
    # footnote), then RSB locates both ends within eps.
    vis = _Recording(np.full(m, 0.35), np.full(m, 0.65))
    probe = _probe(vis, m)
    count, p = tdf(probe, np.arange(m), np.ones(m, bool), np.zeros(m, int), np.full((m, 2), np.nan),
                   np.ones(m, bool), 0.25, 0.05)
    assert np.all(count == 2)
    assert np.abs(p[:, 0] - 0.35).max() <= 0.05 and np.abs(p[:, 1] - 0.65).max() <= 0.05
    first = np.array([c[0] for c in _first_calls(vis, m)])
    # VS's random first probe is uniform on [0, 1].
    assert first.min() < 0.05 and first.max() > 0.95


def test_tdf_p1_guesses_then_searches_between_p1_and_the_changed_end():
    # Previous pixel: one discontinuity p1 = 0.3 with V(0) visible, so V(1)
    # was occluded; now both ends are visible: the end that changed is t_v = 1.
    # Guess (p1 + 1)/2 = 0.65, which misses the occluded [0.80, 0.90]; VS
    # then searches [0.3, 1] only (its gaps are halved down to nu: 0.7 ->
    # 0.35 -> 0.175, so the 0.1-wide interval is not always found).
    m = 300
    vis = _Recording(np.full(m, 0.80), np.full(m, 0.90))
    probe = _probe(vis, m)
    count, p = tdf(probe, np.arange(m), np.ones(m, bool), np.ones(m, int),
                   np.tile([0.3, np.nan], (m, 1)), np.ones(m, bool), 0.25, 0.05)
    calls = _first_calls(vis, m)
    assert np.allclose([c[0] for c in calls], 0.65)
    # The search's random first probe is uniform on [p1, t_v] = [0.3, 1].
    first_vs = np.array([c[1] for c in calls])
    assert first_vs.min() >= 0.3 - 1e-12 and first_vs.min() < 0.4 and first_vs.max() > 0.9
    two = count == 2
    assert two.mean() > 0.5 and np.abs(p[two] - [0.8, 0.9]).max() <= 0.05
    # A mirrored case: t_v = 0 (V(0) changed), p1 = 0.7, occluded [0.1, 0.2].
    vis2 = _Recording(np.full(m, 0.10), np.full(m, 0.20))
    probe2 = _probe(vis2, m)
    tdf(probe2, np.arange(m), np.ones(m, bool), np.ones(m, int), np.tile([0.7, np.nan], (m, 1)),
        np.zeros(m, bool), 0.25, 0.05)
    calls2 = _first_calls(vis2, m)
    assert np.allclose([c[0] for c in calls2], 0.35)
    first_vs = np.array([c[1] for c in calls2])
    assert np.all(first_vs <= 0.7 + 1e-12) and first_vs.min() < 0.1 and first_vs.max() > 0.6


def test_tdf_with_both_ends_occluded():
    # The same heuristics when V(0) = V(1) = occluded (a visibility hole,
    # Section 3's "convex visibility holes"). P = 1 with V(0) visible at the
    # previous pixel: now V(0) is occluded, so the end that changed is
    # t_v = 0 and the guess is p1 / 2.
    m = 200
    vis = _Recording(np.full(m, 0.05), np.full(m, 0.2), hole=True)
    probe = _probe(vis, m)
    count, p = tdf(probe, np.arange(m), np.zeros(m, bool), np.ones(m, int), np.tile([0.25, np.nan], (m, 1)),
                   np.ones(m, bool), 0.25, 0.05)
    calls = _first_calls(vis, m)
    assert np.allclose([c[0] for c in calls], 0.125)  # a hit: V(0.125) visible != V(ends)
    assert max(c[1] for c in calls) <= 0.125  # then RSB on [0, m], no search
    assert np.all(count == 2) and np.abs(p - [0.05, 0.2]).max() <= 0.05
    # P = 2 inside a hole: the guess (0.2 + 0.4)/2 = 0.3 is visible: found
    # with that one test, then the two RSBs (no search).
    vis = _Recording(np.full(m, 0.25), np.full(m, 0.35), hole=True)
    probe = _probe(vis, m)
    count, p = tdf(probe, np.arange(m), np.zeros(m, bool), np.full(m, 2), np.tile([0.2, 0.4], (m, 1)),
                   np.zeros(m, bool), 0.25, 0.05)
    assert np.all(count == 2) and np.abs(p - [0.25, 0.35]).max() <= 0.05
    calls = _first_calls(vis, m)
    assert np.allclose([c[0] for c in calls], 0.3)
    # The next probe is already RSB's on [0, m] (no Voronoi Search, whose
    # first probe would be uniform on [0, 1]).
    assert max(c[1] for c in calls) <= 0.3


def test_tdf_p1_vs_stays_inside_p1_tv():
    # Occluded interval outside [p1, t_v]: the paper's VS between p1 and t_v
    # must not find it (zero discontinuities reported), and spends at most
    # 2 (0.7 / nu) + 2 probes after the guess.
    m = 300
    vis = _Recording(np.full(m, 0.05), np.full(m, 0.25))
    probe = _probe(vis, m)
    count, _ = tdf(probe, np.arange(m), np.ones(m, bool), np.ones(m, int),
                   np.tile([0.3, np.nan], (m, 1)), np.ones(m, bool), 0.25, 0.05)
    rows, xs = vis.probes()
    assert xs.min() >= 0.3 - 1e-12
    assert np.all(count == 0)


def test_tdf_p2_guesses_the_midpoint_then_searches_everything():
    m = 300
    # The guess (0.2 + 0.4)/2 = 0.3 misses the occluded [0.6, 0.9] (wider than nu).
    vis = _Recording(np.full(m, 0.60), np.full(m, 0.90))
    probe = _probe(vis, m)
    count, p = tdf(probe, np.arange(m), np.ones(m, bool), np.full(m, 2), np.tile([0.2, 0.4], (m, 1)),
                   np.ones(m, bool), 0.25, 0.05)
    calls = _first_calls(vis, m)
    assert np.allclose([c[0] for c in calls], 0.3)
    second = np.array([c[1] for c in calls])
    assert second.min() < 0.1 and second.max() > 0.9  # VS on [0, 1]
    assert np.all(count == 2) and np.abs(p - [0.6, 0.9]).max() <= 0.05
    # When the guess hits, no search at all: exactly 1 + two RSBs.
    vis = _Recording(np.full(m, 0.25), np.full(m, 0.35))
    probe = _probe(vis, m)
    count, p = tdf(probe, np.arange(m), np.ones(m, bool), np.full(m, 2), np.tile([0.2, 0.4], (m, 1)),
                   np.ones(m, bool), 0.25, 0.05)
    assert np.all(count == 2)
    assert np.abs(p - [0.25, 0.35]).max() <= 0.05


def test_vs_probes_an_interval_narrower_than_nu_once():
    # Section 2.2: VS always probes its random x0 first, then stops when the
    # largest gap is below nu. On [0.9, 1.0] (0.1 < nu) with [0.93, 0.96]
    # occluded it finds the change with probability 0.3, in one probe.
    m = 4000
    vis = _Recording(np.full(m, 0.93), np.full(m, 0.96))
    probe = _probe(vis, m)
    found, x = voronoi_search(probe, np.arange(m), np.full(m, 0.9), np.ones(m), np.ones(m, bool), 0.25)
    assert np.all(probe.tests == 1)
    rate = found.mean()
    assert abs(rate - 0.3) < 4 * np.sqrt(0.3 * 0.7 / m)
    assert np.all((x[found] >= 0.93) & (x[found] <= 0.96))


# ---------------------------------------------------------------------------
# Configurations (Section 3.1-3.3) at the paper's tolerances, against shapely
# ---------------------------------------------------------------------------

TRI = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]


def _rect(c0, c1, w):
    c0, c1 = np.array(c0, float), np.array(c1, float)
    d = (c1 - c0) / np.linalg.norm(c1 - c0)
    p = np.array([-d[1], d[0]]) * w
    return [c0 - p, c1 - p, c1 + p, c0 + p]


STRAIGHT = {
    # name: (occluder, configuration); every outline straight inside the triangle.
    "C000_visible": (LightPlaneOccluder(), Config.C000),
    "C000_occluded": (LightPlaneOccluder(polygons=[[(-5, -5), (5, -5), (5, 5), (-5, 5)]]), Config.C000),
    "C011": (LightPlaneOccluder(polygons=[[(-3, -3), (4.2, -3), (-3, 4.4)]]), Config.C011),
    "C011_odd_visible": (LightPlaneOccluder(polygons=[[(3.0333, -3), (9, -3), (9, 9), (-3, 9), (-3, 4.7571)]]),
                         Config.C011),
    "C112": (LightPlaneOccluder(polygons=[_rect((-1, -1), (3, 3), 0.3)]), Config.C112),
    "C022": (LightPlaneOccluder(polygons=[[(-3, 3.5), (3.5, -3), (4, -3), (-3, 4)]]), Config.C022),
    "C222": (LightPlaneOccluder(polygons=[[(1.5, 1.5), (-0.5, 0.8), (0.8, -0.5)]]), Config.C222),
}


def _points(n=16, seed=1):
    return above_points(np.random.default_rng(seed).uniform(0.2, 0.6, (n, 2)), 1e3)


@pytest.mark.parametrize("name", list(STRAIGHT))
def test_configuration_at_paper_tolerances(name):
    occ, expected = STRAIGHT[name]
    light = plane_light(TRI)
    pts, nrm = _points()
    area, res = visible_area_per_point(light, occ, PAPER, pts, nrm)
    visible = exact_visible(TRI, occ)
    occluded = Polygon(TRI).difference(visible)
    bound = rsb_area_bound(TRI, occluded, PAPER.epsilon) + 1e-12
    assert np.all((res.config & 7) == expected)
    err = np.abs(area - visible.area)
    assert err.max() <= bound, (err.max(), bound)
    # The Lambert-integrated shadow factor (points far away: the area ratio).
    ratio = res.shadowed[:, 0] / res.unshadowed[:, 0]
    assert np.abs(ratio * 2.0 - area).max() < 2e-3
    if name.startswith("C000"):
        # Exact; three vertex tests plus one Voronoi Search per edge (P = 0:
        # between 1/nu - 1 and 2/nu + 1 probes, test_finders), nothing else.
        assert err.max() == 0.0
        assert np.all((res.tests >= 3 + 3 * (1 / PAPER.nu - 1)) & (res.tests <= 3 + 3 * (2 / PAPER.nu + 1)))


def test_c022_curved_outline_disc():
    # A disc crossing e01 and e20 near v0 (v0 itself visible), clear of
    # v1v2: C022 with a curved outline that bulges towards the empty edge.
    # The paper's polygon is (d0, d1, d(m), d2, d3) removed from T; the
    # reference polygon is the same built from the exact crossings and the
    # exact nearest point c + r (1, 1)/sqrt2. The algorithm's area must be
    # nearer the exact disc-cut area than the chord-only polygon, and
    # within the RSB bound plus the caps the exact 5-gon leaves.
    c, r = np.array([0.35, 0.35]), 0.45
    occ = LightPlaneOccluder(discs=[(c[0], c[1], r)])
    light = plane_light(TRI)
    pts, nrm = _points(32)
    area, res = visible_area_per_point(light, occ, PAPER, pts, nrm)
    area_no, _ = visible_area_per_point(light, occ, PAPER, pts, nrm, minimum_finding=False)
    exact = exact_visible(TRI, occ).area
    assert np.all((res.config & 7) == Config.C022)
    assert np.mean((res.config & MF_USED) != 0) > 0.9
    h = np.sqrt(r * r - c[1] ** 2)
    d0, d1 = (c[0] - h, 0.0), (c[0] + h, 0.0)
    d2, d3 = (0.0, c[1] + h), (0.0, c[1] - h)
    star = tuple(c + r * np.array([1, 1]) / np.sqrt(2))
    ideal = Polygon(TRI).area - Polygon([d0, d1, star, d2, d3]).area
    chords = Polygon(TRI).area - Polygon([d0, d1, d2, d3]).area
    assert exact < ideal < chords
    err, err_no = np.abs(area - exact), np.abs(area_no - exact)
    # RSB moves four edge points by < eps |e| = 0.1; each moves the area by
    # at most 0.5 * 0.1 * |next - prev| (<= 0.5 * 0.1 * 0.9 here); MF's point
    # lies on the arc within mu of the minimum in f.
    assert err.max() <= (ideal - exact) + 4 * 0.5 * 0.1 * 0.9
    assert err.mean() < 0.7 * err_no.mean()
    assert np.all(area_no >= exact - 4 * 0.5 * 0.1 * 0.9)  # the chords are inscribed in the disc


def test_c022_curved_outline_sphere_form_factor():
    # A sphere between the point and the triangle light (not in its plane):
    # its shadow outline is a conic crossing two edges (C022). Against the
    # exact sphere-shadow form factor (reference.exact_shadow_factor_spheres),
    # MF's vertex makes the paper's polygon nearer the truth than the chords.
    light = plane_light(TRI)
    centre, radius = np.array([0.35, 0.35, 0.5]), 0.2
    vis = SphereOccluders([centre], [radius])
    pts, nrm = above_points(np.random.default_rng(3).uniform(0.33, 0.37, (24, 2)), 1.0)
    q, prev = np.arange(24), np.full(24, -1)
    res = shade_light(pts, nrm, light, vis, PAPER, q, prev)
    res_no = shade_light(pts, nrm, light, vis, PAPER, q, prev, minimum_finding=False)
    ref = exact_shadow_factor_spheres(pts, nrm, light, [centre], [radius])
    ours = res.shadowed[:, 0] / res.unshadowed[:, 0]
    ours_no = res_no.shadowed[:, 0] / res_no.unshadowed[:, 0]
    assert np.all((res.config & 7) == Config.C022)
    err, err_no = np.abs(ours - ref), np.abs(ours_no - ref)
    print("sphere C022: mean error with MF", err.mean(), "without", err_no.mean(), (ours - ref).min(),
          (ours_no - ref).min())
    assert err.mean() < 0.7 * err_no.mean()
    # Chords and d(m) lie inside the convex shadow: the paper's polygon
    # under-estimates the occluded part (RSB's points lie within eps |e| of
    # the outline, a first-order shift of at most 4 * 0.5 * 0.1 * 0.9 in
    # area, over the area 2 of the light).
    assert np.all(ours >= ref - 0.09) and np.all(ours_no >= ours - 0.09)
    assert err.mean() < 0.15


def _pair_polygons_match(ld, occ, eps, skip_split=True):
    """Per (point, triangle) pair: the algorithm's minority polygon against
    shapely's exact piece of the triangle with the minority's visibility
    (occluded part when the majority vertices are visible, else the visible
    part), vertex by vertex: every exact vertex (the odd corner, each edge
    crossing) has an algorithm vertex within eps |e_max| of it, every
    algorithm vertex lies within eps |e_max| of the exact piece's boundary
    (an MF point is a true outline point: it may be accepted on a straight
    outline because RSB's d1, d2 lie up to eps inside it), and the signed
    areas agree to the first-order RSB bound."""
    dom = ld.domains
    mask = unary_union(occ.shapes())
    worst = 0.0
    for i in range(len(dom.triangles)):
        tri = dom.triangles[i, :, :2]
        if dom.minority_counts[i, 1] and skip_split:
            continue
        T = Polygon(tri)
        piece = T.intersection(mask) if not dom.minority_visible[i] else T.difference(mask)
        k = dom.minority_counts[i, 0]
        ours = dom.minority[i, 0, :k, :2]
        L = max(np.linalg.norm(tri[j] - tri[(j + 1) % 3]) for j in range(3))
        if piece.area < 1e-12:
            assert k == 0
            continue
        exact_v = np.asarray(piece.exterior.coords)[:-1]
        d = np.linalg.norm(ours[:, None] - exact_v[None], axis=2)
        to_boundary = max(piece.exterior.distance(Point(*v)) for v in ours)
        worst = max(worst, to_boundary / (eps * L), d.min(axis=0).max() / (eps * L))
        assert to_boundary <= eps * L + 1e-9 and d.min(axis=0).max() <= eps * L + 1e-9
        e1, e2 = tri[1] - tri[0], tri[2] - tri[0]  # 2-D: numpy 2 has no 2-D cross product
        unit = np.array([0, 0, 1.0]) * np.sign(e1[0] * e2[1] - e1[1] * e2[0])
        got = abs(dom.visible_area(unit)[i] - (T.area if dom.base_visible[i] else 0.0))
        assert abs(got - piece.area) <= rsb_area_bound(tri, piece, eps) + 1e-12
    return worst


@pytest.mark.parametrize("name", [n for n in STRAIGHT if not n.startswith("C000")])
def test_configuration_polygons_vertex_by_vertex(name):
    occ, _ = STRAIGHT[name]
    pts, nrm = _points()
    _, res = visible_area_per_point(plane_light(TRI), occ, PAPER, pts, nrm)
    _pair_polygons_match(res.pieces, occ, PAPER.epsilon)


SQUARE = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
QUADS = {
    # name: (occluder, Section 4 case (a)..(d) as 0..3)
    "a_band": (LightPlaneOccluder(polygons=[[(0.8, -1), (1.2, -1), (1.2, 3), (0.8, 3)]]), 0),
    "a_clear": (LightPlaneOccluder(), 0),
    "b_corner": (LightPlaneOccluder(polygons=[[(-3, -3), (4, -3), (-3, 4)]]), 1),
    "b_corner_visible": (LightPlaneOccluder(polygons=[[(4.2, -3), (9, -3), (9, 9), (-3, 9), (-3, 3.0)]]), 1),
    "c_half": (LightPlaneOccluder(polygons=[[(-1, -1), (0.7, -1), (0.7, 3), (-1, 3)]]), 2),
    "d_band": (LightPlaneOccluder(polygons=[[(2.5, -1), (3.5, -1), (-1, 3.5), (-1, 2.5)]]), 3),
    # q1 and q3 occluded by two corner wedges, q0, q2 and the crossing (1, 1)
    # visible: the diagonal q1-q3 (its ends differ from V(i)).
    "d_corners": (LightPlaneOccluder(polygons=[[(0.4, -1), (4, -1), (4, 2.6)], [(-1, 0.4), (-1, 4), (2.6, 4)]]), 3),
}


@pytest.mark.parametrize("name", list(QUADS))
def test_quad_cases_at_paper_tolerances(name):
    occ, case = QUADS[name]
    light = plane_light(SQUARE)
    pts, nrm = above_points(np.random.default_rng(2).uniform(0.2, 1.6, (16, 2)), 1e3)
    area, res = visible_area_per_point(light, occ, PAPER, pts, nrm)
    ld = res.pieces
    assert np.all(ld.quad_case[:, 0] == case)
    _pair_polygons_match(ld, occ, PAPER.epsilon)
    exact = exact_visible(SQUARE, occ).area
    # Summed over the two triangles of the chosen diagonal, each bounded as above.
    mask = unary_union(occ.shapes()) if occ.shapes() else Polygon()
    for p in range(len(pts)):
        bound = 0.0
        for i in np.flatnonzero(ld.pair_point == p):
            T = Polygon(ld.domains.triangles[i, :, :2])
            bound += rsb_area_bound(ld.domains.triangles[i, :, :2], T.intersection(mask), PAPER.epsilon)
        assert abs(area[p] - exact) <= bound + 1e-12
    if case == 1:  # the diagonal through the odd corner q0
        assert np.all(ld.quad_choice[:, 0] == 0)
    if case == 3:
        # V(i) at the diagonals' crossing (1, 1) decides: the chosen
        # diagonal's ends differ from V(i) (Section 4 (d)).
        i_occluded = any(g.contains(Point(1, 1)) for g in occ.shapes())
        q0_occluded = any(g.contains(Point(0, 0)) for g in occ.shapes())
        want = 0 if q0_occluded != i_occluded else 1
        assert np.all(ld.quad_choice[:, 0] == want)
        assert name != "d_corners" or want == 1


def test_reversed_polygons_have_negative_area():
    # visible_area is signed (a contour integral, like Lambert's): measured
    # against the light's normal a clockwise triangle counts negative, and a
    # minority polygon traversed against its triangle adds instead of
    # removing.
    from penumbra.core.sources.triangle_source import TriangleDomains
    tri = np.array([[[0, 0, 0], [2, 0, 0], [0, 2, 0]]], float)
    minority = np.zeros((1, 2, 7, 3))
    minority[0, 0, :3] = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]  # area 0.5, same orientation
    minority[0, 0, 3:] = [0, 1, 0]
    def dom(t, m, vis=False):
        return TriangleDomains(config=np.zeros(1, np.uint8), base_visible=np.array([True]), minority=m,
                               minority_counts=np.array([[3, 0]]), minority_visible=np.array([vis]), triangles=t,
                               tests=np.zeros(1, np.int64), mf_accepted=np.zeros(1, bool))
    up = np.array([0, 0, 1.0])
    assert dom(tri, minority).visible_area(up)[0] == pytest.approx(2.0 - 0.5)
    rev = minority.copy()
    rev[0, 0, :3] = minority[0, 0, 2::-1]
    assert dom(tri[:, ::-1], rev).visible_area(up)[0] == pytest.approx(-(2.0 - 0.5))
    flipped = minority.copy()
    flipped[0, 0, :3] = flipped[0, 0, 2::-1]
    assert dom(tri, flipped).visible_area()[0] == pytest.approx(2.0 + 0.5)


# ---------------------------------------------------------------------------
# Tests per texel, pinned
# ---------------------------------------------------------------------------

def test_tests_per_point_pinned():
    # A DECISION, not a measurement to tolerate: these exact totals are what
    # the paper preset spends on fixed scenes at seed 0 (rows of points with
    # TDF coherence, a disc C022/C011/C112 mix on a triangle and a band on a
    # square). Any change of cost (a finder probing more or less, coherence
    # lost, an extra RSB) fails here; if the change is intended, update the
    # figures in the same commit and say why.
    n = 24
    xy = np.column_stack([np.linspace(0.1, 1.4, n), np.full(n, 0.35)])
    pts, nrm = above_points(xy, 3.0)
    q = np.arange(n, dtype=np.int64)
    prev = np.arange(n, dtype=np.int64) - 1
    occ = LightPlaneOccluder(discs=[(0.4, 0.4, 0.3)], height=1.0)
    res = shade_light(pts, nrm, plane_light(TRI), occ, PAPER, q, prev)
    band = LightPlaneOccluder(polygons=[[(0.8, -1), (1.1, -1), (1.3, 3), (1.0, 3)]], height=1.0)
    res_q = shade_light(pts, nrm, plane_light(SQUARE), band, PAPER, q, prev)
    print("pinned totals", int(res.tests.sum()), int(res_q.tests.sum()), res.config_counts)
    assert int(res.tests.sum()) == PINNED_TRIANGLE
    assert int(res_q.tests.sum()) == PINNED_SQUARE


PINNED_TRIANGLE = 1266  # decision: paper preset, 24 points, seed 0 (C000 1, C002 3, C022 11, C011 9)
PINNED_SQUARE = 1236  # decision: paper preset, 24 points, seed 0


def test_c002_split_at_paper_tolerances():
    # Section 3.2: a wedge pierces e01 only (tip (1.0, 0.6) inside T). The
    # two crossings d0, d1 on e01, m their midpoint (V(m) != V(v2)), RSB on
    # m -> v2 gives d2, and T splits along m-v2 into (m, v2, v0) and
    # (m, v1, v2), each a C011 with odd vertex m and its own MF.
    wedge = [(0.0, -1), (2.0, -1), (1.0, 0.6)]  # crosses e01 over 0.75 > nu |e01|: VS always finds it
    occ = LightPlaneOccluder(polygons=[wedge])
    light = plane_light(TRI)
    pts, nrm = _points()
    area, res = visible_area_per_point(light, occ, PAPER, pts, nrm)
    area_no, _ = visible_area_per_point(light, occ, PAPER, pts, nrm, minimum_finding=False)
    dom = res.pieces.domains
    assert np.all((res.config & 7) == Config.C002)
    assert np.all(dom.minority_counts[:, 0] >= 3) and np.all(dom.minority_counts[:, 1] >= 3)
    # Exact crossings of e01 (y = 0) with the wedge: x = 0.625 and 1.375, midpoint 1.
    eps_l = PAPER.epsilon * 2.0
    m = dom.minority[:, 0, 0, :2]  # each half starts at its odd vertex m
    np.testing.assert_array_equal(m, dom.minority[:, 1, 0, :2])
    assert np.all(np.abs(m[:, 0] - 1.0) <= eps_l) and np.all(m[:, 1] == 0.0)
    # d2 on m -> v2, within eps |m v2| of where that segment leaves the wedge.
    for i in range(len(pts)):
        seg = LineString([m[i], (0.0, 2.0)])
        cross = seg.intersection(Polygon(wedge).exterior)
        pts_x = np.array([cross.coords[0]] if cross.geom_type == "Point" else [g.coords[0] for g in cross.geoms])
        half_a = dom.minority[i, 0, : dom.minority_counts[i, 0], :2]
        d = np.linalg.norm(half_a[:, None] - pts_x[None], axis=2).min()
        assert d <= PAPER.epsilon * np.linalg.norm(m[i] - [0.0, 2.0]) + 1e-9
    # Both halves carry MF (the tip is nearest v1v2 in half B); MF's vertex
    # brings the polygon nearer the truth than the chords alone.
    exact = exact_visible(TRI, occ).area
    err, err_no = np.abs(area - exact), np.abs(area_no - exact)
    assert np.all(err <= err_no + 1e-12)  # equal where MF finds no point nearer than d1, d2
    assert err.mean() < 0.3 * err_no.mean() and err.max() < 0.5 * err_no.max()
    assert np.mean(res.config & MF_USED != 0) > 0.8
