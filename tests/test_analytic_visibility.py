"""Analytic visibility backends (dev/analytic_visibility.py) against
hand-computed segment and ray cases, and against each other on random
segments (independent implementations of the same box)."""
import numpy as np
import pytest

from penumbra.dev import analytic_visibility as av

BOX_LO, BOX_HI = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])


def box_soup(lo, hi):
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return v, tris


def seg(*pairs):
    a = np.array([p[0] for p in pairs], float)
    b = np.array([p[1] for p in pairs], float)
    return a, b


# Segments and whether they cross the surface of the unit sphere / [-1,1]^3 box.
CASES = [
    (((0, 0, -5), (0, 0, 5)), True),  # straight through
    (((0, 0, -5), (0, 0, -2)), False),  # stops short
    (((2, 0, -5), (2, 0, 5)), False),  # passes beside
    (((0, 0, 0), (0, 0, 5)), True),  # starts inside, leaves
    (((0, 0, -0.5), (0, 0, 0.5)), False),  # wholly inside: no surface crossed
]


@pytest.mark.parametrize("backend", ["sphere", "box", "soup", "hull"])
def test_segment_cases(backend):
    if backend == "sphere":
        vis = av.SphereOccluders([[0, 0, 0]], [1.0], segment_epsilon=0.0)
    elif backend == "box":
        vis = av.ConvexPolytopes.box(BOX_LO, BOX_HI, segment_epsilon=0.0)
    elif backend == "hull":
        v, _ = box_soup(BOX_LO, BOX_HI)
        vis = av.ConvexPolytopes.from_vertices(v, segment_epsilon=0.0)
    else:
        vis = av.TriangleSoup(*box_soup(BOX_LO, BOX_HI), segment_epsilon=0.0)
    a, b = seg(*[c[0] for c in CASES])
    assert vis.occluded(a, b).tolist() == [c[1] for c in CASES]
    assert vis.tests == 5 and vis.calls == 1
    # The corner (0.9, 0.9, 0) is inside the box but outside the sphere.
    a, b = seg(((0.9, 0.9, -5), (0.9, 0.9, 5)))
    assert vis.occluded(a, b)[0] == (backend != "sphere")


def test_segment_epsilon_keeps_surfaces_from_shadowing_themselves():
    vis = av.ConvexPolytopes.box(BOX_LO, BOX_HI)
    a = np.array([[0.2, 0.3, 1.0], [0.2, 0.3, 1.0]])  # on the top face
    b = np.array([[0.5, 0.0, 4.0], [0.5, 0.0, -4.0]])  # light above / below
    assert vis.occluded(a, b).tolist() == [False, True]


def test_box_matches_triangle_soup_on_random_segments():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(-3, 3, (4000, 3)), rng.uniform(-3, 3, (4000, 3))
    lo, hi = np.array([-1.0, -0.5, -0.2]), np.array([0.7, 1.2, 0.9])
    got = av.ConvexPolytopes.box(lo, hi).occluded(a, b)
    soup = av.TriangleSoup(*box_soup(lo, hi)).occluded(a, b)
    hull = av.ConvexPolytopes.from_vertices(box_soup(lo, hi)[0]).occluded(a, b)
    assert 0.1 < got.mean() < 0.9
    assert (got == soup).mean() > 0.999 and np.array_equal(got, hull)


def test_sphere_matches_distance_test_on_random_segments():
    # A segment crosses a sphere's surface iff one end is inside and the
    # other outside, or both outside and the closest point is inside.
    rng = np.random.default_rng(2)
    a, b = rng.uniform(-2, 2, (5000, 3)), rng.uniform(-2, 2, (5000, 3))
    c, r = np.array([0.2, -0.1, 0.3]), 0.9
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", c - a, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    closest = np.linalg.norm(a + t[:, None] * d - c, axis=1)
    ina, inb = np.linalg.norm(a - c, axis=1) < r, np.linalg.norm(b - c, axis=1) < r
    expect = (ina != inb) | (~ina & ~inb & (closest < r))
    got = av.SphereOccluders([c], [r], segment_epsilon=0.0).occluded(a, b)
    assert np.array_equal(got, expect)


def test_first_hits_sphere():
    vis = av.SphereOccluders([[0, 0, 0], [0, 0, 10]], [1.0, 2.0])
    o = np.array([[0, 0, -5.0], [0, 0, 0.0], [3, 0, 0.0], [0, 0, 20.0], [0, 0, -5.0]])
    d = np.array([[0, 0, 2.0], [1, 0, 0.0], [0, 1, 0.0], [0, 0, -1.0], [0, 0, 1.0]])
    hit, dist, nrm, face = vis.first_hit(o[:4], d[:4])
    assert hit.tolist() == [True, True, False, True]
    assert dist[[0, 1, 3]] == pytest.approx([4.0, 1.0, 8.0])
    assert nrm[0] == pytest.approx([0, 0, -1]) and nrm[1] == pytest.approx([-1, 0, 0])  # faces the origin
    assert nrm[3] == pytest.approx([0, 0, 1])
    assert face.tolist() == [0, 0, -1, 1]
    hit, _, _, face = vis.first_hit(o[4:], d[4:], max_distance=3.9)
    assert not hit[0] and face[0] == -1


