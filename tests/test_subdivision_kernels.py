"""Subdivision's vectorised kernels against their definitions: winding number
and edge distance of known polygons, the bounding-box shortcut against the
full edge tests, per-pair sums and row-neighbour flags against plain loops."""
import numpy as np
import pytest

from penumbra.core.sources.subdivision import _near_box, _neighbour_any, _pair_sum, _used_entries, _winding_and_distance


def _edges(polys):
    """(u0, v0, u1, v1) arrays (k, E) of polygons (E, k, 2)."""
    u0, v0 = polys[..., 0].T.copy(), polys[..., 1].T.copy()
    return u0, v0, np.roll(u0, -1, axis=0), np.roll(v0, -1, axis=0)


def _segment_distance2(p, a, b):
    """Squared distance from p to segment ab, by the closed form (numpy-free scalars)."""
    ab = b - a
    t = min(max(float(np.dot(p - a, ab) / np.dot(ab, ab)), 0.0), 1.0)
    d = p - (a + t * ab)
    return float(d @ d)


def test_winding_and_distance_of_a_square_and_a_doubled_triangle():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])  # counter-clockwise
    pts = np.array([[1.0, 1.0], [0.5, 1.5], [3.0, 1.0], [1.0, -0.5], [-1.0, -1.0], [1.9, 0.1]])
    polys = np.broadcast_to(square, (len(pts), 4, 2))
    wind, d2 = _winding_and_distance(pts[:, 0], pts[:, 1], *_edges(polys))
    assert wind.tolist() == [1, 1, 0, 0, 0, 1]
    exact = [min(_segment_distance2(p, square[i], square[(i + 1) % 4]) for i in range(4)) for p in pts]
    np.testing.assert_allclose(d2, exact, rtol=1e-12)
    assert d2[0] == 1.0 and d2[2] == 1.0 and d2[4] == 2.0
    # Clockwise: -1 inside. A triangle traversed twice (6 vertices): 2.
    wind, _ = _winding_and_distance(pts[:1, 0], pts[:1, 1], *_edges(square[::-1][None]))
    assert wind.tolist() == [-1]
    tri = np.array([[-1.0, -1.0], [4.0, -1.0], [1.0, 4.0]])
    wind, _ = _winding_and_distance(pts[:1, 0], pts[:1, 1], *_edges(np.vstack([tri, tri])[None]))
    assert wind.tolist() == [2]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_points_far_from_the_box_have_the_answer_the_edge_tests_give(seed):
    # The shortcut may only skip points whose full edge tests say: winding 0
    # and farther than the margin from every edge.
    r = np.random.default_rng(seed)
    n, k = 4000, 7
    ang = np.sort(r.uniform(0, 2 * np.pi, (n, k)), axis=1)
    rad = r.uniform(0.2, 1.0, (n, k))
    centre = r.uniform(-1, 1, (n, 1, 2))
    polys = centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=2)
    polys[::3] = polys[::3, ::-1]  # both orientations
    x, y = r.uniform(-3, 3, n), r.uniform(-3, 3, n)
    margin = r.choice([0.0, 0.01, 0.3], n)
    near = _near_box(x, y, polys[..., 0], polys[..., 1], np.arange(n), margin, np.abs(x) + np.abs(y))
    wind, d2 = _winding_and_distance(x, y, *_edges(polys))
    far = ~near
    assert 0.2 < far.mean() < 0.95  # the shortcut is exercised both ways
    assert np.all(wind[far] == 0)
    assert np.all(d2[far] > margin[far] ** 2)
    # Points just outside a box edge (within the margin) stay near.
    lo = polys[:, :, 0].min(axis=1)
    x_in, y_in = lo - 0.5 * margin, polys[:, 0, 1]
    reach = np.abs(x_in) + np.abs(y_in)
    assert np.all(_near_box(x_in, y_in, polys[..., 0], polys[..., 1], np.arange(n), margin, reach))
    # Non-finite coordinates are never skipped: the edge tests decide. (A
    # point's coordinates are finite unless its triangle's are, and then
    # the caller's reach is not finite either.)
    one = np.zeros(1, int)
    nan_poly = polys[:1].copy()
    nan_poly[0, 2, 1] = np.nan
    assert _near_box(np.array([0.0]), np.array([9.0]), nan_poly[..., 0], nan_poly[..., 1], one, np.array([0.1]),
                     np.array([9.0]))[0]
    assert _near_box(np.array([np.nan]), np.array([9.0]), polys[:1, :, 0], polys[:1, :, 1], one, np.array([0.1]),
                     np.array([np.nan]))[0]
    assert _near_box(np.array([np.inf]), np.array([9.0]), polys[:1, :, 0], polys[:1, :, 1], one, np.array([0.1]),
                     np.array([np.inf]))[0]


def test_used_entries_lists_each_rows_points_in_order():
    row, j, first = _used_entries(np.array([3, 0, 2, 1]))
    assert row.tolist() == [0, 0, 0, 2, 2, 3]
    assert j.tolist() == [0, 1, 2, 0, 1, 0]
    assert first.tolist() == [0, 3, 3, 5]


def test_pair_sum_is_add_at():
    r = np.random.default_rng(3)
    idx = r.integers(0, 50, 3000)
    counts = r.integers(0, 30, 3000)
    ref = np.zeros(60, np.int64)
    for i, c in zip(idx, counts):
        ref[i] += c
    got = _pair_sum(idx, counts, 60)
    assert got.dtype == np.int64 and np.array_equal(got, ref)


def test_neighbour_any_flags_the_row_neighbours_only():
    # Two rows (0-1-2-3, 4-5) and a point 6 whose predecessor, 1, has two
    # successors (a restricted sweep): flags come from prev and next only.
    prev = np.array([-1, 0, 1, 2, -1, 4, 1])
    r = np.random.default_rng(4)
    flag = r.random((7, 3)) < 0.4
    ref = np.zeros_like(flag)
    for i, p in enumerate(prev):
        if p >= 0:
            ref[i] |= flag[p]
            ref[p] |= flag[i]
    assert np.array_equal(_neighbour_any(prev, flag), ref)

