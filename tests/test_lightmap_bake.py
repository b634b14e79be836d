"""A lightmap baked from a real Blender scene against the exact reference.

The Fig. 7 scene is built in bpy (``dev/demo.py``), baked through
``BakeJob`` (gather → rasterise → core → images), and the shadow factor of
every texel is compared with the exact visible-domain reference
(``dev/reference.py``: convex occluders, shapely, Lambert) at the very same
shading points.
"""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.core.parallel.point_baker import PointSet, bake_points  # noqa: E402
from penumbra.core.points import raster  # noqa: E402
from penumbra.core.sources.configurations import CONFIG_NAMES  # noqa: E402
from penumbra.dev import demo  # noqa: E402
from penumbra.dev.reference import exact_shadow_factor  # noqa: E402
from penumbra.pipeline import gather  # noqa: E402
from penumbra.pipeline.job import TESTS_HISTOGRAM_EDGES  # noqa: E402
from penumbra.pipeline.lightmap_job import BakeJob  # noqa: E402
from penumbra.pipeline.request import BakeRequest  # noqa: E402

RES = 64


@pytest.fixture(scope="module")
def baked():
    demo.build_fig7_scene("triangle")
    # Small chunks: the receiver is baked in many bands of rows.
    job = BakeJob(bpy.context, BakeRequest(objects=["Floor"], resolution=RES, write_images=False, seed=5,
                                           chunk_points=512, workers=1))
    outcome = job.run()
    return job, outcome


def _texels(job):
    """The floor's texels, rasterised independently of the bake."""
    rm = gather.gather_receiver(bpy.context.evaluated_depsgraph_get(), bpy.data.objects["Floor"])
    tex = raster.rasterize(rm.uv, rm.positions, rm.normals, (RES, RES))
    return tex, raster.offset_points(tex.points, tex.normals, job.scale)


def test_texels_sit_where_the_uv_map_says(baked):
    job, _ = baked
    tex, _ = _texels(job)
    assert len(tex) == RES * RES  # the floor's UVs cover the whole square
    expected = (tex.xy + 0.5) / RES * 4.0 - 2.0  # u = (x + 2) / 4 on the 4 m floor
    assert np.abs(tex.points[:, :2] - expected).max() < 1e-9
    assert np.allclose(tex.normals, [0, 0, 1])
    assert len(job.bands) > 4


def test_lightmap_matches_the_exact_reference(baked):
    job, outcome = baked
    tex, points = _texels(job)
    img = outcome.arrays["Floor/shadow"][..., 0]
    ours = img[tex.xy[:, 1], tex.xy[:, 0]].astype(np.float64)
    exact = exact_shadow_factor(points, tex.normals, job.lights[0], demo.fig7_occluder_hulls())
    pen = (exact > 0.01) & (exact < 0.99)
    rmse = np.sqrt(np.mean((ours[pen] - exact[pen]) ** 2))
    print(f"demo lightmap {RES}²: penumbra texels {pen.sum()}, RMSE {rmse:.4f}, "
          f"max {np.abs(ours - exact).max():.3f}, tests/texel {outcome.stats['tests_per_texel_mean']:.1f}")
    assert pen.sum() > 200
    assert rmse < 0.02
    assert np.abs(ours[~pen] - exact[~pen]).max() < 0.05


def test_bands_do_not_change_the_pixels(baked):
    job, outcome = baked
    whole = BakeJob(bpy.context, BakeRequest(objects=["Floor"], resolution=RES, write_images=False, seed=5,
                                             chunk_points=RES * RES, workers=2)).run()
    assert np.array_equal(whole.arrays["Floor/shadow"], outcome.arrays["Floor/shadow"])
    assert whole.stats["tests_per_texel_mean"] == outcome.stats["tests_per_texel_mean"]


def test_stats_count_every_texel_once(baked):
    job, outcome = baked
    st = outcome.stats
    assert st["texels"] == RES * RES and sum(st["tests_per_texel_histogram"]["counts"]) == RES * RES
    dom = st["dominant_configuration_texels"]
    assert set(dom) == {"C000", "C002", "C022", "C222", "C011", "C112"}
    assert sum(dom.values()) == RES * RES and dom["C011"] > 0
    # The figures themselves, against one core bake of all the floor's
    # texels at once (no bands): the job's per-band sums must add up to it.
    tex, points = _texels(job)
    whole = bake_points(PointSet(points, tex.normals, tex.query_ids, tex.prev), job.lights, job.visibility,
                        job.settings, chunk_points=RES * RES, occluder_bounds=job.occluder_bounds)
    assert st["tests_per_texel_mean"] == pytest.approx(whole.tests.sum() / (RES * RES), rel=1e-12)
    hist = np.histogram(whole.tests, bins=TESTS_HISTOGRAM_EDGES)[0]
    assert st["tests_per_texel_histogram"]["counts"] == hist.tolist()
    codes = np.bincount(whole.config & 7, minlength=8)
    assert dom == {name: int(codes[code]) for code, name in CONFIG_NAMES.items()}


def test_chunks_follow_the_work_and_keep_the_pixels(baked, monkeypatch):
    """A chunk's working set grows with its tests: each chunk is cut when
    it is baked, to about ``TASK_TESTS`` tests at the heaviest chunk's
    tests per point so far (this band's and the bands' before), the job's
    first in the smallest chunk (nothing known yet), so light rows go in
    large chunks until heavy ones have been seen, and then none comes in a
    large chunk; the pixels and the stats stay those of the 512-point
    chunks."""
    from penumbra.core.parallel.point_baker import PointBaker

    job0, outcome = baked
    monkeypatch.setattr(PointBaker, "MIN_TASK_POINTS", 2 * RES)
    monkeypatch.setattr(PointBaker, "TASK_TESTS", 40 * RES * RES // 16)
    bands = []  # per band: [(points, tests)] of each chunk, recorded as merged
    merge = PointBaker._merge

    def recording(self, res):
        if res["index"] == 0:
            bands.append([])
        bands[-1].append((len(res["tests"]), int(res["tests"].sum())))
        merge(self, res)

    monkeypatch.setattr(PointBaker, "_merge", recording)
    job = BakeJob(bpy.context, BakeRequest(objects=["Floor"], resolution=RES, write_images=False, seed=5,
                                           chunk_points=RES * RES // 4, workers=1))
    out = job.run()
    assert np.array_equal(out.arrays["Floor/shadow"], outcome.arrays["Floor/shadow"])
    assert out.stats["tests_per_texel_histogram"] == outcome.stats["tests_per_texel_histogram"]
    assert out.stats["configuration_counts"] == outcome.stats["configuration_counts"]
    assert len(bands) == 4
    assert bands[0][0][0] <= 2 * RES  # no estimate yet: the smallest chunk
    heaviest, seen = 0.0, []  # (heaviest before it, points) of every chunk cut with an estimate
    for band in bands:
        for i, (p, t) in enumerate(band):
            if heaviest > 0 and i < len(band) - 1:  # a band's last chunk ends with the band
                assert p <= max(2 * RES, PointBaker.TASK_TESTS / heaviest) + RES  # cut at a row start past it
            if i or heaviest:
                seen.append((heaviest, p))
            heaviest = max(heaviest, t / p)
    # This floor's light rows come first, in large chunks; once its
    # heaviest rows have been seen, only small ones follow.
    light = max(p for h, p in seen if h < heaviest)
    heavy = max(p for h, p in seen if h == heaviest)
    assert light == RES * RES // 4 and heavy < RES * RES // 8