def test_first_hits_polytopes_and_soup():
    boxes = av.ConvexPolytopes([av.box_planes(BOX_LO, BOX_HI), av.box_planes([3, -1, -1], [4, 1, 1])])
    soup = av.TriangleSoup(*box_soup(BOX_LO, BOX_HI))
    o = np.array([[0, 0, -5.0], [0.5, 0.2, 0.0], [-5, 0, 0.0], [10, 0, 0.0]])
    d = np.array([[0, 0, 1.0], [1, 0, 0.0], [1, 0, 0.0], [-1, 0, 0.0]])
    hit, dist, nrm, face = boxes.first_hit(o, d)
    assert hit.all()
    assert dist == pytest.approx([4.0, 0.5, 4.0, 6.0])
    assert nrm == pytest.approx(np.array([[0, 0, -1], [-1, 0, 0], [-1, 0, 0], [1, 0, 0.0]]))
    # Planes are +x, +y, +z, -x, -y, -z; the second box's are numbered 6..11.
    assert face.tolist() == [5, 0, 3, 6]
    hit, dist, nrm, face = soup.first_hit(o[:3], d[:3])
    assert hit.all() and dist == pytest.approx([4.0, 0.5, 4.0])
    assert nrm == pytest.approx(np.array([[0, 0, -1], [-1, 0, 0], [-1, 0, 0.0]]))
    assert np.all(face >= 0)
    hit, dist, _, face = soup.first_hit(np.array([[5.0, 5, 5]]), np.array([[1.0, 0, 0]]))
    assert not hit[0] and face[0] == -1 and np.isinf(dist[0])


def test_pyramid_and_torus():
    planes = av.pyramid_planes([0, 0, 2], [0, 0, 0], 1.0, 6)
    vis = av.ConvexPolytopes([planes], segment_epsilon=0.0)
    a = np.array([[0, 0, 1.0], [0, 0, -1.0], [0.9, 0, 1.5]])
    b = np.array([[0, 0, 5.0], [0, 0, -3.0], [0.9, 0, 5.0]])
    # From inside up through the apex; below the base; beside the apex.
    assert vis.occluded(a, b).tolist() == [True, False, False]
    same = av.ConvexPolytopes.from_vertices(av.pyramid_vertices([0, 0, 2], [0, 0, 0], 1.0, 6), segment_epsilon=0.0)
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-2, 3, (3000, 3)), rng.uniform(-2, 3, (3000, 3))
    assert np.array_equal(vis.occluded(a, b), same.occluded(a, b))
    torus = av.TriangleSoup(*av.torus_mesh([0, 0, 0], 1.0, 0.3))
    a = np.array([[0, 0, -2.0], [1.0, 0, -2.0]])
    b = np.array([[0, 0, 2.0], [1.0, 0, 2.0]])
    assert torus.occluded(a, b).tolist() == [False, True]  # through the hole / the tube


def test_union():
    s = av.SphereOccluders([[0, 0, 5]], [1.0])
    b = av.ConvexPolytopes.box(BOX_LO, BOX_HI)
    u = av.Union(s, b)
    o = np.array([[0, 0, -5.0], [0, 0, 10.0], [5, 5, 5.0]])
    t = np.array([[0, 0, 2.0], [0, 0, 4.5], [6, 6, 6.0]])
    assert u.occluded(o, t).tolist() == [True, True, False]
    assert u.tests == 3 and s.tests == 0  # counted once, by the union
    hit, dist, _, face = u.first_hit(o, t - o)
    assert hit.tolist() == [True, True, False]
    assert dist[:2] == pytest.approx([4.0, 4.0])
    assert face[:2].tolist() == [1 + 5, 0]  # box faces come after the sphere's


def test_bad_input():
    with pytest.raises(ValueError, match="radii"):
        av.SphereOccluders([[0, 0, 0]], [-1.0])
    with pytest.raises(ValueError, match="origins"):
        av.SphereOccluders([[0, 0, 0]], [1.0]).occluded(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        av.ConvexPolytopes.box(BOX_LO, BOX_HI).first_hit(np.full((1, 3), np.nan), np.ones((1, 3)))
    with pytest.raises(ValueError, match="box"):
        av.ConvexPolytopes.box([0, 0, 0], [0, 1, 1])
    with pytest.raises(ValueError, match="coplanar"):
        av.ConvexPolytopes.from_vertices(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]))
    with pytest.raises(ValueError, match="triangles"):
        av.TriangleSoup(np.zeros((3, 3)), np.array([[0, 1, 5]]))
