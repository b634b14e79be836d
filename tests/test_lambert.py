"""Lambert's polygon form factor (core/integrate/lambert.py) against independent truths:
Monte Carlo integration of cos cos / (pi r^2), closed forms for a coaxial
disc and a coaxial square, additivity over convex parts."""
import math

import numpy as np
import pytest

from penumbra.core.integrate import lambert


def mc_form_factor(p, n, poly, samples=1_000_000, seed=0):
    """Monte Carlo of the (unsigned) form factor of a planar convex polygon:
    uniform area samples over its fan triangles, receiver cosine clamped."""
    rng = np.random.default_rng(seed)
    p, n, poly = (np.asarray(a, float) for a in (p, n, poly))
    n = n / np.linalg.norm(n)
    tris = np.array([[poly[0], poly[k], poly[k + 1]] for k in range(1, len(poly) - 1)])
    areas = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    which = rng.choice(len(tris), size=samples, p=areas / areas.sum())
    u, v = rng.random(samples), rng.random(samples)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tris[which]
    x = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    ne = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    ne /= np.linalg.norm(ne)
    r = x - p
    r2 = np.einsum("ij,ij->i", r, r)
    cos_r = np.maximum(r @ n, 0) / np.sqrt(r2)
    cos_e = np.abs(r @ ne) / np.sqrt(r2)
    return areas.sum() * np.mean(cos_r * cos_e / (np.pi * r2))


def square(center, half, z_dir=+1):
    c = np.asarray(center, float)
    q = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]]) + c
    return q if z_dir > 0 else q[::-1]


def facing(poly, p):
    """Orient poly counter-clockwise as seen from p (positive convention)."""
    poly = np.asarray(poly, float)
    newell = np.cross(poly, np.roll(poly, -1, axis=0)).sum(axis=0)
    return poly if newell @ (p - poly.mean(axis=0)) > 0 else poly[::-1]


def test_against_monte_carlo_tilted_quad():
    p, n = np.array([0.1, -0.2, 0.0]), np.array([0.2, 0.1, 1.0])
    c, e1, e2 = np.array([0.2, 0.1, 1.3]), np.array([0.6, -0.05, 0.15]), np.array([0.1, 0.5, 0.2])
    poly = np.array([c - e1 - e2, c + e1 - 0.8 * e2, c + 1.2 * e1 + e2, c - 0.7 * e1 + 0.9 * e2])  # planar, convex
    poly = facing(poly, p)
    assert lambert.polygon_form_factor(p, n, poly) == pytest.approx(mc_form_factor(p, n, poly), abs=1e-3)


def test_coaxial_disc_closed_form():
    R, h = 1.3, 2.0
    t = 2 * np.pi * np.arange(256) / 256
    # Equal-area 256-gon so the comparison measures the formula, not the polygon.
    Rp = R * math.sqrt((2 * np.pi / 256) / math.sin(2 * np.pi / 256))
    disc = np.stack([Rp * np.cos(t), Rp * np.sin(t), np.full(256, h)], axis=1)[::-1]
    assert lambert.polygon_form_factor([0, 0, 0], [0, 0, 1], disc) == pytest.approx(R * R / (h * h + R * R), abs=2e-6)


def test_coaxial_square_closed_form():
    # Corner-rectangle formula (Howell's catalogue, case B-3), four times.
    a, h = 0.7, 1.5
    X = Y = a / h
    corner = (X / math.sqrt(1 + X * X) * math.atan(Y / math.sqrt(1 + X * X))
              + Y / math.sqrt(1 + Y * Y) * math.atan(X / math.sqrt(1 + Y * Y))) / (2 * math.pi)
    sq = square([0, 0, h], a, z_dir=-1)
    assert lambert.polygon_form_factor([0, 0, 0], [0, 0, 1], sq) == pytest.approx(4 * corner, abs=1e-12)


