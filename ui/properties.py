"""Scene settings for Penumbra's panel, and the bridge to ``BakeRequest``.

``PenumbraSceneSettings`` holds every setting of a bake (it is attached as
``bpy.types.Scene.penumbra`` by ``ui.register``); ``request_from_scene``
turns it into the plain-values ``BakeRequest`` that the panel's Bake button,
the headless command and the Python API all hand to a job. The quality
presets set the tolerances (RSB epsilon, Voronoi Search nu, Minimum
Finding mu; Sections 2.1, 2.2 and 3.3), read from ``core.settings``.
"""
from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.settings import DEFAULT_QUALITY, Settings
from ..pipeline import enums
from ..pipeline.gather import light_kind
from ..pipeline.request import (
    DEFAULT_MARGIN,
    DEFAULT_OUTPUT_DIR,
    DEFAULT_RESOLUTION,
    DEFAULT_TOLERANCES,
    MAX_MARGIN,
    MAX_RESOLUTION,
    BakeRequest,
)
from ..pipeline.validation import resolve_output_dir

# --------------------------------------------------------------------------
# Lights: which scene objects cast light, as the panel's list shows them
# --------------------------------------------------------------------------

def is_penumbra_light(obj) -> bool:
    """Area, point, spot and sun lamps and emissive meshes are the lights Penumbra bakes
    (``pipeline.gather.light_kind`` decides, for the bake too)."""
    return light_kind(obj) is not None


def scene_lights(scene) -> list:
    """The scene's Penumbra lights, sorted by name."""
    return sorted((o for o in scene.objects if is_penumbra_light(o)), key=lambda o: o.name)


class PenumbraLightItem(bpy.types.PropertyGroup):
    """One light in the panel's light list."""

    object: PointerProperty(
        name="Light",
        type=bpy.types.Object,
        description="The lamp (area, point, spot or sun) or glowing mesh this row stands for",
    )
    include: BoolProperty(
        name="Include",
        default=True,
        description="Bake the shadows of this light. Untick to leave it out of the bake",
    )


# --------------------------------------------------------------------------
# Quality presets
# --------------------------------------------------------------------------

QUALITY_ITEMS = enums.QUALITY_ITEMS_WITH_CUSTOM
CUSTOM_INDEX = enums.CUSTOM_INDEX  # the enum's integer value of CUSTOM


def preset_values(quality: str) -> tuple[float, float, float]:
    """(epsilon, nu, mu) of a preset name (any case), from core.settings."""
    s = Settings.preset(quality.lower())
    return s.epsilon, s.nu, s.mu


_in_preset_update = False


def _update_quality(self, context):
    global _in_preset_update
    if self.quality == "CUSTOM":
        return
    eps, nu, mu = preset_values(self.quality)
    _in_preset_update = True
    try:
        self.epsilon, self.nu, self.mu = eps, nu, mu
    finally:
        _in_preset_update = False


def _update_tolerance(self, context):
    # Editing a tolerance by hand turns the preset into "Custom" (unless the
    # values still match the preset exactly).
    if _in_preset_update or self.quality == "CUSTOM":
        return
    eps, nu, mu = preset_values(self.quality)
    if any(abs(a - b) > 1e-6 for a, b in ((self.epsilon, eps), (self.nu, nu), (self.mu, mu))):
        self["quality"] = CUSTOM_INDEX  # CUSTOM, without re-running the preset update


# --------------------------------------------------------------------------
# The settings group
# --------------------------------------------------------------------------

