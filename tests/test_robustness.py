"""Robustness suite (issue 7): scenes outside the paper's tests, against independent truth."""
import numpy as np
import pytest

from robustness_scenes import SCENES, blind_spot, fence
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light
from penumbra.core.visibility.backends import make_visibility

DEFAULT = Settings.preset("standard")  # the product default: subdivision and the out-of-class repairs on
ROBUST = Settings.preset("high")


def _run(sc, settings, bounds=True):
    vis, _ = make_visibility(sc.vertices, sc.triangles, "embree")
    ob = OccluderBounds(sc.vertices, sc.triangles) if bounds else None
    r = shade_light(sc.points, sc.normals, sc.light, vis, settings, sc.query_ids, sc.prev, occluder_bounds=ob)
    u = r.unshadowed.sum(1)
    sf = np.where(u > 0, r.shadowed.sum(1) / np.where(u > 0, u, 1.0), 1.0)
    return sf, sc.reference(vis), r


@pytest.mark.parametrize("make", SCENES, ids=lambda m: m.__name__)
def test_largest_texel_error_below_0_1_at_default_settings(make):
    sf, ref, _ = _run(make(), DEFAULT)
    assert np.abs(sf - ref).max() < 0.1


@pytest.mark.parametrize("make", SCENES, ids=lambda m: m.__name__)
def test_largest_texel_error_below_0_1_at_high_settings(make):
    sf, ref, _ = _run(make(), ROBUST)
    assert np.abs(sf - ref).max() < 0.1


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
