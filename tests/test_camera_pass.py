"""The camera render pass on the Fig. 7 scene (issue 5)."""
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.core.parallel.point_baker import PointBaker, PointSet  # noqa: E402
from penumbra.dev.demo import build_fig7_scene, fig7_occluder_hulls  # noqa: E402
from penumbra.dev.reference import exact_shadow_factor  # noqa: E402
from penumbra.pipeline import blender_compat, outputs  # noqa: E402
from penumbra.pipeline.camera_job import (  # noqa: E402
    CONFIG_PALETTE,
    CameraJob,
    add_compositor_shadow_multiply,
    camera_hits,
    config_colours,
    gather_camera,
)
from penumbra.pipeline.request import BakeRequest  # noqa: E402
from penumbra.pipeline.validation import BakeError  # noqa: E402

W, H = 160, 90


def _fig7():
    build_fig7_scene()  # floor, sphere, cone, box, emissive triangle, camera above and in front
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = W, H, 100
    sc.render.pixel_aspect_x = sc.render.pixel_aspect_y = 1.0
    for img in list(bpy.data.images):
        if img.name.startswith("Penumbra camera"):
            bpy.data.images.remove(img)
    return sc


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    sc = _fig7()
    out_dir = tmp_path_factory.mktemp("camera")
    # Small chunks: the frame is baked in several bands of scanlines.
    job = CameraJob(sc, BakeRequest(camera=True, output_dir=str(out_dir), seed=3, chunk_points=2500))
    assert len(job.bands) > 2
    outcome = job.run()
    return sc, job, outcome, out_dir


def _hits(job):
    """Every pixel's first hit, traced again for the whole frame at once."""
    return camera_hits(job.camera, job.visibility, job.scale)


def _floor(hits):
    p, n = hits.points, hits.normals
    return (np.abs(p[:, 2]) < 1e-5) & (n[:, 2] > 0.999) & (np.abs(p[:, :2]).max(axis=1) < 2.0)


def _at_hits(out, name, hits, channel=0):
    return out.arrays[name].reshape(-1, out.arrays[name].shape[2])[hits.pixel_index, channel]


def test_passes_and_outputs(baked):
    sc, job, out, out_dir = baked
    assert job.camera.resolution == (W, H)
    a = out.arrays
    for name, c in [("Shadow", 1), ("Shadow TriangleLight", 1), ("Irradiance", 3), ("Config", 1), ("Tests", 1),
                    ("Depth", 1), ("Normal", 3), ("Alpha", 1)]:
        assert a[name].shape == (H, W, c) and a[name].dtype == np.float32
    hit = a["Alpha"][..., 0] == 1
    assert 0.3 < hit.mean() < 0.95  # the floor and objects fill most of the frame; the sky is empty
    assert hit[0].all() and not hit[-1].all()  # bottom row (row 0) sees the floor, the top row sees sky
    assert np.all(a["Config"][~hit] == -1) and np.all(a["Shadow"][~hit] == 1) and np.all(a["Tests"][~hit] == 0)
    sf = a["Shadow"][hit]
    assert sf.min() == 0.0 and sf.max() == 1.0 and np.any((sf > 0.05) & (sf < 0.95))  # umbra, lit, penumbra
    np.testing.assert_array_equal(a["Shadow"], a["Shadow TriangleLight"])  # one light
    assert a["Tests"][hit].mean() > 5  # (points facing away from the light are culled: 0 tests)
    assert set(np.unique(a["Config"][hit]).astype(int) & 7) <= {0, 1, 2, 3, 4, 5}
    np.testing.assert_allclose(np.linalg.norm(a["Normal"][hit], axis=1), 1.0, atol=1e-5)
    # Depth: camera-space z of the hit; the floor under row 0 is in front of the camera, beyond clip start.
    assert np.all(a["Depth"][hit] > job.camera.clip_start) and np.all(a["Depth"][~hit] == 1e10)
    # Files: multilayer EXR, config PNG, stats JSON.
    stem = "Scene" if sc.name == "Scene" else outputs.sanitize_name(sc.name)
    assert sorted(os.listdir(out_dir)) == sorted(
        [f"{stem}_camera.exr", f"{stem}_camera_config.png", f"{stem}_camera_stats.json"])
    s = out.stats
    for k in ("tests_per_pixel_mean", "tests_per_texel_mean", "seconds_total", "configuration_counts",
              "dominant_configuration_texels", "settings", "seed", "lights", "config_palette"):
        assert k in s
    assert s["tests_per_pixel_mean"] == pytest.approx(a["Tests"][hit].mean(), rel=1e-6)
    assert s["hit_pixels"] == hit.sum() and s["pixels"] == W * H and s["seed"] == 3
    # Images.
    for p in ("Shadow", "Irradiance", "Config", "Tests", "Depth", "Normal", "Alpha"):
        img = bpy.data.images[f"Penumbra camera {p}"]
        assert tuple(img.size) == (W, H)
    px = np.empty(W * H * 4, dtype=np.float32)
    bpy.data.images["Penumbra camera Shadow"].pixels.foreach_get(px)
    np.testing.assert_array_equal(px.reshape(H, W, 4)[..., 0], a["Shadow"][..., 0])


