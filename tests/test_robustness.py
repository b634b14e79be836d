"""Robustness suite: scenes outside the paper's tests, against independent truth.

``SCENES`` were built while the repairs were designed; ``HELD_OUT`` were
built afterwards (louvres, 144 small boxes, contact, thin sheets nearly
edge-on, instances), each lit by a glowing mesh that stays in the occluder
set as Blender's default leaves it. Both must stay below 0.1 texel error at
the default preset."""
import numpy as np
import pytest
from robustness_scenes import (
    HELD_OUT,
    SCENES,
    blind_spot,
    box_grid,
    culled_exact_shadow_factor,
    fence,
    instances,
    light_mesh,
    louvre_close_flat,
    louvre_open_tilted,
    thin_sheet,
)

from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light
from penumbra.core.visibility.backends import make_visibility
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.reference import exact_shadow_factor

DEFAULT = Settings.preset("standard")  # the product default: subdivision and the out-of-class repairs on
ROBUST = Settings.preset("high")


def _run(sc, settings, bounds=True, vertices=None, triangles=None):
    v = sc.vertices if vertices is None else vertices
    t = sc.triangles if triangles is None else triangles
    vis, _ = make_visibility(v, t, "embree")
    ob = OccluderBounds(v, t) if bounds else None
    r = shade_light(sc.points, sc.normals, sc.light, vis, settings, sc.query_ids, sc.prev, occluder_bounds=ob)
    u = r.unshadowed.sum(1)
    sf = np.where(u > 0, r.shadowed.sum(1) / np.where(u > 0, u, 1.0), 1.0)
    return sf, sc.reference(vis), r


@pytest.mark.parametrize("make", SCENES + HELD_OUT, ids=lambda m: m.__name__)
def test_largest_texel_error_below_0_1_at_default_settings(make):
    sf, ref, _ = _run(make(), DEFAULT)
    assert np.abs(sf - ref).max() < 0.1


@pytest.mark.parametrize("make", SCENES, ids=lambda m: m.__name__)
def test_largest_texel_error_below_0_1_at_high_settings(make):
    sf, ref, _ = _run(make(), ROBUST)
    assert np.abs(sf - ref).max() < 0.1


@pytest.mark.parametrize("make", SCENES + HELD_OUT, ids=lambda m: m.__name__)
def test_light_is_in_the_occluder_set(make):
    sc = make()
    lv, lt = light_mesh(sc.light)
    tail = sc.triangles[-len(lt):] - (len(sc.vertices) - len(lv))
    np.testing.assert_array_equal(sc.vertices[-len(lv):], lv)
    np.testing.assert_array_equal(tail, lt)


@pytest.mark.parametrize("make", (thin_sheet, instances, louvre_open_tilted), ids=lambda m: m.__name__)
def test_a_planar_glowing_mesh_never_shadows_itself(make):
    # A segment from a point to a planar light meets the light's plane only
    # at its end, so with the light's triangles in the occluder set or not,
    # every visibility test and so every byte of the answer is the same. The
    # vertices stay: Embree's float32 coordinates are centred on their
    # bounding box, and another centre rounds a segment grazing an
    # occluder's edge (where RSB's probes converge) the other way.
    sc = make()
    n_light = len(light_mesh(sc.light)[1])
    sf_with, _, r_with = _run(sc, DEFAULT)
    sf_without, _, r_without = _run(sc, DEFAULT, triangles=sc.triangles[:-n_light])
    np.testing.assert_array_equal(sf_with, sf_without)
    np.testing.assert_array_equal(r_with.tests, r_without.tests)


def test_culled_reference_is_the_exact_reference():
    # The tile cull of the 144-box reference drops only occluders that miss
    # every frustum: on a spread subset of points it equals the plain call.
    sc = box_grid()
    sel = np.arange(0, len(sc.points), 23)
    full = exact_shadow_factor(sc.points[sel], sc.normals[sel], sc.light, sc.convex)
    culled = culled_exact_shadow_factor(sc.points[sel], sc.normals[sel], sc.light, sc.convex)
    np.testing.assert_allclose(culled, full, atol=1e-12)
    assert np.ptp(full) > 0.3  # the subset crosses real shadows


def test_glowing_cube_shadows_itself_in_the_reference():
    # The contact scene's light is a glowing cube (six two-sided faces): its
    # faces shadow one another in the bake, so the exact reference has it
    # as an occluder; without it, points would see faces through the cube.
    from robustness_scenes import contact
    sc = contact()
    assert any(np.array_equal(c, sc.light.vertices) for c in sc.convex)
    sel = np.arange(0, len(sc.points), 7)
    others = [c for c in sc.convex if not np.array_equal(c, sc.light.vertices)]
    with_cube = exact_shadow_factor(sc.points[sel], sc.normals[sel], sc.light, sc.convex)
    without = exact_shadow_factor(sc.points[sel], sc.normals[sel], sc.light, others)
    assert np.all(with_cube <= without + 1e-12)
    assert (without - with_cube).max() > 0.05


