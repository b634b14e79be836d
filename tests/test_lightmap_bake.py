"""A lightmap baked from a real Blender scene against the exact reference.

The Fig. 7 scene is built in bpy (``operators/demo.py``), baked through
``BakeJob`` (gather → rasterise → core → images), and the shadow factor of
every texel is compared with the exact visible-domain reference
(``core/reference.py``: convex occluders, shapely, Lambert) at the very same
shading points.
"""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.core.reference import exact_shadow_factor  # noqa: E402
from penumbra.operators import demo  # noqa: E402
from penumbra.operators.bake_job import BakeJob  # noqa: E402
from penumbra.operators.bake_request import BakeRequest  # noqa: E402

RES = 64


@pytest.fixture(scope="module")
def baked():
    demo.build_fig7_scene("triangle")
    job = BakeJob(bpy.context, BakeRequest(objects=["Floor"], resolution=RES, write_images=False, seed=5))
    outcome = job.run()
    return job, outcome


def test_texels_sit_where_the_uv_map_says(baked):
    job, _ = baked
    tex = job.receivers[0].texels
    assert len(tex) == RES * RES  # the floor's UVs cover the whole square
    expected = (tex.xy + 0.5) / RES * 4.0 - 2.0  # u = (x + 2) / 4 on the 4 m floor
    assert np.abs(tex.points[:, :2] - expected).max() < 1e-9
    assert np.allclose(tex.normals, [0, 0, 1])


def test_lightmap_matches_the_exact_reference(baked):
    job, outcome = baked
    tex = job.receivers[0].texels
    res = job.result_by_receiver["Floor"]
    ours = res.shadow_factor()
    points = job.receivers[0].baker.pointset.points  # the offset points the core shaded
    exact = exact_shadow_factor(points, tex.normals, job.lights[0], demo.fig7_occluder_hulls())
    pen = (exact > 0.01) & (exact < 0.99)
    rmse = np.sqrt(np.mean((ours[pen] - exact[pen]) ** 2))
    print(f"demo lightmap {RES}²: penumbra texels {pen.sum()}, RMSE {rmse:.4f}, "
          f"max {np.abs(ours - exact).max():.3f}, tests/texel {res.tests.mean():.1f}")
    assert pen.sum() > 200
    assert rmse < 0.02
    assert np.abs(ours[~pen] - exact[~pen]).max() < 0.05
    # The image is the texels in place (row 0 = v = 0), unchanged by dilation.
    img = outcome.arrays["Floor/shadow"][..., 0]
    assert np.array_equal(img[tex.xy[:, 1], tex.xy[:, 0]], ours.astype(np.float32))
