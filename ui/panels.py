"""Penumbra's panels: Properties editor > Render tab, and the 3D viewport's
sidebar tab "Penumbra".

Both show the same content (one mixin per panel kind): the Bake button with
the pre-bake checks (``pipeline/precheck.py``, cached by ``precheck_cache``) above it, the progress bar while
a bake runs, and sub-panels for lights, receivers, quality and output.
"""
from __future__ import annotations

import bpy

from ..pipeline.modal_driver import running_driver
from ..pipeline.request import DEFAULT_UV_MAP
from .precheck_cache import cached_precheck

# --------------------------------------------------------------------------
# Lights list
# --------------------------------------------------------------------------

class PENUMBRA_UL_lights(bpy.types.UIList):
    """The scene's lights (area, point, spot, sun) and glowing meshes, each with an include tick."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        obj = item.object
        if obj is None:
            layout.label(text=f"{item.name} (deleted)", icon="ERROR")
            return
        icon = "LIGHT_AREA" if obj.type == "LIGHT" else "MESH_DATA"
        row = layout.row(align=True)
        row.prop(item, "include", text="")
        row.label(text=obj.name, icon=icon)

    def filter_items(self, context, data, propname):
        items = getattr(data, propname)
        flt = [self.bitflag_filter_item] * len(items)
        if self.filter_name:
            needle = self.filter_name.lower()
            flt = [self.bitflag_filter_item if needle in it.name.lower() else 0 for it in items]
        return flt, []


# --------------------------------------------------------------------------
# Drawing, shared by both panel kinds
# --------------------------------------------------------------------------

def draw_main(layout, context):
    driver = running_driver()
    if driver is not None and driver.running:
        col = layout.column()
        col.progress(factor=driver.progress, type="BAR", text=driver.status_line().removeprefix("Penumbra: "))
        col.label(text="Press Esc to cancel; nothing is written until the end", icon="INFO")
        return
    checks = cached_precheck(context)
    errors = [m for sev, m in checks if sev == "ERROR"]
    col = layout.column(align=True)
    for sev, message in checks:
        col.label(text=message, icon="ERROR" if sev == "ERROR" else "INFO")
    row = layout.row()
    row.scale_y = 1.5
    row.enabled = not errors
    row.operator("penumbra.bake", text="Bake Penumbra" if not errors else "Cannot Bake", icon="RENDER_STILL")


def draw_lights(layout, context):
    settings = context.scene.penumbra
    row = layout.row()
    row.template_list("PENUMBRA_UL_lights", "", settings, "lights", settings, "lights_index", rows=3)
    row.operator("penumbra.refresh_lights", text="", icon="FILE_REFRESH")
    if len(settings.lights) == 0:
        layout.label(text="Empty list: every light and glowing mesh is used", icon="INFO")
    layout.prop(settings, "per_light")


def draw_receivers(layout, context):
    settings = context.scene.penumbra
    layout.use_property_split = True
    layout.use_property_decorate = False
    layout.prop(settings, "receivers_source")
    if settings.receivers_source == "COLLECTION":
        layout.prop(settings, "receivers_collection")
    try:
        layout.prop(settings, "uv_map", placeholder=DEFAULT_UV_MAP)
    except TypeError:  # "placeholder" is newer than some 4.x releases
        layout.prop(settings, "uv_map")
    layout.prop(settings, "resolution_mode")
    if settings.resolution_mode == "FIXED":
        layout.prop(settings, "resolution")
    else:
        layout.prop(settings, "texel_density")
    layout.prop(settings, "margin")


def draw_quality(layout, context):
    settings = context.scene.penumbra
    layout.use_property_split = True
    layout.use_property_decorate = False
    layout.prop(settings, "mode")
    layout.prop(settings, "quality")
    col = layout.column(align=True)
    col.prop(settings, "epsilon")
    col.prop(settings, "nu")
    col.prop(settings, "mu")
    layout.prop(settings, "seed")
    layout.prop(settings, "light_threshold")
    layout.prop(settings, "camera")


def draw_output(layout, context):
    settings = context.scene.penumbra
    layout.use_property_split = True
    layout.use_property_decorate = False
    layout.prop(settings, "output_dir")
    layout.prop(settings, "file_format")
    sub = layout.column()
    sub.active = settings.file_format == "EXR"
    sub.prop(settings, "half_float")
    layout.prop(settings, "overwrite")


def draw_lightmapping(layout, context):
    settings = context.scene.penumbra
    layout.use_property_split = True
    layout.use_property_decorate = False
    layout.prop(settings, "unwrap")
    layout.prop(settings, "atlas_size")
    layout.prop(settings, "apply_materials")
    layout.prop(settings, "changed_only")
    layout.prop(settings, "fix_seams")


class PenumbraPanelMixin:
    """What every Penumbra panel shares: where it lives is set per panel kind."""

    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "penumbra")


class _MainMixin(PenumbraPanelMixin):
    bl_label = "Penumbra"
    bl_options = set()

    def draw(self, context):
        draw_main(self.layout, context)


SUBPANELS = (
    ("lights", "Lights", draw_lights),
    ("receivers", "Receivers", draw_receivers),
    ("quality", "Quality", draw_quality),
    ("output", "Output", draw_output),
    ("lightmapping", "Lightmapping", draw_lightmapping),
)


class PENUMBRA_PT_render(_MainMixin, bpy.types.Panel):
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"


class PENUMBRA_PT_view3d(_MainMixin, bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Penumbra"


def _make_subpanels(parent):
    out = []
    for key, label, fn in SUBPANELS:
        attrs = {
            "bl_label": label,
            "bl_idname": f"{parent.__name__}_{key}",
            "bl_parent_id": parent.__name__,
            "bl_space_type": parent.bl_space_type,
            "bl_region_type": parent.bl_region_type,
            "draw": (lambda f: (lambda self, context: f(self.layout, context)))(fn),
        }
        if hasattr(parent, "bl_context"):
            attrs["bl_context"] = parent.bl_context
        if hasattr(parent, "bl_category"):
            attrs["bl_category"] = parent.bl_category
        out.append(type(f"{parent.__name__}_{key}", (PenumbraPanelMixin, bpy.types.Panel), attrs))
    return out


classes = (
    PENUMBRA_UL_lights,
    PENUMBRA_PT_render,
    *_make_subpanels(PENUMBRA_PT_render),
    PENUMBRA_PT_view3d,
    *_make_subpanels(PENUMBRA_PT_view3d),
)
