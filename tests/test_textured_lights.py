"""Emitters whose radiance varies over the surface: Section 4's cubature path
(core/shade.py, core/integrate/cubature.py).

The reference is an independent high-resolution midpoint integral over the
emitter of L(x) cos cos / (pi r^2) with the visibility of every sample's
segment (analytic sphere occluder), never the code's own output.
"""
import numpy as np
import pytest

from penumbra.core.integrate.cubature import domain_emission_mean
from penumbra.core.light import PolygonLight
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light, unshadowed_light
from penumbra.core.visibility.interface import Unoccluded
from penumbra.dev.analytic_visibility import SphereOccluders

# A 1 m square at z = 1 facing down, radiance rising linearly along x (a gradient screen).
SQUARE = np.array([[-0.5, -0.5, 1.0], [-0.5, 0.5, 1.0], [0.5, 0.5, 1.0], [0.5, -0.5, 1.0]])
GRAD = np.zeros((1, 3, 3))
GRAD[0, :, 0] = [1.6, 0.8, 0.0]  # d(radiance)/dx per channel (blue uniform)
MEAN = np.array([[1.0, 1.0, 0.5]])


def _light(grad=GRAD):
    return PolygonLight("screen", SQUARE, ([0, 1, 2, 3],), MEAN, one_sided=True, radiance_gradient=grad)


def _reference(points, normals, vis, cells=160):
    c = (np.arange(cells) + 0.5) / cells - 0.5
    gx, gy = np.meshgrid(c, c)
    xs = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)], axis=1)
    rad = MEAN[0][None, :] + (xs[:, 0:1] * GRAD[0, :, 0][None, :])
    da = 1.0 / cells ** 2
    un = np.zeros((len(points), 3))
    sh = np.zeros((len(points), 3))
    for i, (p, n) in enumerate(zip(points, normals)):
        r = xs - p
        r2 = np.einsum("ij,ij->i", r, r)
        w = np.maximum(r @ n, 0) * np.maximum(r[:, 2], 0) / (np.pi * r2 * r2) * da
        seen = ~vis.occluded(np.broadcast_to(p, xs.shape), xs)
        un[i] = (w[:, None] * rad).sum(axis=0)
        sh[i] = ((w * seen)[:, None] * rad).sum(axis=0)
    return un, sh


def _row(n=40):
    x = np.linspace(-1.5, 1.5, n)
    pts = np.stack([x, np.full(n, 0.05), np.zeros(n)], axis=1)
    nrm = np.tile([0.0, 0.2, 1.0], (n, 1)) / np.linalg.norm([0.0, 0.2, 1.0])
    return pts, nrm, np.arange(n, dtype=np.int64), np.arange(n, dtype=np.int64) - 1


def test_linearly_varying_emitter_unoccluded_matches_the_integral():
    pts, nrm, q, prev = _row()
    r = shade_light(pts, nrm, _light(), Unoccluded(), Settings(), q, prev)
    ref_un, _ = _reference(pts, nrm, Unoccluded())
    assert np.abs(r.unshadowed - ref_un).max() < 1e-3 * ref_un.max()
    np.testing.assert_allclose(r.shadowed, r.unshadowed, rtol=1e-9)
    np.testing.assert_allclose(unshadowed_light(pts, nrm, _light()), r.unshadowed)
    # Left and right of the screen see different colours: the gradient matters.
    assert r.unshadowed[0, 0] / r.unshadowed[0, 2] < 1.8 and r.unshadowed[-1, 0] / r.unshadowed[-1, 2] > 2.2


def test_linearly_varying_emitter_partly_blocked_matches_the_integral():
    occ = SphereOccluders(np.array([[0.1, 0.0, 0.5]]), np.array([0.2]))
    pts, nrm, q, prev = _row()
    ref_un, ref_sh = _reference(pts, nrm, occ)
    pen = (ref_sh[:, 0] > 0.01 * ref_un[:, 0]) & (ref_sh[:, 0] < 0.99 * ref_un[:, 0])
    assert pen.sum() > 10
    # The high preset converges (the error is the visible polygon's, not the rule's) ...
    high = shade_light(pts, nrm, _light(), occ, Settings.preset("high"), q, prev)
    assert np.abs(high.shadowed - ref_sh).max() < 0.003 * ref_un.max()
    # ... and the default preset stays within 1.5 % of the brightest texel.
    r = shade_light(pts, nrm, _light(), occ, Settings(), q, prev)
    err = np.abs(r.shadowed - ref_sh)
    assert err.max() < 0.015 * ref_un.max()
    # The colour of the penumbra follows the visible part of the screen, not the face's mean.
    uniform = shade_light(pts, nrm, _light(None), occ, Settings(), q, prev)
    ratio_err_uniform = np.abs(uniform.shadowed[pen, 0] / MEAN[0, 0] * 1.0 - ref_sh[pen, 0])
    assert err[pen, 0].mean() < 0.5 * ratio_err_uniform.mean()


def test_zero_gradient_is_the_uniform_path():
    pts, nrm, q, prev = _row(16)
    occ = SphereOccluders(np.array([[0.1, 0.0, 0.5]]), np.array([0.2]))
    a = shade_light(pts, nrm, _light(np.zeros((1, 3, 3))), occ, Settings(), q, prev)
    b = shade_light(pts, nrm, _light(None), occ, Settings(), q, prev)
    assert not _light(np.zeros((1, 3, 3))).textured
    np.testing.assert_array_equal(a.shadowed, b.shadowed)
    np.testing.assert_array_equal(a.tests, b.tests)


def test_domain_emission_mean_of_a_constant_is_that_constant_and_signs_cancel():
    pts = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0]])
    nrm = np.tile([0.0, 0.0, 1.0], (2, 1))
    poly = np.broadcast_to(SQUARE, (2, 4, 3))
    m = domain_emission_mean(pts, nrm, [(np.arange(2), poly, np.full(2, 4), np.array([1.0, -1.0]))],
                             lambda owner, x: np.full(x.shape[:2] + (3,), 2.5))
    np.testing.assert_allclose(m, 2.5, rtol=1e-12)


@pytest.mark.parametrize("grad, match", [
    (np.zeros((2, 3, 3)), "shape"),
    (np.full((1, 3, 3), np.nan), "finite"),
    (np.tile(np.array([[5.0, 0, 0]]), (1, 3, 1)), "negative"),
])
def test_bad_gradients_are_refused(grad, match):
    with pytest.raises(ValueError, match=match):
        _light(grad)
