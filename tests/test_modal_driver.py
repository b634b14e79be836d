"""The modal bake path without an event loop: ModalBakeDriver.tick() to the
end, cancel half-way (nothing written, no Image changed), the operator's
script path and the API giving the same pixels."""
import bpy

import numpy as np
import pytest

import penumbra
from penumbra import api
from penumbra.pipeline import modal_driver  # noqa: F401  (an import error must fail, not skip)
from penumbra.pipeline.request import BakeRequest
from penumbra.ui import bake_operator

NAMES = ("DrvFloor", "DrvBox", "DrvKey")


@pytest.fixture(scope="module")
def scene():
    fresh = not hasattr(bpy.types.Scene, "penumbra")
    if fresh:
        penumbra.register()
    sc = bpy.context.scene
    floor = bpy.data.meshes.new("DrvFloor")
    floor.from_pydata([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], [], [(0, 1, 2, 3)])
    uv = floor.uv_layers.new(name="Lightmap")
    for loop, (u, v) in zip(uv.data, ((0, 0), (1, 0), (1, 1), (0, 1))):
        loop.uv = (u, v)
    box = bpy.data.meshes.new("DrvBox")
    box.from_pydata([(-0.3, -0.3, 0.6), (0.3, -0.3, 0.6), (0.3, 0.3, 0.6), (-0.3, 0.3, 0.6)], [], [(0, 1, 2, 3)])
    lamp = bpy.data.lights.new("DrvKey", "AREA")
    lamp.size = 1.0
    objs = []
    for name, data, loc in (("DrvFloor", floor, (0, 0, 0)), ("DrvBox", box, (0, 0, 0)), ("DrvKey", lamp, (0, 0, 2))):
        ob = bpy.data.objects.new(name, data)
        ob.location = loc
        sc.collection.objects.link(ob)
        objs.append(ob)
    bpy.context.view_layer.update()
    yield sc
    for ob in objs:
        bpy.data.objects.remove(ob)
    for img in [i for i in bpy.data.images if i.name.startswith("Penumbra DrvFloor")]:
        bpy.data.images.remove(img)
    bpy.data.meshes.remove(floor)
    bpy.data.meshes.remove(box)
    bpy.data.lights.remove(lamp)
    if fresh:
        penumbra.unregister()


def request(tmp_path=None, **kw):
    base = dict(objects=["DrvFloor"], lights=["DrvKey"], resolution=16, chunk_points=32, margin=2,
                output_dir=str(tmp_path) if tmp_path else "", write_images=True)
    base.update(kw)
    return BakeRequest(**base)


def pixels(name):
    img = bpy.data.images[name]
    a = np.empty(len(img.pixels), np.float32)
    img.pixels.foreach_get(a)
    return a


def test_tick_until_done(scene, tmp_path):
    driver = modal_driver.ModalBakeDriver(scene, request(tmp_path), budget=0.0)
    assert driver.job.total_steps > 2
    ticks, last = 0, -1.0
    while not driver.tick():
        ticks += 1
        assert driver.running and driver.progress >= last
        last = driver.progress
        assert "%" in driver.status_line()
    assert ticks >= driver.job.total_steps - 1  # at least one step per band of rows
    out = driver.outcome
    assert driver.done and driver.progress == 1.0
    assert out.files and all((tmp_path / f).exists() for f in out.files)
    assert out.images and out.images[0] in bpy.data.images
    arr = out.arrays["DrvFloor/shadow"]
    assert arr.shape[:2] == (16, 16) and arr.dtype == np.float32
    assert 0.0 <= arr.min() < arr.max() <= 1.0  # some shadow, some light
    summary = modal_driver.outcome_summary(out)
    assert "texels" in summary and "tests/texel" in summary and str(tmp_path) in summary