def test_exr_channels_read_back(baked):
    _, job, out, out_dir = baked
    exr = next(f for f in out.files if f.endswith(".exr"))
    px, names, kinds = outputs.read_image_file(exr, with_formats=True)
    want = {"Shadow.Y", "Shadow.TriangleLight.Y", "Irradiance.R", "Irradiance.G", "Irradiance.B", "Config.Y",
            "Tests.Y", "Depth.Z", "Normal.X", "Normal.Y", "Normal.Z", "A"}
    assert set(names) == want and len(names) == len(want) and px.shape[2] == 12
    assert set(kinds) == {"float"}
    by = {n: px[..., i] for i, n in enumerate(names)}
    np.testing.assert_array_equal(by["Shadow.Y"], out.arrays["Shadow"][..., 0])
    np.testing.assert_array_equal(by["Config.Y"], out.arrays["Config"][..., 0])
    np.testing.assert_array_equal(by["Irradiance.G"], out.arrays["Irradiance"][..., 1])
    np.testing.assert_array_equal(by["A"], out.arrays["Alpha"][..., 0])
    png = next(f for f in out.files if f.endswith("_config.png"))
    cpx, cnames = outputs.read_image_file(png)
    assert cpx.shape == (H, W, 4)
    cfg = out.arrays["Config"][..., 0].astype(int)
    np.testing.assert_allclose(cpx[..., :3], config_colours(cfg), atol=1 / 255 + 1e-6)
    np.testing.assert_array_equal(cpx[..., 3], out.arrays["Alpha"][..., 0])


def test_config_palette_fixed():
    assert tuple(config_colours(np.array([-1]))[0]) == CONFIG_PALETTE["miss"]
    assert tuple(config_colours(np.array([3]))[0]) == pytest.approx(CONFIG_PALETTE["C222"])
    assert tuple(config_colours(np.array([16]))[0]) == pytest.approx(CONFIG_PALETTE["C000 occluded"])
    mf = config_colours(np.array([4 | 8]))[0]
    assert tuple(mf) == pytest.approx(tuple(0.5 * np.array(CONFIG_PALETTE["C011"]) + 0.5))


def test_agrees_with_lightmap_point_baker(baked):
    """The camera pass IS a PointBaker run over the hit points: the same points,
    query ids (pixel index) and scanline order give bit-identical results,
    however the frame was cut into bands of scanlines and chunks. A
    lightmap-style run over the same surface points with different ids and no
    scanline coherence (every point its own row, like isolated texels) draws
    other random first probes, so it agrees only to the algorithm's own
    tolerance (RSB error ~ epsilon): tight on average, not per pixel."""
    _, job, out, _ = baked
    hits = _hits(job)
    ps = hits.pointset
    assert len(ps) == int(out.arrays["Alpha"].sum())
    same = PointBaker(PointSet(ps.points, ps.normals, ps.query_ids, ps.prev), job.lights, job.visibility,
                      job.settings, chunk_points=777, occluder_bounds=job.occluder_bounds).run()
    np.testing.assert_array_equal(same.shadow_factor().astype(np.float32), _at_hits(out, "Shadow", hits))
    np.testing.assert_array_equal(same.tests.astype(np.float32), _at_hits(out, "Tests", hits))
    np.testing.assert_array_equal(same.irradiance().astype(np.float32)[:, 1], _at_hits(out, "Irradiance", hits, 1))
    np.testing.assert_array_equal(hits.depth.astype(np.float32), _at_hits(out, "Depth", hits))
    other = PointBaker(PointSet(ps.points, ps.normals, ps.query_ids + 10**7, np.full(len(ps), -1)), job.lights,
                       job.visibility, job.settings, occluder_bounds=job.occluder_bounds).run()
    floor = _floor(hits)
    d = other.shadow_factor()[floor] - same.shadow_factor()[floor]
    assert np.abs(d).mean() < 0.01
    assert np.sqrt(np.mean(d ** 2)) < 0.03
    assert np.mean(np.abs(d) < 0.05) > 0.95


def test_chunking_is_invisible(baked):
    sc, job, out, _ = baked
    j2 = CameraJob(sc, BakeRequest(camera=True, seed=3, chunk_points=1000, write_images=False))
    assert j2.total_steps > len(job.bands)  # more and smaller bands
    steps = []
    o2 = j2.run(report=lambda j: steps.append(j.progress))
    assert steps == sorted(steps) and j2.progress == 1.0
    for k in ("Shadow", "Irradiance", "Config", "Tests", "Depth"):
        np.testing.assert_array_equal(o2.arrays[k], out.arrays[k])


