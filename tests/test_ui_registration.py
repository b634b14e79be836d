"""Registering Penumbra's UI: Scene.penumbra, presets, panels, preferences."""
import bpy

import pytest

import penumbra
from penumbra.pipeline import blender_compat
from penumbra.ui import panels, precheck_cache, preferences, properties

PANEL_NAMES = [c.__name__ for c in panels.classes if issubclass(c, bpy.types.Panel)]


@pytest.fixture(scope="module")
def registered():
    fresh = not hasattr(bpy.types.Scene, "penumbra")
    if fresh:
        penumbra.register()
    yield
    if fresh:
        penumbra.unregister()


def test_scene_settings_defaults(registered):
    s = bpy.context.scene.penumbra
    assert isinstance(s, properties.PenumbraSceneSettings)
    assert s.quality == "STANDARD"
    assert s.epsilon == pytest.approx(0.01) and s.nu == pytest.approx(0.25) and s.mu == pytest.approx(0.333)
    assert s.mode == "shadow" and s.file_format == "EXR" and s.resolution == 512
    assert s.output_dir == "//lightmaps/"
    assert s.bl_rna.properties["output_dir"].subtype == "DIR_PATH"
    assert s.receivers_source == "SELECTED" and s.resolution_mode == "FIXED"
    assert not s.per_light and not s.camera and not s.overwrite and not s.half_float
    assert s.seed == 0 and s.margin == 16


def test_every_setting_has_a_tooltip(registered):
    for prop in properties.PenumbraSceneSettings.bl_rna.properties:
        if prop.identifier in {"rna_type", "name", "lights", "lights_index"}:
            continue
        assert prop.description, prop.identifier


def test_quality_preset_sets_tolerances(registered):
    s = bpy.context.scene.penumbra
    try:
        # The enum is derived from core.settings' one table of presets.
        assert [i[0] for i in properties.QUALITY_ITEMS] == ["DRAFT", "PAPER", "STANDARD", "HIGH", "CUSTOM"]
        for name, expected in (("HIGH", (0.005, 0.125, 0.2)), ("DRAFT", (0.1, 0.34, 0.5)),
                               ("PAPER", (0.05, 0.25, 0.333)), ("STANDARD", (0.01, 0.25, 0.333))):
            s.quality = name
            assert (s.epsilon, s.nu, s.mu) == pytest.approx(expected, abs=1e-6)
            assert s.quality == name
        s.epsilon = 0.3  # hand edit -> Custom
        assert s.quality == "CUSTOM"
        req = properties.request_from_scene(bpy.context.scene)
        assert req.quality == "standard" and req.epsilon == 0.3 and req.nu == 0.25
        s.quality = "PAPER"
        assert properties.request_from_scene(bpy.context.scene).quality == "paper"
    finally:
        s.quality = "STANDARD"
    req = properties.request_from_scene(bpy.context.scene)
    # float32 storage is rounded away: the same values the CLI passes.
    assert (req.epsilon, req.nu, req.mu) == (0.01, 0.25, 0.333)


def test_request_from_scene_maps_settings(registered, tmp_path):
    scene = bpy.context.scene
    s = scene.penumbra
    coll = bpy.data.collections.new("PenumbraRecv")
    scene.collection.children.link(coll)
    mesh = bpy.data.meshes.new("PRecvMesh")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("PRecv", mesh)
    coll.objects.link(obj)
    try:
        s.receivers_source = "COLLECTION"
        s.receivers_collection = coll
        s.resolution_mode = "DENSITY"
        s.texel_density = 10.0
        s.mode = "irradiance"
        s.file_format = "PNG"
        s.output_dir = str(tmp_path)
        s.seed, s.margin, s.uv_map = 5, 3, "Bake"
        s.light_threshold = 0.05
        s.overwrite = s.camera = s.per_light = s.half_float = True
        req = properties.request_from_scene(scene)
        assert req.objects == ["PRecv"]
        assert req.texel_density == 10.0 and req.mode == "irradiance" and req.file_format == "png"
        assert req.output_dir == str(tmp_path) and req.seed == 5 and req.margin == 3 and req.uv_map == "Bake"
        assert req.overwrite and req.camera and req.per_light and req.half_float and req.write_images
        assert req.lights is None and req.backend == "auto" and req.light_threshold == 0.05
    finally:
        for prop in ("receivers_source", "receivers_collection", "resolution_mode", "texel_density", "mode",
                     "file_format", "output_dir", "seed", "margin", "uv_map", "overwrite", "camera",
                     "per_light", "half_float", "light_threshold"):
            s.property_unset(prop)
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
        bpy.data.collections.remove(coll)


