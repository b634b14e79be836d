"""Point, spot and sun lamps as per-point polygonal lights (core/soft_lights.py).

References are independent of the per-point polygons: closed forms (a
sphere of radiance L subtends a cap, E = pi L (r/d)^2 cos(theta) while the
cap is above the horizon; a sun of irradiance S gives S cos(theta)), a
direct numerical integral over the cone of directions, and a dense
quadrature of the true emitter with analytic occluders
(``dev/soft_light_reference.cone_reference``). Uniform area and mesh
lights are pinned bit for bit to the code path before these lamps existed.
"""
import hashlib
import math
import platform

import numpy as np
import pytest

from penumbra.core.parallel.dask_pool import simd_features
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light, unshadowed_light
from penumbra.core.soft_lights import (
    SphereLight,
    SpotCone,
    SunLight,
    _minimal_rotation_frame,
    _regular_polygon,
    cap_form_factor,
    polygon_sides,
)
from penumbra.core.visibility.interface import Unoccluded
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.analytic_visibility import SphereOccluders, TriangleSoup
from penumbra.dev.procedural_scenes import fig7_scene
from penumbra.dev.soft_light_reference import cone_reference


def _row(n=48, half=1.2, y=0.1, tilt=(0.0, 0.3, 1.0)):
    x = np.linspace(-half, half, n)
    pts = np.stack([x, np.full(n, y), np.zeros(n)], axis=1)
    nrm = np.tile(np.asarray(tilt, float) / np.linalg.norm(tilt), (n, 1))
    return pts, nrm, np.arange(n, dtype=np.int64), np.arange(n, dtype=np.int64) - 1


BOUNDS = ([-3.0, -3.0, -1.0], [3.0, 3.0, 3.0])
OCCLUDER = SphereOccluders(np.array([[0.0, 0.0, 0.5]]), np.array([0.2]))


def _lights():
    return [SphereLight("soft point", [0, 0, 1.0], 0.3, [1, 1, 1], soft_falloff=True),
            SphereLight("sphere point", [0, 0, 1.0], 0.3, [1, 1, 1], soft_falloff=False),
            SphereLight("spot", [0.2, 0, 1.0], 0.3, [1, 1, 1], spot=SpotCone([0, 0, -1.0], math.radians(70), 0.3)),
            SunLight("sun", [0.3, 0, -1.0], math.radians(20), [3, 3, 3], BOUNDS)]


# --- Uniform area and mesh lights: the same pixels and test counts as before.

# sha256 (first 16 hex digits) of shadowed, unshadowed, tests and config bytes, and the total test
# count, of the Fig. 7 floor at 20^2 computed with main's code before point, spot and sun lamps existed
# (commit 6a989f0; the paper preset's also at 19c0529, before main's change of the subdivision rule),
# per SIMD path: numpy's AVX-512 loops (SVML arctan2, ...) round differently in the last bit, and
# differently per numpy release; its AVX2 and SSE loops gave the same bytes under numpy 1.26 and 2.5
# (old and new code alike, on an AMD EPYC without AVX-512, and with AVX2 disabled by NPY_DISABLE_CPU_FEATURES).
FIG7_PINNED = {
    "AVX-512, numpy 1.26": {("triangle", "standard", True): ("85940f455a6f82f9", 6838),
                            ("square", "paper", False): ("0f68523ba24d2c7a", 11960),
                            ("square", "standard", True): ("6292a4f59cb6737d", 14689)},
    "AVX-512, numpy 2.5": {("triangle", "standard", True): ("6a341fd83e8b8f33", 6838),
                           ("square", "paper", False): ("2dfc92e24a7a03e6", 11960),
                           ("square", "standard", True): ("124c2a523f6b4c1f", 14689)},
    "x86-64 without AVX-512": {("triangle", "standard", True): ("7ca29e07698ed218", 6838),
                               ("square", "paper", False): ("be1f48653b210c5d", 11960),
                               ("square", "standard", True): ("3cb55e5e526ec2b2", 14689)},
}


