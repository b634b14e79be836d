"""Minimum Finding (Section 3.3, Fig. 4) against known boundaries."""
import numpy as np
from lightplane import LightPlaneOccluder

from penumbra.core.finders.minimum_finding import minimum_finding

V = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])


def _run(occ, d1, d2, n=32, mu=0.05, seed=0, v_edge=True):
    pts = np.tile([[0.4, 0.4, 1e3]], (n, 1))
    res = minimum_finding(occ, pts, np.broadcast_to(V, (n, 3, 3)), np.tile(d1, (n, 1)), np.tile(d2, (n, 1)),
                          np.full(n, v_edge), np.arange(n), np.zeros(n, int), np.zeros(n, int), seed, mu, 0.1)
    return res


def test_disc_minimum_found_within_tolerance():
    # Disc centred at v0: its outline is nearest to v1v2 at (r/sqrt2, r/sqrt2).
    r = 0.9
    occ = LightPlaneOccluder(discs=[(0.0, 0.0, r)])
    res = _run(occ, [r, 0, 0], [0, r, 0])
    assert np.all(res.returned_true) and np.all(res.accepted)
    h = np.sqrt(2.0)  # distance of v0 to the edge x + y = 2
    true_min = h - r
    # Within mu in f the distance exceeds the minimum by O(mu^2); RSB adds mu/10.
    assert np.all(res.distance >= true_min - 0.01)
    assert np.all(res.distance <= true_min + 0.02)
    assert np.allclose(np.linalg.norm(res.point[:, :2], axis=1), r, atol=0.01)
    assert np.all(res.tests > 0)


def test_straight_boundary_is_not_accepted():
    # Half-plane x + y < 1: the outline is the chord itself: D has no interior minimum.
    occ = LightPlaneOccluder(polygons=[[(-3, -3), (4, -3), (-3, 4)]])
    res = _run(occ, [1, 0, 0], [0, 1, 0])
    assert not np.any(res.accepted)


def test_outline_bending_towards_apex_not_accepted():
    # v0 visible, a disc covers v1v2 and bulges towards v0 (D concave
    # downward): the chord d1-d2 lies inside the occluder, V(i) = V(v(f))
    # everywhere, so no D evaluation needs an RSB and nothing is inserted.
    x = 1.6 - np.sqrt(1.9**2 - 1.6**2)
    res = _run(LightPlaneOccluder(discs=[(1.6, 1.6, 1.9)]), [x, 0, 0], [0, x, 0], v_edge=False)
    assert not np.any(res.accepted)
    assert res.tests.max() <= 12  # one test per D evaluation, no RSB


def test_deterministic_and_lockstep_independent():
    occ = LightPlaneOccluder(discs=[(0.0, 0.0, 0.9)])
    a = _run(occ, [0.9, 0, 0], [0, 0.9, 0], n=16)
    b = _run(occ, [0.9, 0, 0], [0, 0.9, 0], n=16)
    np.testing.assert_array_equal(a.point, b.point)
    # A unit's answer does not depend on which other units share the batch.
    c = _run(occ, [0.9, 0, 0], [0, 0.9, 0], n=40)
    np.testing.assert_array_equal(a.point, c.point[:16])
