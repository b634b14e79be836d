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

import penumbra.core.minimum_finding as mf_mod
from lightplane import LightPlaneOccluder, above_points, exact_visible, plane_light, visible_area_per_point
from penumbra.core.configurations import MF_USED, Config
from penumbra.core.reference import exact_shadow_factor_spheres
from penumbra.core.analytic_visibility import SphereOccluders
from penumbra.core.segment_probe import SegmentProbe
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light
from penumbra.core.tdf import tdf
from penumbra.core.visibility import Visibility
from penumbra.core.voronoi_search import voronoi_search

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
    res = _mf(monkeypatch, lambda f: 1.0 - (f - 0.5) ** 2 * 0.5 + 0.0 * f)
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
    """Occluder in the plane z = 0 around apex v0 = (0, 0) of the triangle
    (0,0), (2,0), (0,2): a point at fraction s along v0 -> v(f) (v(f) on the
    empty edge x + y = 2) is occluded iff s < S(f). So d(f) = S(f) v(f),
    D(f) = sqrt(2) (1 - S(f)) exactly, seen from a point straight above."""

    def __init__(self, S):
        super().__init__(segment_epsilon=0.0)
        self.S = S

    def _blocked(self, origins, targets):
        d = targets - origins
        t = -origins[:, 2] / d[:, 2]
        hit = origins + t[:, None] * d
        s = (hit[:, 0] + hit[:, 1]) / 2.0
        f = np.where(s > 0, hit[:, 1] / np.maximum(hit[:, 0] + hit[:, 1], 1e-300), 0.0)
        return s < self.S(f)


def test_mf_on_a_real_outline_finds_the_nearest_point():
    # Real D(f) evaluations (V(i) test and inner RSB at mu/10), outline
    # S(f) = 0.5 + 0.3 sin(pi f): nearest the edge at f = 0.5, D = sqrt2 * 0.2.
    S = lambda f: 0.5 + 0.3 * np.sin(np.pi * f)  # noqa: E731
    n = 64
    V = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    pts = np.tile([[0.4, 0.4, 1e3]], (n, 1))
    res = mf_mod.minimum_finding(_StarOutline(S), pts, np.broadcast_to(V, (n, 3, 3)), np.tile([1.0, 0, 0], (n, 1)),
                                 np.tile([0, 1.0, 0], (n, 1)), np.ones(n, bool), np.arange(n), np.zeros(n, int),
                                 np.zeros(n, int), 0, 0.333, 0.1)
    # A random mid drawn within ~0.01 of an end puts D(midlo) and D(mid)
    # within the inner RSB's noise of each other, and Fig. 4 may then shrink
    # onto that end: 3 of these 64 units (decided by the seed) do.
    assert res.returned_true.all() and res.accepted.sum() == 61
    ok = res.accepted
    f = res.point[:, 1] / res.point[:, :2].sum(axis=1)
    assert np.abs(f[ok] - 0.5).max() <= 0.333
    d_true = np.sqrt(2.0) * (1.0 - S(f))
    # d(m) lies on the outline to within the inner RSB's tolerance (mu/10 of |i v(f)|).
    assert np.abs(res.distance - d_true).max() <= 0.0333 * np.sqrt(2.0) * 0.5 + 1e-9
    assert res.distance[ok].max() < np.sqrt(2.0) * (1 - 0.5 - 0.3 * np.sin(np.pi * (0.5 - 0.333)))


# ---------------------------------------------------------------------------
# TDF coherence (Section 2.2): which interval each state searches
# ---------------------------------------------------------------------------

class _Recording(Visibility):
    """Segments along x from 0 to 1 (row in the origin's y); occluded where
    x lies in [lo_i, hi_i]. Records every probed (row, x)."""

    def __init__(self, lo, hi):
        super().__init__(segment_epsilon=0.0)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        self.log = []

    def _blocked(self, origins, targets):
        row = origins[:, 1].astype(int)
        x = targets[:, 0]
        self.log.append((row.copy(), x.copy()))
        return (x >= self.lo[row]) & (x <= self.hi[row])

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