def test_fence_thin_occluders_repaired():
    # Slats alias VS's regular probes: the shifted validation points must
    # catch them, and the RMSE stays small at the default settings.
    sf, ref, r = _run(fence(), DEFAULT)
    err = np.abs(sf - ref)
    assert err.max() < 0.1 and np.sqrt(np.mean(err ** 2)) < 0.02
    assert r.config_counts["fallback"] > 0


def test_c000_blind_spot_repair():
    sc = blind_spot()
    sf0, ref, r0 = _run(sc, Settings.preset("standard", max_depth=0), bounds=False)
    assert np.abs(sf0 - ref).max() > 0.1  # the paper's algorithm misses the occluder
    sf1, _, r1 = _run(sc, Settings.preset("standard", max_depth=2))
    assert np.abs(sf1 - ref).max() < 0.1  # blind-spot subdivision finds it
    assert r1.config_counts["subdivided"] > 0


def test_cluttered_faces_fall_back_at_once(monkeypatch):
    # The fence fails validation everywhere: falling back where the clutter
    # is first seen (at the depth limit's sample density) must spend far
    # fewer tests than subdividing down to the limit first, and stay as
    # accurate against the exact reference.
    import penumbra.core.sources.subdivision as subdivision

    sc = fence()
    sf, ref, r = _run(sc, DEFAULT)
    monkeypatch.setattr(subdivision, "CLUTTER_MIN", 10 ** 9)  # never cluttered: subdivide to the limit
    sf_deep, _, r_deep = _run(sc, DEFAULT)
    assert r.tests.mean() < 0.6 * r_deep.tests.mean()
    assert np.abs(sf - ref).max() < 0.1
    rmse = lambda x: np.sqrt(np.mean((x - ref) ** 2))  # noqa: E731
    assert rmse(sf) < 1.5 * rmse(sf_deep)


def test_neighbour_evidence_catches_what_a_point_s_own_tests_miss(monkeypatch):
    # The close louvre's gaps are thin bands across the light: a point's own
    # validation points all miss one now and then (a texel seen fully
    # occluded where the exact answer is 0.157 lit). A face that failed at
    # the previous or next point of the row is treated as failed here.
    import penumbra.core.sources.subdivision as subdivision

    sc = louvre_close_flat()
    sf, ref, _ = _run(sc, DEFAULT)
    monkeypatch.setattr(subdivision, "NEIGHBOUR_EVIDENCE", False)
    sf_own, _, _ = _run(sc, DEFAULT)
    assert np.abs(sf_own - ref).max() > 0.1  # the point's own tests alone miss a gap
    assert np.abs(sf - ref).max() < 0.06


def test_detection_count_meets_its_miss_probability():
    # A wrong prediction on a fraction f of a triangle is missed by k
    # independent uniform points with probability (1 - f)^k: checked by
    # simulation against the count the rule picks.
    from penumbra.core.sources.subdivision import detection_count

    rs = np.random.default_rng(3)
    for share, guard, miss in ((0.5, 0.03, 0.05), (0.2, 0.05, 0.01), (0.1, 0.03, 0.1)):
        k = int(detection_count(share, guard, miss))
        f = guard / share
        missed = (rs.random((20000, k)) >= f).all(axis=1).mean()
        assert missed <= miss * 1.1 + 0.003
        assert (1 - f) ** (k - 1) > miss  # and no more points than needed
    assert detection_count(0.02, 0.03, 0.05) == 0  # a share below the guard cannot cost it


@pytest.mark.parametrize("make", (louvre_open_tilted, thin_sheet, instances), ids=lambda m: m.__name__)
def test_tests_per_texel_pinned(make):
    # Deterministic code on fixed scenes: a change in cost fails here, and
    # the new figure is a decision (update PINNED), not an accident.
    _, _, r = _run(make(), DEFAULT)
    print("pinned", make.__name__, int(r.tests.sum()))
    assert int(r.tests.sum()) == PINNED[make.__name__]


# Decision: standard preset, embree, seed 0, neighbour evidence and the
# detection-count rule on (576 / 784 / 784 texels); RSB epsilon 0.01 (at
# the paper's 0.05: 243781 / 144162 / 83918).
PINNED = {"louvre_open_tilted": 258590, "thin_sheet": 161218, "instances": 95011}