def test_cancel_half_way_writes_nothing(scene, tmp_path):
    first = modal_driver.ModalBakeDriver(scene, request(), budget=0.0).run()
    image = first.images[0]
    before = pixels(image).copy()
    images_before = set(bpy.data.images.keys())
    out_dir = tmp_path / "cancelled"
    out_dir.mkdir()
    driver = modal_driver.ModalBakeDriver(scene, request(out_dir, seed=11, mode="shadow"), budget=0.0)
    for _ in range(driver.job.total_steps // (2 * driver.job.workers)):  # half-way
        assert not driver.tick()
    driver.cancel()
    assert driver.cancelled and not driver.running and driver.outcome is None
    assert list(out_dir.iterdir()) == []
    assert set(bpy.data.images.keys()) == images_before
    assert np.array_equal(pixels(image), before)
    with pytest.raises(RuntimeError):
        driver.tick()


def test_operator_execute_with_overrides(scene, tmp_path):
    assert bpy.ops.penumbra.bake(objects=[{"name": "DrvFloor"}], lights=[{"name": "DrvKey"}], resolution=16,
                                 mode="shadow", output_dir=str(tmp_path), seed=3, margin=2) == {"FINISHED"}
    assert (tmp_path / "DrvFloor_shadow.exr").is_file()
    with pytest.raises(RuntimeError, match="NoSuchLight"):
        bpy.ops.penumbra.bake(objects=[{"name": "DrvFloor"}], lights=[{"name": "NoSuchLight"}], resolution=8)
    assert modal_driver.running_driver() is None


def test_operator_request_overrides_only_what_is_set(scene):
    class Props:
        def __init__(self, given):
            self.given = given

        def is_property_set(self, name):
            return name in self.given

    op = bake_operator.PENUMBRA_OT_bake
    fake = type("FakeOp", (), {"properties": Props({"quality", "resolution"}), "quality": "HIGH",
                               "resolution": 64, "objects": [], "lights": []})()
    req = op.build_request(fake, bpy.context)
    assert req.quality == "high" and req.epsilon is None and req.resolution == 64
    assert req.mode == scene.penumbra.mode and req.seed == scene.penumbra.seed


def test_api_matches_driver_and_writes_nothing(scene, tmp_path):
    settings = api.BakeSettings(resolution=16, margin=2, chunk_points=32, seed=4)
    images_before = set(bpy.data.images.keys())
    out = api.bake_lightmaps([bpy.data.objects["DrvFloor"]], lights=["DrvKey"], settings=settings, scene=scene)
    assert out.files == [] and out.images == [] and set(bpy.data.images.keys()) == images_before
    ref = modal_driver.ModalBakeDriver(scene, request(seed=4, write_images=False)).run()
    np.testing.assert_array_equal(out.arrays["DrvFloor/shadow"], ref.arrays["DrvFloor/shadow"])
    with pytest.raises(ValueError, match="output_dir"):
        api.bake_lightmaps(["DrvFloor"], write=True, settings=settings)
    out = api.bake_lightmaps("DrvFloor", lights="DrvKey", settings=settings, write=True, output_dir=str(tmp_path))
    assert out.files and all(pathlib_exists(f) for f in out.files)


def pathlib_exists(p):
    import os

    return os.path.exists(p)


class _WM:
    def __init__(self):
        self.calls = []

    def event_timer_add(self, step, window=None):
        self.calls.append(("timer_add", step))
        return "timer"

    def event_timer_remove(self, t):
        self.calls.append(("timer_remove", t))

    def progress_begin(self, a, b):
        self.calls.append(("begin", a, b))

    def progress_update(self, v):
        self.calls.append(("update", v))

    def progress_end(self):
        self.calls.append(("end",))

    def modal_handler_add(self, op):
        self.calls.append(("handler",))


class _WS:
    text = "unset"

    def status_text_set(self, text):
        self.text = text


def _fake_operator(driver):
    op = bake_operator.PENUMBRA_OT_bake
    ns = {k: getattr(op, k) for k in ("modal", "_cleanup", "_status", "_report_outcome")}
    fake = type("FakeBakeOp", (), ns)()
    fake._driver, fake._timer, fake.reports = driver, "timer", []
    fake.report = lambda level, msg: fake.reports.append((set(level), msg))
    ctx = type("Ctx", (), {"window_manager": _WM(), "workspace": _WS(), "screen": None})()
    return fake, ctx


@pytest.mark.parametrize("cancel", [False, True])
def test_modal_events(scene, tmp_path, cancel):
    driver = modal_driver.ModalBakeDriver(scene, request(tmp_path, seed=21), budget=0.0)
    modal_driver.set_running(driver)
    fake, ctx = _fake_operator(driver)
    timer = type("Ev", (), {"type": "TIMER"})()
    assert fake.modal(ctx, type("Ev", (), {"type": "MOUSEMOVE"})()) == {"PASS_THROUGH"}
    assert fake.modal(ctx, timer) == {"RUNNING_MODAL"}
    assert "%" in ctx.workspace.text and ("update", 0) != ctx.window_manager.calls[-1]
    if cancel:
        assert fake.modal(ctx, type("Ev", (), {"type": "ESC"})()) == {"CANCELLED"}
        assert fake.reports[-1] == ({"WARNING"}, "Penumbra bake cancelled: nothing was written")
        assert list(tmp_path.iterdir()) == []
    else:
        while (r := fake.modal(ctx, timer)) == {"RUNNING_MODAL"}:
            pass
        assert r == {"FINISHED"} and fake.reports[0][0] == {"INFO"} and "texels" in fake.reports[0][1]
        assert (tmp_path / "DrvFloor_shadow.exr").is_file()
    assert ctx.workspace.text is None and ("end",) in ctx.window_manager.calls
    assert ("timer_remove", "timer") in ctx.window_manager.calls
    assert modal_driver.running_driver() is None
