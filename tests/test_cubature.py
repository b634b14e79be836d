"""Triangle cubature rules (core/integrate/cubature.py): exactness on polynomials of
each rule's degree (closed-form monomial integrals), and convergence of the
cubature form factor to Lambert's closed form under subdivision."""
import math

import numpy as np
import pytest

from penumbra.core.integrate import cubature, lambert

REF = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])


def subdivide(tri, levels):
    tris = np.asarray(tri, float)[None]
    for _ in range(levels):
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.concatenate([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return tris


@pytest.mark.parametrize("degree", cubature.SUPPORTED_DEGREES)
def test_rule_is_a_probability_measure(degree):
    bary, w = cubature.triangle_rule(degree)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.all(w > 0) and np.all(bary > 0) and np.allclose(bary.sum(axis=1), 1.0)


@pytest.mark.parametrize("degree", cubature.SUPPORTED_DEGREES)
def test_monomials_up_to_degree_are_exact(degree):
    for a in range(degree + 1):
        for b in range(degree + 1 - a):
            got = cubature.integrate_over_triangles(lambda x, a=a, b=b: x[..., 0] ** a * x[..., 1] ** b, REF, degree)[0]
            exact = math.factorial(a) * math.factorial(b) / math.factorial(a + b + 2)
            assert got == pytest.approx(exact, abs=1e-14), (a, b)


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_rules_are_not_exact_beyond_their_degree(degree):
    # x^(d+1): the lowest monomial each rule is not designed for.
    d = degree + 1
    got = cubature.integrate_over_triangles(lambda x: x[..., 0] ** d, REF, degree)[0]
    assert abs(got - math.factorial(d) / math.factorial(d + 2)) > 1e-6


@pytest.mark.parametrize("degree", [2, 3, 4, 5])
def test_quadratic_on_a_3d_triangle(degree):
    # A quadratic's integral over any triangle = area x mean of its values
    # at the edge midpoints (the midpoint rule is exact for degree 2).
    tri = np.array([[[0.3, -0.2, 1.0], [1.4, 0.5, 0.2], [-0.3, 1.1, 0.7]]])
    q = lambda x: 1.0 + x[..., 0] * x[..., 1] - 2 * x[..., 2] ** 2 + 0.5 * x[..., 0]
    mids = (tri + np.roll(tri, -1, axis=1)) / 2
    area = 0.5 * np.linalg.norm(np.cross(tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0]))
    exact = area * q(mids).mean()
    assert cubature.integrate_over_triangles(q, tri, degree)[0] == pytest.approx(exact, abs=1e-13)


def test_form_factor_cubature_converges_to_lambert():
    p, n = np.array([0.1, 0.2, 0.0]), np.array([0.1, -0.2, 1.0])
    tri = np.array([[-0.5, -0.4, 1.0], [0.2, 0.8, 1.1], [0.9, -0.3, 0.8]])  # cw seen from above: ccw from p
    exact = lambert.polygon_form_factor(p, n, tri)
    assert exact > 0.1
    errors = []
    for levels in range(0, 5):
        sub = subdivide(tri, levels)
        f = cubature.form_factor_cubature(np.tile(p, (len(sub), 1)), np.tile(n, (len(sub), 1)), sub, 5).sum()
        errors.append(abs(f - exact))
    assert errors[-1] < 1e-8
    assert all(e1 < e0 for e0, e1 in zip(errors, errors[1:]))
    # Lower-degree rules converge too, more slowly (O(h^2) for the centroid).
    sub = subdivide(tri, 4)
    for degree, tol in ((1, 1e-3), (2, 1e-5), (3, 1e-5), (4, 1e-6)):
        f = cubature.form_factor_cubature(np.tile(p, (len(sub), 1)), np.tile(n, (len(sub), 1)), sub, degree).sum()
        assert f == pytest.approx(exact, abs=tol), degree


def test_emission_and_sign():
    p, n = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    sub = subdivide([[0, 0, 1.0], [0, 1, 1.0], [1, 0, 1.0]], 3)
    pp, nn = np.repeat(p, len(sub), 0), np.repeat(n, len(sub), 0)
    f = cubature.form_factor_cubature(pp, nn, sub, 5).sum()
    assert f > 0
    assert cubature.form_factor_cubature(pp, nn, sub[:, ::-1], 5).sum() == pytest.approx(-f)
    rgb = cubature.form_factor_cubature(pp, nn, sub, 5, emission=lambda x: np.ones(x.shape[:2] + (3,)) * [1, 2, 3])
    assert rgb.sum(axis=0) == pytest.approx(np.array([1, 2, 3]) * f)
    # A linear emission L(x) = x: check against 10^6-sample Monte Carlo.
    rng = np.random.default_rng(5)
    u, v = rng.random(10 ** 6), rng.random(10 ** 6)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    x = np.stack([v, u, np.ones_like(u)], axis=1)
    mc = 0.5 * np.mean(x[:, 0] * 1.0 / (np.pi * np.einsum("ij,ij->i", x, x) ** 2))  # cos cos = 1 / r^2 here
    got = cubature.form_factor_cubature(pp, nn, sub, 5, emission=lambda y: y[..., 0]).sum()
    assert got == pytest.approx(mc, abs=5e-4)


def test_bad_input():
    with pytest.raises(ValueError, match="degree"):
        cubature.triangle_rule(7)
    with pytest.raises(ValueError, match="triangles"):
        cubature.integrate_over_triangles(lambda x: x[..., 0], np.zeros((2, 3)), 2)
    with pytest.raises(ValueError, match="NaN"):
        cubature.integrate_over_triangles(lambda x: x[..., 0], np.full((1, 3, 3), np.nan), 2)
    p, n = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    tri = REF + [0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="emission must return shape"):  # one value too many per point
        cubature.form_factor_cubature(p, n, tri, 2, emission=lambda x: np.ones((1, x.shape[1] + 1)))
    pieces = [(np.array([0, 1]), np.repeat(tri, 2, axis=0), np.array([3, 3]), np.ones(2))]
    with pytest.raises(ValueError, match="levels must be a non-negative integer"):
        cubature.domain_emission_mean(np.zeros((2, 3)), np.tile(n, (2, 1)), pieces,
                                      lambda owner, x: np.ones(x.shape[:2] + (1,)), levels=np.array([0, -1]))


def test_domain_emission_mean_does_not_depend_on_where_its_blocks_fall(monkeypatch):
    # Pieces of one point of very different sizes: split to different levels
    # by target_area. A chunk's sizes set the block length, so two chunkings
    # of the same points cut the blocks elsewhere; the sum must not notice.
    g = np.random.default_rng(3)
    centres = np.c_[g.uniform(-1, 1, (40, 2)), np.full(40, 2.0)]
    size = 10.0 ** g.uniform(-2, 0, 40)
    square = np.array([[-1, -1, 0], [-1, 1, 0], [1, 1, 0], [1, -1, 0.0]])
    polys = centres[:, None, :] + size[:, None, None] * square[None] * [1, 1, 0]
    pieces = [(np.zeros(40, np.int64), polys, np.full(40, 4), np.ones(40))]

    def emission(owner, x):
        return np.stack([1.0 + np.sin(5 * x[..., 0]), 1.0 + x[..., 1] ** 2, np.ones(x.shape[:2])], axis=-1)

    args = (np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), pieces, emission, 3, np.array([3]))
    want = cubature.domain_emission_mean(*args, target_area=np.array([0.003]))
    monkeypatch.setattr(cubature, "CUBATURE_BLOCK", 37)
    got = cubature.domain_emission_mean(*args, target_area=np.array([0.003]))
    assert np.array_equal(got, want)