def test_straddling_horizon_against_monte_carlo():
    p, n = np.zeros(3), np.array([1.0, 0.0, 0.3])
    poly = facing(np.array([[-1.0, -1.0, 1.0], [1.5, -1.0, 1.0], [1.5, 1.2, 1.0], [-1.0, 1.2, 1.0]]), p)
    f = lambert.polygon_form_factor(p, n, poly)
    assert 0.05 < f < 0.6
    assert f == pytest.approx(mc_form_factor(p, n, poly, seed=3), abs=1e-3)


def test_orientation_flips_sign():
    p, n = np.zeros(3), np.array([0.0, 0.3, 1.0])
    sq = square([0.2, 0.1, 1.0], 0.5, z_dir=-1)
    f = lambert.polygon_form_factor(p, n, sq)
    assert f > 0
    assert lambert.polygon_form_factor(p, n, sq[::-1]) == pytest.approx(-f, abs=1e-15)


def test_non_convex_l_shape_is_sum_of_parts():
    # L-shaped polygon in z = 1 (clockwise from above = ccw seen from below).
    L = np.array([[0, 0, 1], [2, 0, 1], [2, 1, 1], [1, 1, 1], [1, 2, 1], [0, 2, 1.0]])[::-1]
    a = np.array([[0, 0, 1], [2, 0, 1], [2, 1, 1], [0, 1, 1.0]])[::-1]
    b = np.array([[0, 1, 1], [1, 1, 1], [1, 2, 1], [0, 2, 1.0]])[::-1]
    for p, n in [((0.3, 0.4, 0.0), (0, 0, 1)), ((1.5, 1.5, 0.2), (0.5, 0.5, 1)), ((3.0, 0.5, 0.9), (-1, 0.2, 0.1))]:
        # The last one straddles the horizon: clipping a non-convex polygon.
        fl = lambert.polygon_form_factor(p, n, L)
        assert fl == pytest.approx(lambert.polygon_form_factor(p, n, a) + lambert.polygon_form_factor(p, n, b),
                                   abs=1e-12)
    assert lambert.polygon_form_factor((0.3, 0.4, 0.0), (0, 0, 1), L) == pytest.approx(
        mc_form_factor((0.3, 0.4, 0.0), (0, 0, 1), a) + mc_form_factor((0.3, 0.4, 0.0), (0, 0, 1), b, seed=1), abs=1e-3)


def test_below_horizon_and_degenerate_rows_give_zero():
    pts = np.zeros((3, 3))
    nrm = np.tile([0.0, 0.0, 1.0], (3, 1))
    below = square([0, 0, -1.0], 0.5)
    polys = np.stack([below, below, below])
    f = lambert.form_factor(pts, nrm, polys, np.array([4, 2, 0]))
    assert np.all(f == 0.0)


def test_padded_polygons_match_unpadded():
    p, n = np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.2, 1.0])
    tri = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 1.2], [1.0, 0.0, 1.1]])
    ref = lambert.polygon_form_factor(p, n, tri)
    rep = np.vstack([tri, np.repeat(tri[-1:], 3, axis=0)])  # padded by repetition
    junk = np.vstack([tri, np.full((3, 3), np.nan)])  # slots past count are ignored
    f = lambert.form_factor(np.stack([p, p]), np.stack([n, n]), np.stack([rep, junk]), np.array([6, 3]))
    assert f == pytest.approx([ref, ref], abs=1e-15)


