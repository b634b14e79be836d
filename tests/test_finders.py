"""The 1-D finders (paper Section 2) against exact step functions.

The segments run along the x axis from 0 to 1; an occluder is a set of
x-intervals, so the true discontinuities are known exactly.
"""
import numpy as np

from penumbra.core.finders.edge_sweep import chain_depth, sweep_edges
from penumbra.core.finders.rsb import max_rsb_steps, rsb
from penumbra.core.finders.segment_probe import SegmentProbe
from penumbra.core.finders.voronoi_search import voronoi_search
from penumbra.core.visibility.interface import Visibility


class IntervalsOnX(Visibility):
    """Segment i is occluded where the target's x lies in [lo_i, hi_i] (per segment)."""

    def __init__(self, lo, hi):
        super().__init__(segment_epsilon=0.0)
        self.lo = np.atleast_2d(lo)
        self.hi = np.atleast_2d(hi)

    def _blocked(self, origins, targets):
        # The segment's row is encoded in the origin's y coordinate.
        row = origins[:, 1].astype(int)
        x = targets[:, 0][:, None]
        return np.any((x >= self.lo[row]) & (x <= self.hi[row]), axis=1)


def make_probe(vis, m, query=None, seed=0):
    points = np.zeros((m, 3))
    points[:, 1] = np.arange(m)  # row id, see IntervalsOnX
    points[:, 2] = 1.0
    a = np.zeros((m, 3))
    b = np.zeros((m, 3))
    b[:, 0] = 1.0
    query = np.arange(m) if query is None else query
    return SegmentProbe(vis, points, a, b, query, 0, 0, seed)


def test_rsb_error_is_within_epsilon_always():
    rng = np.random.default_rng(1)
    m, eps = 5000, 0.05
    lam = rng.uniform(0, 1, m)
    vis = IntervalsOnX(lam[:, None], np.full((m, 1), 2.0))  # occluded for x >= lambda
    probe = make_probe(vis, m)
    idx = np.arange(m)
    est = rsb(probe, idx, np.zeros(m), np.ones(m), np.ones(m, bool), eps)
    assert np.abs(est - lam).max() <= eps
    assert probe.tests.max() <= max_rsb_steps(1.0, eps)


def test_rsb_mean_is_continuous_in_the_true_location():
    # The no-banding property: averaged over random seeds, the estimate follows
    # the true location smoothly; plain bisection (first probe at 1/2) jumps.
    eps, seeds = 0.05, 400
    lam = np.linspace(0.2, 0.8, 241)  # spacing 0.0025, far below eps
    m = lam.size * seeds
    lam_rep = np.repeat(lam, seeds)
    vis = IntervalsOnX(lam_rep[:, None], np.full((m, 1), 2.0))
    probe = make_probe(vis, m)
    est = rsb(probe, np.arange(m), np.zeros(m), np.ones(m), np.ones(m, bool), eps)
    mean = est.reshape(lam.size, seeds).mean(axis=1)
    assert np.abs(mean - lam).max() < 0.25 * eps
    assert np.abs(np.diff(mean)).max() < 6 * (lam[1] - lam[0])
    # Deterministic bisection on the same grid: a staircase with jumps ~2 eps.
    lo, hi = np.zeros(lam.size), np.ones(lam.size)
    while (hi - lo).max() >= 2 * eps:
        mid = 0.5 * (lo + hi)
        left = mid >= lam
        hi, lo = np.where(left, mid, hi), np.where(left, lo, mid)
    staircase = 0.5 * (lo + hi)
    assert np.abs(np.diff(staircase)).max() > eps


def test_voronoi_search_finds_every_gap_wider_than_nu():
    rng = np.random.default_rng(2)
    m, nu = 4000, 0.25
    width = rng.uniform(nu * 1.0001, 0.5, m)
    start = rng.uniform(0.0, 1.0 - width)
    vis = IntervalsOnX(start[:, None], (start + width)[:, None])
    probe = make_probe(vis, m)
    found, x = voronoi_search(probe, np.arange(m), np.zeros(m), np.ones(m), np.ones(m, bool), nu)
    assert found.all()
    assert np.all((x >= start) & (x <= start + width))


def test_voronoi_search_gives_up_on_an_empty_segment_within_its_budget():
    m, nu = 1000, 0.25
    vis = IntervalsOnX(np.full((m, 1), 5.0), np.full((m, 1), 6.0))
    probe = make_probe(vis, m)
    found, _ = voronoi_search(probe, np.arange(m), np.zeros(m), np.ones(m), np.ones(m, bool), nu)
    assert not found.any()
    # Every gap halves once it is >= nu: at most 2/nu + 1 probes.
    assert probe.tests.max() <= 2 / nu + 1
    assert probe.tests.min() >= 1 / nu - 1


def test_chain_depth_matches_a_direct_walk():
    rng = np.random.default_rng(3)
    n = 2000
    parent = np.where(rng.uniform(size=n) < 0.9, np.arange(n) - 1, -1)
    parent[0] = -1
    expected = np.zeros(n, dtype=int)
    for i in range(n):
        expected[i] = 0 if parent[i] < 0 else expected[parent[i]] + 1
    assert np.array_equal(chain_depth(parent), expected)