def test_against_exact_reference(baked):
    """Floor pixels against the exact visible-domain reference (convex
    occluders); a random 1000 of them keep the reference cheap (~7 s).

    The core's own Fig. 7 figure (bench/core_fig7.py, floor grid 256², paper
    preset) is a penumbra RMSE of about 0.008 against this reference; the
    camera pass must add nothing to it: its error is that of a lightmap-style
    bake of the very same surface points (other random ids, no scanline
    coherence), within the core's range, and exact outside the penumbra."""
    _, job, out, _ = baked
    hits = _hits(job)
    floor = np.flatnonzero(_floor(hits))
    pick = np.random.default_rng(0).choice(floor, 1000, replace=False)
    ref = exact_shadow_factor(hits.points[pick], hits.normals[pick], job.lights[0], fig7_occluder_hulls(),
                              segment_epsilon=job.settings.segment_epsilon)
    est = _at_hits(out, "Shadow", hits).astype(np.float64)[pick]
    ps = hits.pointset
    lm = PointBaker(PointSet(ps.points[pick], ps.normals[pick], ps.query_ids[pick] + 10**7, np.full(len(pick), -1)),
                    job.lights, job.visibility, job.settings).run().shadow_factor()
    pen = (ref > 0.01) & (ref < 0.99)
    assert pen.sum() > 100

    def rmse(x, m):
        return float(np.sqrt(np.mean((x[m] - ref[m]) ** 2)))

    everywhere = np.ones(len(ref), bool)
    print(f"camera pass: penumbra RMSE {rmse(est, pen):.4f} over {pen.sum()} pixels, all {rmse(est, everywhere):.4f}; "
          f"lightmap-style {rmse(lm, pen):.4f}, all {rmse(lm, everywhere):.4f}")
    assert np.abs(est[~pen] - ref[~pen]).max() < 0.02  # lit and umbra: exact
    assert rmse(est, pen) <= 1.3 * rmse(lm, pen) + 0.005
    assert rmse(est, pen) < 0.02
    assert rmse(est, everywhere) < 0.01


def test_compositor_helper(baked):
    sc, job, out, _ = baked
    tree = add_compositor_shadow_multiply(sc, bpy.data.images["Penumbra camera Shadow"])
    kinds = {n.bl_idname for n in tree.nodes}
    assert "CompositorNodeRLayers" in kinds and "CompositorNodeImage" in kinds
    assert blender_compat.scene_compositor(sc) == tree
    if blender_compat.uses_compositor_node_group():
        mix = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeMix")
        assert mix.blend_type == "MULTIPLY" and mix.data_type == "RGBA"
        out_node = next(n for n in tree.nodes if n.bl_idname == "NodeGroupOutput")
        assert out_node.inputs[0].is_linked
    else:  # Blender 4.x: the scene's own tree, into its Composite node
        mix = next(n for n in tree.nodes if n.bl_idname == "CompositorNodeMixRGB")
        assert mix.blend_type == "MULTIPLY"
        comp = next(n for n in tree.nodes if n.bl_idname == "CompositorNodeComposite")
        assert comp.inputs["Image"].links[0].from_node == mix
    img_node = next(n for n in tree.nodes if n.bl_idname == "CompositorNodeImage")
    assert img_node.image.name == "Penumbra camera Shadow" and img_node.outputs["Image"].is_linked


