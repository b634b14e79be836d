"""Visibility backends: BVHTree and Embree against an analytic cube, first
hits, the segment trim, and agreement between the two backends."""
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.core.visibility.backends import make_visibility  # noqa: E402
from penumbra.core.visibility.bvh import BVHTreeVisibility  # noqa: E402

try:
    from penumbra.core.visibility.embree import EmbreeVisibility

    EmbreeVisibility(np.eye(3), [[0, 1, 2]])
    HAVE_EMBREE = True
except RuntimeError:
    HAVE_EMBREE = False


def unit_cube(centre=(0.0, 0.0, 0.0), half=0.5):
    c = np.asarray(centre, dtype=float)
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * half + c
    t = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, t


def segment_hits_box(o, t, lo, hi):
    """Analytic slab test: does the segment o->t meet the box [lo, hi]?"""
    d = t - o
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (lo - o) / d
        b = (hi - o) / d
    t0 = np.nanmax(np.minimum(a, b), axis=1)
    t1 = np.nanmin(np.maximum(a, b), axis=1)
    return (t0 <= t1) & (t1 >= 0) & (t0 <= 1)


BACKENDS = ["bvh"] + (["embree"] if HAVE_EMBREE else [])


@pytest.mark.parametrize("backend", BACKENDS)
def test_segments_against_cube(backend):
    v, t = unit_cube()
    vis, notice = make_visibility(v, t, backend=backend)
    assert notice is None
    rng = np.random.default_rng(3)
    o = rng.uniform(-2, 2, (20000, 3))
    q = rng.uniform(-2, 2, (20000, 3))
    # Keep segments whose ends are clearly outside the cube.
    out = (np.abs(o).max(axis=1) > 0.52) & (np.abs(q).max(axis=1) > 0.52)
    o, q = o[out], q[out]
    want = segment_hits_box(o, q, -0.5, 0.5)
    # Skip near-grazing segments (within 1e-6 of an edge in slab terms).
    wide = segment_hits_box(o, q, -0.5 - 1e-6, 0.5 + 1e-6)
    narrow = segment_hits_box(o, q, -0.5 + 1e-6, 0.5 - 1e-6)
    clear = wide == narrow
    got = vis.occluded(o, q)
    assert vis.tests == len(o) and vis.calls == 1
    assert np.array_equal(got[clear], want[clear])
    assert 0.1 < want.mean() < 0.9


@pytest.mark.parametrize("backend", BACKENDS)
def test_trim_epsilon_on_surface(backend):
    v, t = unit_cube()
    vis, _ = make_visibility(v, t, backend=backend, segment_epsilon=1e-4)
    # From the top face straight up and out: ends on the surface, not blocked.
    o = np.array([[0.1, 0.2, 0.5], [0.1, 0.2, 0.5], [0.3, -0.1, 0.5]])
    q = np.array([[0.1, 0.2, 2.0], [1.5, 0.2, 1.0], [0.3, -0.1, 0.5 + 1e-3]])
    assert not vis.occluded(o, q).any()
    # Ending on the light's own surface (target on the top face, from above).
    assert not vis.occluded(q[:2], o[:2]).any()
    # Through the cube: from the top face to the bottom side, blocked.
    assert vis.occluded([[0.1, 0.2, 0.5]], [[0.1, 0.2, -2.0]]).all()
    # With no trim, a segment starting on a face may hit it; with trim, it must not.
    zero = np.zeros((1, 3))
    assert not vis.occluded(zero + [0, 0, 0.5], zero + [0, 0, 0.5]).any()  # zero length