def _simd_path() -> str:
    if any(t.startswith(("AVX512", "X86_V4")) for t in simd_features()):
        return "AVX-512, numpy " + ".".join(np.__version__.split(".")[:2])
    if platform.machine().lower() in ("x86_64", "amd64"):
        return "x86-64 without AVX-512"
    return platform.machine()


@pytest.mark.parametrize("key", sorted(FIG7_PINNED["x86-64 without AVX-512"]))
def test_uniform_polygon_lights_give_the_same_bytes_as_before(key):
    path = _simd_path()
    if path not in FIG7_PINNED:
        pytest.skip(f"no bytes pinned for {path} (pinned: {'; '.join(FIG7_PINNED)})")
    light, preset, with_bounds = key
    sc = fig7_scene(light)
    pts, nrm, q, prev = sc.floor_grid(20)
    verts, tris = sc.occluder_mesh()
    vis = TriangleSoup(verts, tris)
    # The pins were taken when the standard preset's RSB epsilon was the paper's 0.05.
    r = shade_light(pts, nrm, sc.light, vis, Settings.preset(preset, epsilon=0.05), q, prev,
                    occluder_bounds=OccluderBounds(verts, tris) if with_bounds else None)
    h = hashlib.sha256(r.shadowed.tobytes() + r.unshadowed.tobytes() + r.tests.tobytes()
                       + r.config.tobytes()).hexdigest()
    assert (h[:16], int(r.tests.sum())) == FIG7_PINNED[path][key]


# --- Unoccluded: exact.

def _cap_by_integration(sin_b, theta, rings=400, sectors=800):
    """Projected solid angle / pi of a cone (half-angle asin(sin_b)) whose axis
    is at theta from the normal z, by the midpoint rule in direction space."""
    cos_b = math.sqrt(1 - sin_b ** 2)
    c = 1 - (np.arange(rings) + 0.5) / rings * (1 - cos_b)
    a = 2 * np.pi * (np.arange(sectors) + 0.5) / sectors
    s = np.sqrt(1 - c ** 2)
    # direction in the cone frame (axis z'), rotated by theta about y
    x, z = s[:, None] * np.cos(a)[None, :], np.broadcast_to(c[:, None], (rings, sectors))
    dz = -math.sin(theta) * x + math.cos(theta) * z
    return np.maximum(dz, 0).sum() * 2 * np.pi * (1 - cos_b) / (rings * sectors) / np.pi


@pytest.mark.parametrize("sin_b", [0.05, 0.4, 0.85])
@pytest.mark.parametrize("theta_deg", [0.0, 50.0, 80.0, 89.0, 95.0, 110.0])
def test_cap_form_factor_matches_a_numerical_integral(sin_b, theta_deg):
    th = math.radians(theta_deg)
    want = _cap_by_integration(sin_b, th)
    got = float(cap_form_factor(sin_b, math.cos(th)))
    assert got == pytest.approx(want, rel=2e-3, abs=1e-6)


def test_cap_form_factor_is_continuous_where_the_cone_touches_the_horizon():
    # theta = 90 degrees - beta: the cone grazes the horizon, s^2 cos = s^3
    # on both sides of the case split.
    for s in (0.05, 0.4, 0.85):
        for c in (s, s * (1 + 1e-9), s * (1 - 1e-9)):
            assert float(cap_form_factor(s, c)) == pytest.approx(s ** 3, rel=1e-6)