def test_refresh_lights_lists_lamps_and_emissive_meshes(registered):
    scene = bpy.context.scene
    made = []
    lamp = bpy.data.lights.new("PLamp", "AREA")
    point = bpy.data.lights.new("PPoint", "POINT")
    mat = bpy.data.materials.new("PGlow")
    bsdf = blender_compat.ensure_material_nodes(mat).nodes.get("Principled BSDF")
    bsdf.inputs["Emission Strength"].default_value = 5.0
    bsdf.inputs["Emission Color"].default_value = (1, 1, 1, 1)
    mesh = bpy.data.meshes.new("PGlowMesh")
    mesh.from_pydata([(0, 0, 3), (1, 0, 3), (0, 1, 3)], [], [(0, 1, 2)])
    mesh.materials.append(mat)
    for name, data in (("PArea", lamp), ("PPointObj", point), ("PGlowObj", mesh)):
        ob = bpy.data.objects.new(name, data)
        scene.collection.objects.link(ob)
        made.append(ob)
    try:
        assert bpy.ops.penumbra.refresh_lights() == {"FINISHED"}
        names = [item.object.name for item in scene.penumbra.lights]
        assert "PArea" in names and "PGlowObj" in names and "PPointObj" in names  # point lamps are lights
        scene.penumbra.lights[names.index("PArea")].include = False
        bpy.ops.penumbra.refresh_lights()  # keeps the ticks
        assert "PArea" not in properties.light_names(scene)
        assert "PGlowObj" in properties.light_names(scene)
    finally:
        scene.penumbra.lights.clear()
        for ob in made:
            bpy.data.objects.remove(ob)
        bpy.data.lights.remove(lamp)
        bpy.data.lights.remove(point)
        bpy.data.meshes.remove(mesh)
        bpy.data.materials.remove(mat)
    assert properties.light_names(scene) is None  # empty list = every light


def test_panels_and_operators_registered(registered):
    for name in PANEL_NAMES + ["PENUMBRA_UL_lights"]:
        assert hasattr(bpy.types, name), name
    assert len(PANEL_NAMES) == 12  # two places x (main + five subpanels)
    assert panels.PENUMBRA_PT_render.bl_context == "render"
    assert panels.PENUMBRA_PT_view3d.bl_category == "Penumbra"
    assert panels.PENUMBRA_PT_view3d.bl_region_type == "UI"
    subs = [c for c in panels.classes if getattr(c, "bl_parent_id", "")]
    assert {c.bl_parent_id for c in subs} == {"PENUMBRA_PT_render", "PENUMBRA_PT_view3d"}
    assert hasattr(bpy.ops.penumbra, "bake") and hasattr(bpy.ops.penumbra, "refresh_lights")
    assert "UNDO" in bpy.types.PENUMBRA_OT_bake.bl_options
    # Scripts (no area) are not blocked by the panel's checks.
    assert bpy.ops.penumbra.bake.poll()


def test_preferences_bl_idname_is_top_package(registered):
    assert preferences.PenumbraPreferences.bl_idname == penumbra.__name__ == "penumbra"
    assert preferences.ADDON_PACKAGE == penumbra.__name__
    prefs = preferences.get_preferences()  # not enabled as an add-on: defaults
    assert prefs.backend == "auto" and prefs.chunk_points == 32768 and prefs.default_resolution == 512
    assert prefs.workers == 0


def test_precheck_cache_reports_no_receivers(registered):
    for ob in bpy.context.scene.objects:
        ob.select_set(False)
    checks = precheck_cache.cached_precheck(bpy.context)
    assert any(sev == "ERROR" and "receiver" in msg.lower() for sev, msg in checks)


def test_unregister_cleanly_and_again():
    was = hasattr(bpy.types.Scene, "penumbra")
    if not was:
        penumbra.register()
    penumbra.unregister()
    try:
        assert not hasattr(bpy.types.Scene, "penumbra")
        for name in PANEL_NAMES + ["PENUMBRA_UL_lights", "PENUMBRA_OT_bake", "PenumbraPreferences"]:
            assert not hasattr(bpy.types, name), name
        assert precheck_cache._bump_generation not in bpy.app.handlers.depsgraph_update_post
    finally:
        penumbra.register()
        if not was:
            penumbra.unregister()


class _Layout:
    """Accepts every UILayout call; records prop/operator names."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        def call(*args, **kw):
            label = args[1] if name == "prop" and len(args) > 1 else (args[0] if args else kw.get("text"))
            self.log.append((name, label))
            return self
        return call

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)


@pytest.mark.parametrize("source, mode", [("SELECTED", "FIXED"), ("COLLECTION", "DENSITY")])
def test_panel_draw_functions_run(registered, source, mode):
    s = bpy.context.scene.penumbra
    s.receivers_source, s.resolution_mode = source, mode
    try:
        log = []
        for fn in (panels.draw_main, panels.draw_lights, panels.draw_receivers, panels.draw_quality,
                   panels.draw_output):
            fn(_Layout(log), bpy.context)
        names = {a for _, a in log}
        assert "penumbra.bake" in names and "penumbra.refresh_lights" in names
        assert {"quality", "epsilon", "nu", "mu", "output_dir", "file_format", "mode"} <= names
        assert ("texel_density" in names) == (mode == "DENSITY")
    finally:
        s.property_unset("receivers_source")
        s.property_unset("resolution_mode")