@pytest.mark.parametrize("backend", BACKENDS)
def test_first_hit(backend):
    v, t = unit_cube(centre=(0, 0, 1))
    vis, _ = make_visibility(v, t, backend=backend)
    o = np.array([[0.1, 0.0, 3.0], [0.0, 0.1, -1.0], [5.0, 5.0, 5.0], [3.0, 0.0, 1.2]])
    d = np.array([[0, 0, -2.0], [0, 0, 1.0], [0, 0, 1.0], [-1.0, 0, 0]])
    hit, dist, normal, face = vis.first_hit(o, d)
    assert hit.tolist() == [True, True, False, True]
    assert np.allclose(dist[hit], [1.5, 1.5, 2.5], atol=1e-5)
    assert np.allclose(normal[hit], [[0, 0, 1], [0, 0, -1], [1, 0, 0]], atol=1e-6)
    assert np.all(face[hit] >= 0) and face[2] == -1 and np.isinf(dist[2])
    # The face index names the triangle hit: its plane contains the point.
    p = o[hit] + dist[hit, None] * d[hit] / np.linalg.norm(d[hit], axis=1)[:, None]
    tri = v[t[face[hit]]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.allclose(np.einsum("ij,ij->i", p - tri[:, 0], n), 0, atol=1e-5)
    # max_distance cuts hits off.
    hit2, *_ = vis.first_hit(o, d, max_distance=1.0)
    assert not hit2.any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_first_hit_normals_face_the_origin_from_either_side(backend):
    """Rays from outside and from inside the cube (meeting the back of its
    faces): the normal faces the ray's origin either way."""
    v, t = unit_cube(centre=(0, 0, 1))
    vis, _ = make_visibility(v, t, backend=backend)
    o = np.array([[0.1, 0.0, 3.0], [0.1, 0.05, 1.0], [0.0, 0.1, 1.1]])
    d = np.array([[0, 0, -1.0], [0, 0, 1.0], [-1.0, 0, 0]])
    hit, dist, normal, _ = vis.first_hit(o, d)
    assert hit.all() and np.allclose(dist, [1.5, 0.5, 0.5], atol=1e-5)
    assert np.allclose(normal, [[0, 0, 1], [0, 0, -1], [1, 0, 0]], atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_occlusion_answers_are_booleans_and_shapes_are_checked(backend):
    v, t = unit_cube()
    vis, _ = make_visibility(v, t, backend=backend)
    o = np.array([[0.0, 0.0, 2.0], [2.0, 2.0, 2.0]])
    got = vis.occluded(o, np.array([[0.0, 0.0, -2.0], [3.0, 2.0, 2.0]]))
    assert got.dtype == bool and got.tolist() == [True, False]
    for a, b in (((3, 3), (4, 3)), ((4, 3), (3, 3)), ((3, 4), (3, 4))):
        with pytest.raises(ValueError, match=r"\(N, 3\)"):
            vis.occluded(np.zeros(a), np.ones(b))
    with pytest.raises(ValueError, match=r"vertices must be an \(N, 3\) array"):
        make_visibility(np.zeros((3, 4)), [[0, 1, 2]], backend=backend)


@pytest.mark.skipif(not HAVE_EMBREE, reason="embreex not installed")
def test_auto_is_embree_when_it_loads():
    v, t = unit_cube()
    vis, notice = make_visibility(v, t)
    assert isinstance(vis, EmbreeVisibility) and notice is None


def test_auto_falls_back_to_bvhtree_with_a_notice_and_embree_alone_fails(monkeypatch):
    """An Embree that cannot load (a broken wheel, say): "auto" bakes on
    BVHTree and says why; "embree", asked for by name, is an error."""
    from penumbra.core.visibility import embree

    def broken(*args, **kwargs):
        raise RuntimeError("embreex is not available: no module named 'embreex.rtcore'")

    monkeypatch.setattr(embree, "EmbreeVisibility", broken)
    v, t = unit_cube()
    vis, notice = make_visibility(v, t, backend="auto")
    assert isinstance(vis, BVHTreeVisibility)
    assert notice.startswith("Embree unavailable (embreex is not available: no module named 'embreex.rtcore')")
    for name in ("embree", "".join(["em", "bree"])):  # the literal, and a name built at run time (a user's setting)
        with pytest.raises(RuntimeError, match="embreex is not available"):
            make_visibility(v, t, backend=name)


def test_empty_scene_and_bad_input():
    vis = BVHTreeVisibility(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    assert not vis.occluded(np.zeros((3, 3)), np.ones((3, 3))).any()
    with pytest.raises(ValueError, match="triangles"):
        BVHTreeVisibility(np.eye(3), [[0, 1, 5]])
    with pytest.raises(ValueError, match="backend"):
        make_visibility(np.eye(3), [[0, 1, 2]], backend="optix")


@pytest.mark.skipif(not HAVE_EMBREE, reason="embreex not installed")
def test_backends_agree_on_random_segments():
    """Embree (float32) and BVHTree (float64 inputs, float32 inside) agree
    on random segments through a random triangle soup, except segments that
    pass within ~1e-5 (relative) of a triangle edge or end near a surface."""
    rng = np.random.default_rng(7)
    centres = rng.uniform(-1, 1, (500, 1, 3))
    tri = centres + rng.normal(0, 0.15, (500, 3, 3))
    v = tri.reshape(-1, 3)
    t = np.arange(len(v)).reshape(-1, 3)
    bvh, _ = make_visibility(v, t, backend="bvh")
    emb, _ = make_visibility(v, t, backend="embree")
    n = 100000
    o = rng.uniform(-1.5, 1.5, (n, 3))
    q = rng.uniform(-1.5, 1.5, (n, 3))
    t0 = time.perf_counter()
    a = bvh.occluded(o, q)
    t1 = time.perf_counter()
    b = emb.occluded(o, q)
    t2 = time.perf_counter()
    dis = np.flatnonzero(a != b)
    print(f"\nBVHTree {n / (t1 - t0) / 1e6:.2f} M rays/s, Embree {n / (t2 - t1) / 1e6:.2f} M rays/s; "
          f"{len(dis)} of {n} disagree; blocked fraction {a.mean():.3f}")
    assert len(dis) <= max(5, n // 10000)
    # Every disagreement must be a near-tangent case: the segment passes within
    # 1e-5 of a triangle's boundary (its edges) in relative terms.
    for k in dis:
        p0, p1 = o[k], q[k]
        # Distance from each triangle edge to the segment, minimised.
        e0 = tri.reshape(-1, 3, 3)
        best = np.inf
        for i in range(3):
            a0, a1 = e0[:, i], e0[:, (i + 1) % 3]
            best = min(best, _seg_seg_dist(p0, p1, a0, a1).min())
        assert best < 1e-5 * np.linalg.norm(p1 - p0) + 1e-6


def _seg_seg_dist(p0, p1, a0, a1):
    """Distance between segment p0p1 and segments a0a1 (K,3), sampled
    densely enough for the assertion (exact closest points via clamping)."""
    d1 = p1 - p0
    d2 = a1 - a0
    r = p0 - a0
    a = d1 @ d1
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = r @ d1
    b = d2 @ d1
    denom = a * e - b * b
    s = np.clip(np.where(denom > 1e-300, (b * f - c * e) / np.where(denom > 1e-300, denom, 1), 0.0), 0, 1)
    tt = np.clip((b * s + f) / np.maximum(e, 1e-300), 0, 1)
    s = np.clip((b * tt - c) / a, 0, 1)
    diff = p0 + s[:, None] * d1 - (a0 + tt[:, None] * d2)
    return np.linalg.norm(diff, axis=1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_far_from_the_origin(backend):
    # mathutils and Embree are float32: 3e5 from the origin one ulp is
    # 0.03, far above the 1e-4 segment trim and the surface offsets. The
    # backends translate the scene by its bounding-box centre in float64
    # first, so the same cube answers exactly as it does at the origin.
    far = np.array([3e5, -2e5, 1e5])
    v, t = unit_cube(centre=far)
    vis, _ = make_visibility(v, t, backend=backend, segment_epsilon=1e-4)
    o = np.array([[0.1, 0.2, 0.5], [0.1, 0.2, 0.5], [0.3, -0.1, 0.5]]) + far
    q = np.array([[0.1, 0.2, 2.0], [1.5, 0.2, 1.0], [0.3, -0.1, 0.5 + 1e-3]]) + far
    assert not vis.occluded(o, q).any()  # leaving the top face: not self-shadowed
    assert not vis.occluded(q[:2], o[:2]).any()  # ending on it
    assert vis.occluded(o[:1], far + [[0.1, 0.2, -2.0]]).all()  # through the cube
    # Segments passing 2e-3 above the top face (below float32's 0.03 there):
    # clear; 2e-3 below it: blocked.
    a = far + np.array([[-2.0, 0.0, 0.502], [-2.0, 0.0, 0.498]])
    b = far + np.array([[2.0, 0.0, 0.502], [2.0, 0.0, 0.498]])
    assert vis.occluded(a, b).tolist() == [False, True]
    hit, dist, normal, _ = vis.first_hit(far + [[0.0, 0.0, 3.0]], np.array([[0.0, 0.0, -1.0]]))
    assert hit[0] and abs(dist[0] - 2.5) < 1e-5 and np.allclose(normal[0], [0, 0, 1], atol=1e-6)