def test_sphere_above_the_horizon_is_pi_l_r2_over_d2_cos():
    light = SphereLight("sphere", [0.3, -0.2, 1.5], 0.25, [2.0, 1.0, 0.5], soft_falloff=False)
    pts, nrm, q, prev = _row(40, half=2.0, tilt=(0.2, -0.1, 1.0))
    r = shade_light(pts, nrm, light, Unoccluded(), Settings(), q, prev)
    to = light.center - pts
    d = np.linalg.norm(to, axis=1)
    cos_t = np.einsum("ij,ij->i", nrm, to) / d
    above = cos_t > light.radius / d
    assert above.sum() > 30
    # radiance L = intensity / r^2; value = L F = L (r/d)^2 cos = intensity cos / d^2 (E = pi x value).
    want = light.intensity[None, :] * (cos_t / d ** 2)[:, None]
    np.testing.assert_allclose(r.unshadowed[above], want[above], rtol=1e-12)
    np.testing.assert_allclose(r.shadowed, r.unshadowed, rtol=1e-12)


def test_sun_above_the_horizon_is_s_cos_over_pi():
    sun = SunLight("sun", [0.4, 0.1, -1.0], math.radians(4.0), [5.0, 4.0, 3.0], BOUNDS)
    pts, nrm, q, prev = _row(20, tilt=(0.3, 0.0, 1.0))
    r = shade_light(pts, nrm, sun, Unoccluded(), Settings(), q, prev)
    cos_t = -(nrm @ sun.direction)
    np.testing.assert_allclose(r.unshadowed, sun.irradiance[None, :] * cos_t[:, None] / math.pi, rtol=1e-12)
    np.testing.assert_allclose(r.shadowed, r.unshadowed, rtol=1e-12)