def moving_occluder_rows(rows, cols, seed=4):
    """Each row is a sweep: an occluded interval that drifts slowly along x."""
    rng = np.random.default_rng(seed)
    centre = rng.uniform(0.3, 0.7, rows)[:, None] + np.linspace(-0.4, 0.4, cols)[None, :]
    half = rng.uniform(0.05, 0.2, rows)[:, None] * np.ones((1, cols))
    lo, hi = (centre - half).ravel(), (centre + half).ravel()
    prev = np.arange(rows * cols) - 1
    prev[::cols] = -1
    return lo, hi, prev


def run_sweep(lo, hi, prev, eps=0.05, nu=0.25, seed=0):
    m = lo.size
    vis = IntervalsOnX(lo[:, None], hi[:, None])
    probe = make_probe(vis, m, seed=seed)
    v0 = ~((0.0 >= lo) & (0.0 <= hi))
    v1 = ~((1.0 >= lo) & (1.0 <= hi))
    count, p = sweep_edges(probe, v0, v1, prev, eps, nu)
    return count, p, probe.tests


def test_tdf_coherence_saves_tests_and_keeps_the_answers():
    lo, hi, prev = moving_occluder_rows(64, 60)
    count_c, p_c, tests_c = run_sweep(lo, hi, prev)
    count_0, p_0, tests_0 = run_sweep(lo, hi, np.full_like(prev, -1))
    # Truth: discontinuities at lo and hi where they fall inside (0, 1).
    truth = (lo > 0).astype(int) + (hi < 1).astype(int)
    wide = (np.minimum(hi, 1) - np.maximum(lo, 0)) > 0.25
    assert np.array_equal(count_c[wide], truth[wide])
    assert np.array_equal(count_0[wide], truth[wide])
    two = (count_c == 2) & (count_0 == 2)
    assert np.abs(p_c[two] - p_0[two]).max() <= 2 * 0.05
    assert np.abs(p_c[two, 0] - lo[two]).max() <= 0.05
    # Where the previous pixel also had two, the P = 2 guess replaces the search.
    inner = (truth == 2) & (prev >= 0) & (truth[np.maximum(prev, 0)] == 2)
    assert tests_c[inner].sum() < 0.92 * tests_0[inner].sum()
    assert tests_c.sum() < tests_0.sum()


def test_sweep_is_identical_however_the_rows_are_chunked():
    rows, cols = 21, 30
    lo, hi, prev = moving_occluder_rows(rows, cols, seed=5)
    whole = run_sweep(lo, hi, prev)
    for chunks in (1, 7, 21):
        parts = []
        for r in np.array_split(np.arange(rows), chunks):
            sel = (r[:, None] * cols + np.arange(cols)).ravel()
            local_prev = np.where(prev[sel] >= 0, np.arange(sel.size) - 1, -1)
            vis = IntervalsOnX(lo[sel][:, None], hi[sel][:, None])
            probe = make_probe(vis, sel.size, query=sel)
            v0 = ~((0.0 >= lo[sel]) & (0.0 <= hi[sel]))
            v1 = ~((1.0 >= lo[sel]) & (1.0 <= hi[sel]))
            parts.append(sweep_edges(probe, v0, v1, local_prev, 0.05, 0.25))
        count = np.concatenate([c for c, _ in parts])
        p = np.concatenate([q for _, q in parts])
        assert np.array_equal(count, whole[0])
        assert np.array_equal(p, whole[1], equal_nan=True)


def test_rsb_searches_two_intervals_of_one_segment_in_one_batch():
    # A shadow band [lo, hi] on every segment: its two ends searched on
    # [0, m] and [m, 1] (TDF's halves) in ONE call, segments repeated, each
    # search with its own salt. Both ends within eps of the exact band, tests
    # within the bisection's bound for its interval, and answers and test
    # counts those of two separate calls (the batch changes nothing).
    rng = np.random.default_rng(5)
    m, eps = 400, 0.01
    lo = rng.uniform(0.05, 0.45, m)
    hi = rng.uniform(0.55, 0.95, m)
    mid = np.full(m, 0.5)
    vis = IntervalsOnX(lo[:, None], hi[:, None])
    idx = np.arange(m)
    probe = make_probe(vis, m)
    both = rsb(probe, np.concatenate([idx, idx]), np.concatenate([np.zeros(m), mid]),
               np.concatenate([mid, np.ones(m)]), np.concatenate([np.ones(m, bool), np.zeros(m, bool)]), eps,
               np.repeat([1, 2], m))
    assert np.abs(both[:m] - lo).max() <= eps and np.abs(both[m:] - hi).max() <= eps
    assert probe.tests.max() <= 2 * max_rsb_steps(0.5, eps) and probe.tests.min() >= 2
    apart = make_probe(vis, m)
    left = rsb(apart, idx, np.zeros(m), mid, np.ones(m, bool), eps, salt=1)
    right = rsb(apart, idx, mid, np.ones(m), np.zeros(m, bool), eps, salt=2)
    assert np.array_equal(both, np.concatenate([left, right]))
    assert np.array_equal(probe.tests, apart.tests)