def test_ortho_camera_looking_down():
    sc = _fig7()
    cam = sc.camera
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 2.0
    cam.location = (0.0, -1.0, 5.0)
    cam.rotation_euler = (0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    job = CameraJob(sc, BakeRequest(camera=True, write_images=False))
    out = job.run()
    assert out.arrays["Alpha"].min() == 1.0  # the floor fills the frame
    hits = _hits(job)
    floor = _floor(hits)
    assert floor.mean() > 0.5
    np.testing.assert_allclose(out.arrays["Depth"].reshape(-1)[hits.pixel_index][floor], 5.0, atol=1e-5)
    # Pixel centres land where the orthographic frame puts them.
    p = hits.points[floor]
    assert p[:, 0].min() > -1.0 and p[:, 0].max() < 1.0


def _assert_refused(sc, tmp_path, match, **kw):
    before = {i.name for i in bpy.data.images}
    with pytest.raises(BakeError, match=match):
        CameraJob(sc, BakeRequest(camera=True, output_dir=str(tmp_path), **kw))
    assert os.listdir(tmp_path) == []
    assert {i.name for i in bpy.data.images} == before


def test_no_camera(tmp_path):
    sc = _fig7()
    sc.camera = None
    _assert_refused(sc, tmp_path, "no active camera")
    with pytest.raises(BakeError, match="no active camera"):
        gather_camera(sc)


def test_panoramic_camera(tmp_path):
    sc = _fig7()
    sc.camera.data.type = "PANO"
    _assert_refused(sc, tmp_path, "only perspective and orthographic")


def test_camera_inside_an_object(tmp_path):
    sc = _fig7()
    # The demo's meshes hold world coordinates (object origins at 0): the box's centre.
    sc.camera.location = tuple(fig7_occluder_hulls()[2].mean(axis=0))
    bpy.context.view_layer.update()
    _assert_refused(sc, tmp_path, "inside a closed mesh")
    # Just outside it, and under the open sky above the floor, is fine.
    sc.camera.location = (0.0, -3.0, 0.5)
    bpy.context.view_layer.update()
    sc.render.resolution_x, sc.render.resolution_y = 16, 9
    CameraJob(sc, BakeRequest(camera=True, write_images=False)).run()


@pytest.mark.parametrize("res,pct", [((4, 90), 1), ((20000, 100), 100), ((100, 17000), 100)])
def test_bad_resolution(tmp_path, res, pct):
    sc = _fig7()
    sc.render.resolution_x, sc.render.resolution_y = res
    sc.render.resolution_percentage = pct
    _assert_refused(sc, tmp_path, "between 1 and 16384 pixels per side")


def test_no_lights(tmp_path):
    sc = _fig7()
    bpy.data.objects.remove(bpy.data.objects["TriangleLight"], do_unlink=True)
    _assert_refused(sc, tmp_path, "no lights found")


def test_existing_output_refused(tmp_path):
    sc = _fig7()
    sc.render.resolution_x, sc.render.resolution_y = 16, 9
    (tmp_path / "Scene_camera_stats.json").write_text("{}")
    with pytest.raises(BakeError, match="already exists"):
        CameraJob(sc, BakeRequest(camera=True, output_dir=str(tmp_path)))
    assert os.listdir(tmp_path) == ["Scene_camera_stats.json"]


def test_cancel_writes_nothing(tmp_path):
    sc = _fig7()
    job = CameraJob(sc, BakeRequest(camera=True, output_dir=str(tmp_path), chunk_points=2000))
    job.step()
    job.cancel()
    with pytest.raises(BakeError, match="cancelled"):
        job.step()
    with pytest.raises(BakeError, match="cancelled"):
        job.finish()
    assert os.listdir(tmp_path) == []


def test_half_float_exr(tmp_path):
    sc = _fig7()
    sc.render.resolution_x, sc.render.resolution_y = 32, 18
    out = CameraJob(sc, BakeRequest(camera=True, output_dir=str(tmp_path), half_float=True, write_images=False)).run()
    px, names = outputs.read_image_file(next(f for f in out.files if f.endswith(".exr")))
    assert np.all(np.isfinite(px))
    depth = px[..., names.index("Depth.Z")]
    alpha = px[..., names.index("A")]
    assert np.all(depth[alpha == 0] == 65504.0) and np.any(alpha == 0)


def test_camera_seeing_nothing_warns_and_writes_empty_passes():
    sc = _fig7()
    sc.render.resolution_x, sc.render.resolution_y = 16, 9
    sc.camera.location = (0.0, 0.0, 20.0)
    sc.camera.rotation_euler = (np.pi, 0.0, 0.0)  # looking straight up, above everything
    bpy.context.view_layer.update()
    out = CameraJob(sc, BakeRequest(camera=True, write_images=False, chunk_points=50)).run()
    assert any("sees no surface" in w for w in out.warnings)
    assert out.arrays["Alpha"].max() == 0.0 and np.all(out.arrays["Shadow"] == 1.0)
    assert out.stats["hit_pixels"] == 0 and out.stats["tests_per_pixel_mean"] == 0.0


def test_missing_output_folder_is_made_only_when_asked(tmp_path):
    sc = _fig7()
    sc.render.resolution_x, sc.render.resolution_y = 16, 9
    target = tmp_path / "new" / "camera"
    with pytest.raises(BakeError, match="does not exist"):
        CameraJob(sc, BakeRequest(camera=True, output_dir=str(target), write_images=False))
    job = CameraJob(sc, BakeRequest(camera=True, output_dir=str(target), write_images=False, create_output_dir=True,
                                    stats_path=str(tmp_path / "elsewhere" / "s.json")))
    assert not target.exists()  # nothing is made before the bake ends
    job.run()
    assert sorted(os.listdir(target)) == ["Scene_camera.exr", "Scene_camera_config.png"]
    assert (tmp_path / "elsewhere" / "s.json").is_file()