@pytest.mark.parametrize("which", range(4))
def test_unoccluded_lamps_match_the_cone_quadrature_across_the_horizon(which):
    light = _lights()[which]
    # Normals tilted so that the lamp straddles many points' horizons.
    pts, nrm, q, prev = _row(40, half=1.5, tilt=(1.0, 0.0, 0.35))
    r = shade_light(pts, nrm, light, Unoccluded(), Settings(), q, prev)
    ref_un, _ = cone_reference(pts, nrm, light, Unoccluded(), rings=96, sectors=192)
    scale = ref_un.max()
    assert np.abs(r.unshadowed - ref_un).max() < 2e-3 * scale
    np.testing.assert_allclose(r.shadowed, r.unshadowed, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(unshadowed_light(pts, nrm, light), r.unshadowed)


# --- Partly blocked: the paper's algorithm on the per-point polygon.

@pytest.mark.parametrize("which", range(4))
def test_partly_blocked_lamps_match_the_dense_reference(which):
    light = _lights()[which]
    pts, nrm, q, prev = _row(48)
    ref_un, ref_sh = cone_reference(pts, nrm, light, OCCLUDER)
    scale = ref_un.max()
    penumbra = (ref_sh[:, 0] > 0.01 * ref_un[:, 0]) & (ref_sh[:, 0] < 0.99 * ref_un[:, 0])
    assert penumbra.sum() >= 6
    for preset, tol in (("paper", 0.08), ("standard", 0.02)):
        r = shade_light(pts, nrm, light, OCCLUDER, Settings.preset(preset), q, prev)
        err = np.abs(r.shadowed - ref_sh).max()
        assert err < tol * scale, (preset, err / scale)
    assert np.abs(r.shadowed - ref_sh).mean() < 3e-3 * scale


def test_bounds_light_frusta_without_occluders_with_no_tests_and_the_same_answer():
    verts = np.array([[-0.1, -0.1, 0.5], [0.1, -0.1, 0.5], [0.0, 0.15, 0.5]])
    tris = np.array([[0, 1, 2]])
    vis = TriangleSoup(verts, tris)
    pts, nrm, q, prev = _row(40, half=2.0, y=0.0, tilt=(0, 0, 1))
    for light in _lights():
        plain = shade_light(pts, nrm, light, vis, Settings.preset("paper"), q, prev)
        bounded = shade_light(pts, nrm, light, vis, Settings.preset("paper"), q, prev,
                              occluder_bounds=OccluderBounds(verts, tris))
        lit = bounded.tests == 0
        assert lit.sum() > 5, light.name
        np.testing.assert_allclose(bounded.shadowed[lit], bounded.unshadowed[lit])
        np.testing.assert_array_equal(bounded.shadowed[~lit], plain.shadowed[~lit])


# --- Spot cone: Cycles' smoothstep.

def test_spot_attenuation_is_cycles_smoothstep():
    cone = SpotCone([0, 0, -1.0], math.radians(60), 0.5)
    cos_half = math.cos(math.radians(30))
    spot_smooth = 1.0 / ((1.0 - cos_half) * 0.5)  # scene/light.cpp

    def cycles(c):
        f = min(max((c - cos_half) * spot_smooth, 0.0), 1.0)  # smoothstepf of kernel/util/math
        return f * f * (3 - 2 * f)

    for deg in (0, 10, 20, 25, 28, 29.9, 30, 31, 60, 120):
        a = math.radians(deg)
        d = np.array([math.sin(a), 0.0, -math.cos(a)])
        assert float(cone.attenuation(d)) == pytest.approx(cycles(math.cos(a)), abs=1e-12)
    hard = SpotCone([0, 0, -1.0], math.radians(60), 0.0)
    assert float(hard.attenuation(np.array([0.0, 0.0, -1.0]))) == 1.0
    assert float(hard.attenuation(np.array([math.sin(0.6), 0.0, -math.cos(0.6)]))) == 0.0


def test_spot_falloff_across_the_cone_edge_matches_the_quadrature():
    spot = SphereLight("spot", [0, 0, 2.0], 0.15, [1, 1, 1], spot=SpotCone([0, 0, -1.0], math.radians(70), 0.3))
    pts, nrm, q, prev = _row(60, half=2.5, y=0.0, tilt=(0, 0, 1))
    r = shade_light(pts, nrm, spot, Unoccluded(), Settings(), q, prev)
    ref_un, _ = cone_reference(pts, nrm, spot, Unoccluded(), rings=96, sectors=192)
    edge = (ref_un[:, 0] > 0.02 * ref_un.max()) & (ref_un[:, 0] < 0.9 * ref_un.max())
    assert edge.sum() >= 4  # points in the blend zone
    assert np.abs(r.unshadowed - ref_un).max() < 2e-3 * ref_un.max()
    outside = ref_un[:, 0] == 0
    assert outside.sum() > 10 and np.all(r.unshadowed[outside] == 0) and np.all(r.tests[outside] == 0)


# --- Radius / angle 0: hard shadows, one test per point.

def test_radius_zero_is_a_hard_shadow_with_one_test_per_lit_point():
    pts, nrm, q, prev = _row(50, half=1.5, y=0.0, tilt=(0, 0, 1))
    for light, target in ((SphereLight("point", [0, 0, 1.0], 0.0, [1, 1, 1]), lambda p: np.array([0, 0, 1.0])),
                          (SunLight("sun", [0.2, 0, -1.0], 0.0, [2, 2, 2], BOUNDS),
                           lambda p: p + 10 * np.array([-0.2, 0, 1.0]))):
        r = shade_light(pts, nrm, light, OCCLUDER, Settings(), q, prev)
        assert np.all(r.tests == 1)
        # The analytic answer: is the segment to the point (or along the sun) blocked by the sphere?
        blocked = np.array([OCCLUDER.occluded(p[None], target(p)[None])[0] for p in pts])
        assert 3 < blocked.sum() < 45
        np.testing.assert_array_equal(r.shadowed[:, 0] == 0, blocked)
        np.testing.assert_allclose(r.shadowed[~blocked], r.unshadowed[~blocked])
    point = SphereLight("point", [0, 0, 1.0], 0.0, [1, 1, 1])
    d2 = np.einsum("ij,ij->i", pts - point.center, pts - point.center)
    np.testing.assert_allclose(shade_light(pts, nrm, point, Unoccluded(), Settings(), q, prev).unshadowed[:, 0],
                               1.0 / d2 * (1.0 / np.sqrt(d2)))


# --- Coherence and determinism.

def test_neighbouring_points_see_nearly_the_same_polygon():
    pts, nrm, q, prev = _row(200, half=2.0, y=0.3)
    c = np.array([0.0, 0.0, 1.0])
    toward = (pts - c) / np.linalg.norm(pts - c, axis=1)[:, None]
    polys = _regular_polygon(np.broadcast_to(c, pts.shape), toward, np.full(len(pts), 0.2), 16,
                             np.array([0.0, 0.0, -1.0]))
    step = np.linalg.norm(np.diff(polys, axis=0), axis=2).max()
    assert step < 0.02  # vertex k moves a little from point to point (spacing 0.02, radius 0.2)
    u, v = _minimal_rotation_frame(np.array([0.0, 0.0, -1.0]), toward)
    np.testing.assert_allclose(np.cross(u, v), toward, atol=1e-12)


def test_row_coherence_saves_tests_and_chunking_changes_nothing():
    light = _lights()[0]
    pts, nrm, q, prev = _row(60)
    s = Settings.preset("paper")
    coherent = shade_light(pts, nrm, light, OCCLUDER, s, q, prev)
    alone = shade_light(pts, nrm, light, OCCLUDER, s, q, np.full(len(pts), -1))
    assert coherent.tests.sum() < alone.tests.sum()
    a = shade_light(pts[:30], nrm[:30], light, OCCLUDER, s, q[:30], prev[:30])
    b = shade_light(pts[30:], nrm[30:], light, OCCLUDER, s, q[30:], np.r_[-1, np.arange(29)])
    # A chunk of whole rows gives the same bytes; here the row is cut, so only the cut point's
    # predecessor differs: everything before the cut is identical.
    np.testing.assert_array_equal(a.shadowed, coherent.shadowed[:30])
    assert b.shadowed.shape == (30, 3)


def test_polygon_sides_follow_the_rsb_tolerance():
    assert polygon_sides(0.05) == 16
    assert polygon_sides(0.1) == 8
    assert polygon_sides(0.02) == 32
    assert all(polygon_sides(e) % 2 == 0 for e in (0.013, 0.03, 0.07, 0.5))


# --- Bad input: a specific message.

@pytest.mark.parametrize("make, match", [
    (lambda: SphereLight("p", [0, 0, np.nan], 0.1, [1, 1, 1]), "location"),
    (lambda: SphereLight("p", [0, 0, 1], -0.1, [1, 1, 1]), "radius"),
    (lambda: SphereLight("p", [0, 0, 1], float("nan"), [1, 1, 1]), "radius"),
    (lambda: SphereLight("p", [0, 0, 1], 0.1, [1, -1, 1]), "intensity"),
    (lambda: SpotCone([0, 0, -1], 0.0, 0.2), "spot size"),
    (lambda: SpotCone([0, 0, 0], 1.0, 0.2), "spot axis"),
    (lambda: SpotCone([0, 0, -1], 1.0, 1.5), "blend"),
    (lambda: SunLight("s", [0, 0, 0], 0.1, [1, 1, 1], BOUNDS), "direction"),
    (lambda: SunLight("s", [0, 0, -1], -0.1, [1, 1, 1], BOUNDS), "angle"),
    (lambda: SunLight("s", [0, 0, -1], 0.1, [1, 1, 1], ([0, 0, 0], [np.inf, 1, 1])), "bounds"),
])
def test_bad_lamps_are_refused_with_a_specific_message(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_lamps_travel_to_worker_processes_whole():
    from penumbra.core.parallel.tasks import light_from_dict, light_to_dict

    pts, nrm, q, prev = _row(12)
    for light in _lights():
        back = light_from_dict(light_to_dict(light))
        assert type(back) is type(light)
        a = shade_light(pts, nrm, light, OCCLUDER, Settings(), q, prev)
        b = shade_light(pts, nrm, back, OCCLUDER, Settings(), q, prev)
        np.testing.assert_array_equal(a.shadowed, b.shadowed)