class PenumbraSceneSettings(bpy.types.PropertyGroup):
    """Everything a Penumbra bake needs, stored with the scene."""

    # --- receivers ---
    receivers_source: EnumProperty(
        name="Receivers",
        items=[
            ("SELECTED", "Selected Objects", "Bake lightmaps for the mesh objects you have selected"),
            ("COLLECTION", "Collection", "Bake lightmaps for every mesh object in a collection"),
        ],
        default="SELECTED",
        description="Which objects get a lightmap",
    )
    receivers_collection: PointerProperty(
        name="Collection",
        type=bpy.types.Collection,
        description="Every mesh object in this collection (and its child collections) gets a lightmap",
    )
    uv_map: StringProperty(
        name="UV Map",
        default="",
        description=(
            "The UV map the lightmap is laid out in. Leave empty to use the map named "
            "\"Lightmap\" if the object has one, otherwise its active render UV map"
        ),
    )

    # --- resolution ---
    resolution_mode: EnumProperty(
        name="Size",
        items=[
            ("FIXED", "Fixed", "Every lightmap has the same number of texels per side"),
            ("DENSITY", "Texel Density", "Size each lightmap from the object's surface area, in texels per metre"),
        ],
        default="FIXED",
        description="How the size of each lightmap is chosen",
    )
    resolution: IntProperty(
        name="Resolution",
        default=DEFAULT_RESOLUTION,
        min=1,
        max=MAX_RESOLUTION,
        soft_min=16,
        soft_max=4096,
        subtype="PIXEL",
        description="Width and height of each lightmap, in texels. Bake time grows with the square of this",
    )
    texel_density: FloatProperty(
        name="Texels per Metre",
        default=32.0,
        min=0.001,
        soft_min=1.0,
        soft_max=1024.0,
        description="How many texels cover one metre of surface; bigger objects get bigger lightmaps",
    )

    # --- quality ---
    quality: EnumProperty(
        name="Quality",
        items=QUALITY_ITEMS,
        default=DEFAULT_QUALITY.upper(),
        update=_update_quality,
        description="How carefully the soft shadow edges are found. Higher is slower and smoother",
    )
    epsilon: FloatProperty(
        name="Edge Tolerance (\u03b5)",
        default=DEFAULT_TOLERANCES.epsilon,
        min=0.001,
        max=0.999,
        soft_max=0.5,
        precision=3,
        update=_update_tolerance,
        description=(
            "How finely the light's outline is searched for the exact place a shadow starts, "
            "as a fraction of an edge. Smaller is more accurate and slower"
        ),
    )
    nu: FloatProperty(
        name="Gap Tolerance (\u03bd)",
        default=DEFAULT_TOLERANCES.nu,
        min=0.001,
        max=0.999,
        soft_max=0.5,
        precision=3,
        update=_update_tolerance,
        description=(
            "The largest gap along an edge in which a small occluder may be missed. "
            "Smaller catches thinner objects but is slower"
        ),
    )
    mu: FloatProperty(
        name="Minimum Tolerance (\u03bc)",
        default=DEFAULT_TOLERANCES.mu,
        min=0.001,
        max=0.999,
        soft_max=0.5,
        precision=3,
        update=_update_tolerance,
        description=(
            "How closely the darkest point of a partly hidden light edge is located. "
            "Smaller is more accurate and slower"
        ),
    )

    # --- what to bake ---
    mode: EnumProperty(
        name="Bake",
        items=enums.MODE_ITEMS,
        default="shadow",
        description="What the lightmap stores",
    )
    per_light: BoolProperty(
        name="One Map per Light",
        default=False,
        description="Bake a separate shadow map for each light instead of one combined map",
    )
    camera: BoolProperty(
        name="Camera Pass",
        default=False,
        description="Bake the shadows as seen from the scene camera (a screen-space pass) instead of lightmaps",
    )
    seed: IntProperty(
        name="Seed",
        default=0,
        min=0,
        description="Starting number for the random choices. The same seed always gives the same lightmap",
    )
    light_threshold: FloatProperty(
        name="Skip Weak Lights",
        default=0.0,
        min=0.0,
        max=0.5,
        soft_max=0.1,
        precision=3,
        subtype="FACTOR",
        description="Per texel, skip a light whose unshadowed light there is below this fraction of the texel's "
                    "strongest light (no shadow rays are spent on it; its light is added unshadowed). "
                    "0 bakes every light everywhere",
    )
    margin: IntProperty(
        name="Margin",
        default=DEFAULT_MARGIN,
        min=0,
        max=MAX_MARGIN,
        soft_max=64,
        subtype="PIXEL",
        description="How many texels the baked colours are spread past the edges of each UV island, "
                    "so filtering does not bleed in black",
    )

    # --- lights ---
    lights: CollectionProperty(type=PenumbraLightItem, name="Lights")
    lights_index: IntProperty(name="Active Light", default=0, min=0)

    # --- output ---
    output_dir: StringProperty(
        name="Output Folder",
        default=DEFAULT_OUTPUT_DIR,
        subtype="DIR_PATH",
        description=(
            "Folder the lightmap files are saved to. \"//\" means next to the .blend file. "
            "Leave empty to keep the lightmaps inside Blender only"
        ),
    )
    file_format: EnumProperty(
        name="File Format",
        items=enums.FORMAT_ITEMS,
        default="EXR",
        description="File type the lightmaps are saved as",
    )
    half_float: BoolProperty(
        name="Half Float",
        default=False,
        description="Save EXR files at half precision: half the size, plenty for shadows",
    )
    overwrite: BoolProperty(
        name="Overwrite",
        default=False,
        description="Replace lightmap files that already exist. "
                    "When off, the bake stops before writing anything if a file would be replaced",
    )
    # Lightmapping around the bake (pipeline/lightmap_uvs, atlas, material_hookup, bake_digest)
    unwrap: BoolProperty(
        name="Make Lightmap UVs",
        default=False,
        description="Give receivers without a \"Lightmap\" UV map one (Smart UV Project, margin from the texel size); "
                    "their other UV maps are not touched",
    )
    atlas_size: IntProperty(
        name="Atlas Size",
        default=0, min=0, max=MAX_RESOLUTION, soft_max=4096,
        description="Pack every receiver into shared pages of this many texels a side, each sized by its surface "
                    "area and the texel density (0: one image per receiver)",
    )
    apply_materials: BoolProperty(
        name="Wire Into Materials",
        default=False,
        description="After the bake, read each receiver's lightmap in its materials through one node group, "
                    "\"Penumbra Lightmap\", with an Enable switch (a material is made for an object without one); "
                    "Ctrl+Z undoes it",
    )
    changed_only: BoolProperty(
        name="Only What Changed",
        default=False,
        description="Re-bake only the receivers whose geometry, lights, nearby occluders or settings changed since "
                    "the bake recorded in the output folder's stats; the others keep their files",
    )
    fix_seams: BoolProperty(
        name="Blend Seams",
        default=True,
        description="Make the texels on both sides of UV seams agree, so no line shows where a surface is cut in UV",
    )


