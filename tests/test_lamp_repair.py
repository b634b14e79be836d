"""The repair layer on lamps' per-point polygons: out-of-class occluders (slats) and a chair.

The reference is the dense quadrature over each lamp's cone of directions
(``dev/soft_light_reference.cone_reference``) with exact visibility of
analytic boxes, independent of the per-point polygons. "Cycles-256" is the
error an unbiased 256-sample estimator of the same integral has at least:
sqrt(v (1 - v) / 256) x the unshadowed value (v the visible fraction).
"""
import math

import numpy as np
import pytest

from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light
from penumbra.core.soft_lights import SphereLight, SpotCone, SunLight
from penumbra.dev.analytic_visibility import ConvexPolytopes, box_planes
from penumbra.dev.soft_light_reference import cone_reference

BOUNDS = ([-3.0, -3.0, -0.1], [3.0, 3.0, 3.0])


def _slats(n=9, pitch=0.08, width=0.045, z=0.8):
    x0 = -0.5 * pitch * (n - 1)
    return ConvexPolytopes([box_planes([x0 + i * pitch - 0.5 * width, -0.6, z],
                                       [x0 + i * pitch + 0.5 * width, 0.6, z + 0.015]) for i in range(n)])


def _chair(seat=0.45, h=0.225, leg=0.035):
    parts = [box_planes([-h, -h, seat - 0.03], [h, h, seat])]
    for sx in (-1, 1):
        for sy in (-1, 1):
            cx, cy = sx * (h - leg), sy * (h - leg)
            parts.append(box_planes([cx - leg / 2, cy - leg / 2, 0.0], [cx + leg / 2, cy + leg / 2, seat - 0.03]))
    for bx in (-0.15, 0.0, 0.15):
        parts.append(box_planes([bx - 0.015, h - 0.03, seat], [bx + 0.015, h, seat + 0.45]))
    return ConvexPolytopes(parts)


def _floor(n, x, y):
    X, Y = np.meshgrid(np.linspace(*x, n), np.linspace(*y, n))
    pts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    prev = np.arange(len(pts)) - 1
    prev[::n] = -1
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), np.arange(len(pts), dtype=np.int64), prev


CASES = {
    "spot through slats": (SphereLight("spot", [0.1, 0.05, 2.0], 0.15, [1, 1, 1],
                                       spot=SpotCone([0, 0, -1.0], math.radians(70), 0.3)),
                           _slats, ((-0.5, 0.5), (-0.3, 0.3))),
    "sun over a chair": (SunLight("sun", [0.35, 0.25, -1.0], math.radians(8), [3, 3, 3], BOUNDS),
                         _chair, ((-0.5, 0.1), (-0.4, 0.2))),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_repaired_lamps_beat_a_256_sample_estimator_and_the_paper_alone(case):
    light, occluders, (xr, yr) = CASES[case]
    vis = occluders()
    pts, nrm, q, prev = _floor(14, xr, yr)
    ref_un, ref_sh = cone_reference(pts, nrm, light, vis, rings=48, sectors=96)
    un, sh = ref_un[:, 0], ref_sh[:, 0]
    v = sh / un
    mean = sh.mean()
    cycles_256 = np.sqrt((v * (1 - v) / 256 * un ** 2).mean()) / mean
    errs = {}
    for preset in ("paper", "standard"):
        r = shade_light(pts, nrm, light, vis, Settings.preset(preset), q, prev)
        e = r.shadowed[:, 0] - sh
        errs[preset] = (np.sqrt((e ** 2).mean()) / mean, np.abs(e).max() / mean)
    print(case, "Cycles-256", cycles_256, errs)
    # The slats put many shadow edges on every lamp polygon: out of the
    # paper's class, its configurations miss them; validation finds them.
    assert errs["standard"][0] < cycles_256
    assert errs["standard"][1] < 0.6 * errs["paper"][1]
    assert errs["standard"][0] < 0.5 * errs["paper"][0]


def test_repair_and_fallback_do_not_depend_on_chunking(monkeypatch):
    import penumbra.core.soft_lights as soft_lights

    light, occluders, (xr, yr) = CASES["spot through slats"]
    vis = occluders()
    pts, nrm, q, prev = _floor(14, xr, yr)
    s = Settings.preset("standard")
    whole = shade_light(pts, nrm, light, vis, s, q, prev)
    assert whole.config_counts["fallback"] > 3
    cut = 42  # a row start
    a = shade_light(pts[:cut], nrm[:cut], light, vis, s, q[:cut], prev[:cut])
    b = shade_light(pts[cut:], nrm[cut:], light, vis, s, q[cut:], np.where(prev[cut:] >= 0, prev[cut:] - cut, -1))
    assert np.array_equal(np.concatenate([a.shadowed, b.shadowed]), whole.shadowed)
    assert np.array_equal(np.concatenate([a.tests, b.tests]), whole.tests)
    # Nor on how the cone fallback batches its points.
    monkeypatch.setattr(soft_lights, "FALLBACK_BLOCK", 1)  # one point per batch
    batched = shade_light(pts, nrm, light, vis, s, q, prev)
    assert np.array_equal(batched.shadowed, whole.shadowed) and np.array_equal(batched.tests, whole.tests)


def test_lamp_fallback_draws_one_sample_per_stratum_with_its_own_jitter():
    # The cone of directions is cut into g x g strata of (1 - cos phi,
    # azimuth), one jittered direction in each, every one with its own pair
    # of random numbers: read back from the rays traced toward a sun.
    from penumbra.core.soft_lights import _cone_fallback, unshadowed_soft

    light = SunLight("sun", [0.35, 0.25, -1.0], math.radians(8), [3, 3, 3], BOUNDS)
    pts, nrm, q, _ = _floor(3, (-0.5, 0.1), (-0.4, 0.2))
    calls = []

    class Recording:
        def occluded(self, origins, targets):
            calls.append((np.array(origins), np.array(targets)))
            return np.zeros(len(origins), bool)

    g = 5
    u = unshadowed_soft(pts, nrm, light)
    idx = np.arange(len(pts))
    ratio, tests = _cone_fallback(light, pts, nrm, u, idx, Recording(), q, 3, g)
    assert np.all(ratio == 1.0) and np.all(tests == g * g)
    origins, targets = calls[0]
    w = targets - origins
    w /= np.linalg.norm(w, axis=1)[:, None]
    axis = -np.array([0.35, 0.25, -1.0]) / np.linalg.norm([0.35, 0.25, -1.0])
    e1 = np.cross([1.0, 0.0, 0.0], axis)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    cos_b = math.cos(math.radians(4))
    cell_u = (1.0 - w @ axis) / (1.0 - cos_b) * g
    cell_v = (np.arctan2(w @ e2, w @ e1) % (2 * math.pi)) / (2 * math.pi) * g
    for i in range(len(pts)):
        mine = np.flatnonzero(np.all(origins == pts[i], axis=1))
        cu, cv = cell_u[mine], cell_v[mine]
        strata = sorted(zip(np.floor(cu).astype(int), np.floor(cv).astype(int)))
        assert strata == [(a, b) for a in range(g) for b in range(g)]
        jitter = np.round(np.stack([cu % 1.0, cv % 1.0], axis=1), 6)
        assert len(np.unique(jitter, axis=0)) == len(mine) and len(np.unique(jitter[:, 1])) == len(mine)
