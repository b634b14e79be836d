"""Camera primary rays agree with Blender's own projection; scanline order."""
import numpy as np
import pytest

from penumbra.core.points.camera_rays import CameraModel, primary_rays, ray_limits, scanline_prev

bpy = pytest.importorskip("bpy")
from bpy_extras.object_utils import world_to_camera_view  # noqa: E402
from mathutils import Euler, Matrix, Vector  # noqa: E402


def _camera(scene, **kw):
    data = bpy.data.cameras.new("TestCam")
    obj = bpy.data.objects.new("TestCam", data)
    scene.collection.objects.link(obj)
    for k, v in kw.items():
        setattr(data, k, v)
    return obj


def _model(scene, obj):
    r = scene.render
    pct = r.resolution_percentage
    c = obj.data
    return CameraModel(
        type=c.type, matrix_world=np.array(obj.matrix_world), lens_mm=c.lens, sensor_width=c.sensor_width,
        sensor_height=c.sensor_height, sensor_fit=c.sensor_fit, ortho_scale=c.ortho_scale,
        shift_x=c.shift_x, shift_y=c.shift_y, clip_start=c.clip_start, clip_end=c.clip_end,
        resolution=(r.resolution_x * pct // 100, r.resolution_y * pct // 100),
        pixel_aspect_x=r.pixel_aspect_x, pixel_aspect_y=r.pixel_aspect_y,
    )


CASES = [
    dict(type="PERSP", sensor_fit="AUTO", res=(160, 90)),
    dict(type="PERSP", sensor_fit="AUTO", res=(90, 160), shift_x=0.13, shift_y=-0.21),
    dict(type="PERSP", sensor_fit="HORIZONTAL", res=(90, 160), shift_x=-0.1, lens=35.0),
    dict(type="PERSP", sensor_fit="VERTICAL", res=(160, 90), shift_y=0.3, sensor_height=18.0),
    dict(type="PERSP", sensor_fit="VERTICAL", res=(64, 200), aspect=(1.0, 1.7)),
    dict(type="PERSP", sensor_fit="AUTO", res=(120, 100), aspect=(2.0, 1.0), shift_x=0.2),
    dict(type="ORTHO", sensor_fit="AUTO", res=(160, 90), ortho_scale=5.0, shift_x=0.1),
    dict(type="ORTHO", sensor_fit="AUTO", res=(90, 160), ortho_scale=3.0, shift_y=0.25),
    dict(type="ORTHO", sensor_fit="VERTICAL", res=(160, 90), ortho_scale=4.0, aspect=(1.0, 1.5)),
    dict(type="ORTHO", sensor_fit="HORIZONTAL", res=(70, 130), ortho_scale=2.5, shift_x=-0.3, shift_y=0.1),
]


@pytest.mark.parametrize("case", CASES, ids=[f"{c['type']}-{c['sensor_fit']}-{c['res'][0]}x{c['res'][1]}-{i}"
                                             for i, c in enumerate(CASES)])
def test_rays_match_world_to_camera_view(case):
    scene = bpy.data.scenes.new("CamRays")
    r = scene.render
    r.resolution_x, r.resolution_y = case["res"]
    r.resolution_percentage = 100
    r.pixel_aspect_x, r.pixel_aspect_y = case.get("aspect", (1.0, 1.0))
    kw = {k: case[k] for k in ("type", "sensor_fit", "shift_x", "shift_y", "lens", "sensor_height", "ortho_scale")
          if k in case}
    obj = _camera(scene, **kw)
    obj.matrix_world = Matrix.LocRotScale(Vector((0.3, -4.0, 2.5)), Euler((1.1, 0.05, 0.2)), Vector((1.3, 0.7, 2.0)))
    bpy.context.view_layer.update()
    model = _model(scene, obj)
    o, d, xy = primary_rays(model)
    w, h = model.resolution
    assert o.shape == d.shape == (w * h, 3) and xy.shape == (w * h, 2)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert tuple(xy[0]) == (0, 0) and tuple(xy[w]) == (0, 1)  # rows bottom-up
    # A band of scanlines is exactly that slice of the whole frame's rays.
    r0, r1 = h // 3, h // 3 + 2
    ob, db, xyb = primary_rays(model, (r0, r1))
    np.testing.assert_array_equal(ob, o[r0 * w:r1 * w])
    np.testing.assert_array_equal(db, d[r0 * w:r1 * w])
    np.testing.assert_array_equal(xyb, xy[r0 * w:r1 * w])
    with pytest.raises(ValueError, match="rows"):
        primary_rays(model, (0, h + 1))
    rng = np.random.default_rng(7)
    pick = rng.choice(w * h, 200, replace=False)
    pick[:4] = [0, w - 1, w * (h - 1), w * h - 1]  # the corners
    t = rng.uniform(0.5, 20.0, len(pick))
    for i, ti in zip(pick, t):
        p = Vector((o[i] + ti * d[i]).tolist())
        v = world_to_camera_view(scene, obj, p)
        assert v.x == pytest.approx((xy[i, 0] + 0.5) / w, abs=1e-6)
        assert v.y == pytest.approx((xy[i, 1] + 0.5) / h, abs=1e-6)
        assert v.z > 0
    # Origins sit on the near clip plane (camera-space depth clip_start).
    axes = np.array(obj.matrix_world.normalized())[:3, :3]
    depth = (o - np.array(obj.matrix_world.translation)) @ -axes[:, 2]
    np.testing.assert_allclose(depth, model.clip_start, atol=1e-6)  # float32 matrices
    lim = ray_limits(model, d)
    np.testing.assert_allclose(((o + lim[:, None] * d) - np.array(obj.matrix_world.translation)) @ -axes[:, 2],
                               model.clip_end, rtol=1e-6)
    if model.type == "ORTHO":
        np.testing.assert_allclose(d, np.tile(-axes[:, 2], (len(d), 1)), atol=1e-12)
    bpy.data.objects.remove(obj)
    bpy.data.scenes.remove(scene)


def test_percentage_is_applied():
    m = CameraModel(resolution=(960, 540))
    o, d, xy = primary_rays(m)
    assert len(o) == 960 * 540


def test_bad_models():
    with pytest.raises(ValueError, match="resolution"):
        CameraModel(resolution=(0, 10))
    with pytest.raises(ValueError, match="resolution"):
        CameraModel(resolution=(16385, 10))
    with pytest.raises(ValueError, match="PANO"):
        CameraModel(type="PANO")
    with pytest.raises(ValueError, match="sensor fit"):
        CameraModel(sensor_fit="DIAGONAL")
    # Clipping may start at the camera itself, never behind it or past its end.
    assert CameraModel(clip_start=0.0, clip_end=10.0).clip_start == 0.0
    for start, end in ((-0.1, 10.0), (10.0, 10.0), (11.0, 10.0)):
        with pytest.raises(ValueError, match="clip range"):
            CameraModel(clip_start=start, clip_end=end)


def test_scanline_prev():
    mask = np.array([[1, 1, 0, 1], [0, 1, 1, 1], [1, 0, 0, 0]], dtype=bool)
    prev = scanline_prev(mask)
    # hit pixels in order: (0,0) (0,1) (0,3) | (1,1) (1,2) (1,3) | (2,0)
    assert prev.tolist() == [-1, 0, -1, -1, 3, 4, -1]
    assert scanline_prev(np.zeros((3, 4), bool)).shape == (0,)
    full = scanline_prev(np.ones((2, 3), bool))
    assert full.tolist() == [-1, 0, 1, -1, 3, 4]
    with pytest.raises(ValueError):
        scanline_prev(np.ones(4, bool))