# --------------------------------------------------------------------------
# Operator: refresh the light list
# --------------------------------------------------------------------------

def refresh_light_list(scene) -> int:
    """Fill ``scene.penumbra.lights`` with the scene's area lights and
    emissive meshes, keeping the include ticks of lights already listed.
    Returns the number of lights listed."""
    settings = scene.penumbra
    previous = {item.object.name: item.include for item in settings.lights if item.object is not None}
    settings.lights.clear()
    for obj in scene_lights(scene):
        item = settings.lights.add()
        item.object = obj
        item.name = obj.name
        item.include = previous.get(obj.name, True)
    settings.lights_index = min(settings.lights_index, max(len(settings.lights) - 1, 0))
    return len(settings.lights)


class PENUMBRA_OT_refresh_lights(bpy.types.Operator):
    """Find the scene's area lights and glowing meshes and list them"""

    bl_idname = "penumbra.refresh_lights"
    bl_label = "Refresh Lights"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        n = refresh_light_list(context.scene)
        self.report({"INFO"}, f"Penumbra: {n} light{'s' if n != 1 else ''} found")
        return {"FINISHED"}


# --------------------------------------------------------------------------
# Settings -> BakeRequest
# --------------------------------------------------------------------------

def _is_mesh(obj) -> bool:
    return obj is not None and obj.type == "MESH"