def test_a_rows_bits_do_not_depend_on_the_other_rows_of_its_batch():
    # A bake is chunked and batched in many ways, so a polygon's form factor
    # must come out bit for bit the same whichever rows share its call: cut
    # or not (the cut ones are clipped, and a batch with one keeps a padding
    # slot), of its own size or padded to a larger capacity.
    g = np.random.default_rng(11)
    for k in (3, 4, 7, 16):
        n = 200
        centre = np.c_[g.uniform(-1, 1, (n, 2)), g.uniform(0.2, 1.5, n)]
        ang = np.sort(g.uniform(0, 2 * np.pi, (n, k)), axis=1)
        polys = centre[:, None] + 0.4 * np.stack([np.cos(ang), np.sin(ang), 0.3 * np.sin(2 * ang)], axis=2)
        polys[:, :, 2] *= -1 if k == 4 else 1  # some rows end up straddling the horizon
        pts = np.c_[g.uniform(-1, 1, (n, 2)), np.zeros(n)]
        nrm = np.c_[g.normal(0, 0.4, (n, 2)), np.ones(n)]
        counts = np.full(n, k)
        whole = lambert.form_factor(pts, nrm, polys, counts)
        for i in range(0, n, 37):
            alone = lambert.form_factor(pts[i:i + 1], nrm[i:i + 1], polys[i:i + 1], counts[i:i + 1])
            assert alone.tobytes() == whole[i:i + 1].tobytes(), (k, i)
        # Rows that are cut and rows that are not, in one batch and apart.
        d = (polys - pts[:, None]) @ np.array([0, 0, 1.0])
        cut = np.flatnonzero((d < 0).any(axis=1))
        if cut.size:
            kept = np.flatnonzero(~(d < 0).any(axis=1))
            apart = lambert.form_factor(pts[kept], nrm[kept], polys[kept], counts[kept])
            assert apart.tobytes() == whole[kept].tobytes(), k


def test_clip_to_hemisphere():
    p, n = np.zeros(3), np.array([1.0, 0.0, 0.0])
    sq = square([0.2, 0.0, 1.0], 0.8)
    poly, cnt = lambert.clip_to_hemisphere(p[None], n[None], sq[None], np.array([4]))
    assert poly.shape == (1, 5, 3) and cnt[0] == 4
    real = poly[0, :cnt[0]]
    assert np.all(real @ n >= -1e-15)
    assert np.allclose(poly[0, cnt[0]:], real[-1])  # padding repeats the last vertex
    expect = np.array([[0.0, -0.8, 1.0], [1.0, -0.8, 1.0], [1.0, 0.8, 1.0], [0.0, 0.8, 1.0]])
    assert {tuple(np.round(v, 12)) for v in real} == {tuple(v) for v in expect}
    # A zig-zag contour crossing the plane 8 times: 4 inside vertices + 8
    # crossings, more than K + 1 = 9, so the capacity grows to keep them.
    zig = np.array([[(-1) ** k, k, 1.0] for k in range(8)])
    poly, cnt = lambert.clip_to_hemisphere(p[None], n[None], zig[None], np.array([8]))
    assert cnt[0] == 12 and poly.shape[1] == 12
    assert np.all(poly[0, :cnt[0]] @ n >= -1e-15)


def test_full_hemisphere_is_one():
    huge = square([0, 0, 1.0], 1e5, z_dir=-1)
    assert lambert.polygon_form_factor([0, 0, 0], [0, 0, 1], huge) == pytest.approx(1.0, abs=1e-4)


def test_bad_input_raises():
    tri = np.array([[[0.0, 0, 1], [1, 0, 1], [0, 1, 1]]])
    with pytest.raises(ValueError, match="points"):
        lambert.form_factor(np.array([[np.nan, 0, 0]]), np.array([[0, 0, 1.0]]), tri, np.array([3]))
    with pytest.raises(ValueError, match="points"):
        lambert.form_factor(np.zeros(3), np.array([[0, 0, 1.0]]), tri, np.array([3]))
    with pytest.raises(ValueError, match="polygons"):
        lambert.form_factor(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), tri[0], np.array([3]))
    with pytest.raises(ValueError, match="counts"):
        lambert.form_factor(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), tri, np.array([4]))
    with pytest.raises(ValueError, match="normals"):
        lambert.form_factor(np.zeros((1, 3)), np.zeros((1, 3)), tri, np.array([3]))