def receiver_objects(scene, context=None) -> list:
    """The receiver objects the settings name (not yet validated)."""
    settings = scene.penumbra
    if settings.receivers_source == "COLLECTION":
        coll = settings.receivers_collection
        objs = list(coll.all_objects) if coll is not None else []
    else:
        if context is not None and getattr(context, "scene", None) == scene and hasattr(context, "selected_objects"):
            objs = list(context.selected_objects)
        else:
            view_layer = scene.view_layers[0] if scene.view_layers else None
            objs = [o for o in scene.objects if view_layer is not None and o.select_get(view_layer=view_layer)]
    seen, out = set(), []
    for o in objs:
        if _is_mesh(o) and o.name not in seen:
            seen.add(o.name)
            out.append(o)
    return sorted(out, key=lambda o: o.name)


def light_names(scene) -> list | None:
    """Names of the ticked lights in the list, or None (= every light
    found) when the list has never been filled."""
    settings = scene.penumbra
    if len(settings.lights) == 0:
        return None
    return [item.object.name for item in settings.lights if item.include and item.object is not None]


def _tolerance(value) -> float:
    return round(float(value), 6)


def request_from_scene(scene, context=None) -> BakeRequest:
    """Build the BakeRequest the scene's Penumbra settings describe.

    Receivers come from the selection (``context.selected_objects`` when a
    context for this scene is given, else the first view layer's selection)
    or from the chosen collection. Lights come from the light list (None =
    every light when it is empty). Visibility backend, chunk size, worker
    processes and the Dask cluster come from the add-on preferences."""
    from .preferences import get_preferences

    settings = scene.penumbra
    prefs = get_preferences(context)
    quality = settings.quality.lower()
    custom = quality == "custom"
    return BakeRequest(
        objects=[o.name for o in receiver_objects(scene, context)],
        lights=light_names(scene),
        mode=settings.mode,
        per_light=bool(settings.per_light),
        resolution=int(settings.resolution),
        texel_density=float(settings.texel_density) if settings.resolution_mode == "DENSITY" else 0.0,
        uv_map=settings.uv_map,
        quality=DEFAULT_QUALITY if custom else quality,
        # Stored as float32: round so 0.05 in the panel is 0.05 in the
        # request, exactly as the command line and the API pass it.
        epsilon=_tolerance(settings.epsilon),
        nu=_tolerance(settings.nu),
        mu=_tolerance(settings.mu),
        seed=int(settings.seed),
        light_threshold=round(float(settings.light_threshold), 6),
        margin=int(settings.margin),
        backend=prefs.backend,
        output_dir=resolve_output_dir(settings.output_dir),
        create_output_dir=True,  # like render output, the panel makes its folder (at the end of the bake)
        file_format=settings.file_format.lower(),
        half_float=bool(settings.half_float),
        overwrite=bool(settings.overwrite),
        unwrap=bool(settings.unwrap),
        atlas_size=int(settings.atlas_size),
        apply=bool(settings.apply_materials),
        changed_only=bool(settings.changed_only),
        fix_seams=bool(settings.fix_seams),
        write_images=True,
        camera=bool(settings.camera),
        chunk_points=int(prefs.chunk_points),
        workers=int(prefs.workers),
        dask=str(getattr(prefs, "dask", "") or ""),
    )


classes = (
    PenumbraLightItem,
    PenumbraSceneSettings,
    PENUMBRA_OT_refresh_lights,
)


def attach():
    bpy.types.Scene.penumbra = PointerProperty(type=PenumbraSceneSettings, name="Penumbra")


def detach():
    if hasattr(bpy.types.Scene, "penumbra"):
        del bpy.types.Scene.penumbra
