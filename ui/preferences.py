"""Add-on preferences: machine-wide defaults for Penumbra bakes.

The visibility backend (Embree when its wheel is present, else the mathutils
BVH), the work-unit size of a bake step and the number of worker processes
(neither changes the result), and the resolution the Python API uses when
none is given; and the Dask cluster to bake on, if any.
"""
from __future__ import annotations

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty

from ..pipeline import enums
from ..pipeline.request import MAX_RESOLUTION, MAX_WORKERS, MIN_CHUNK_POINTS, Preferences

# The add-on's package is the parent of ``ui`` ("penumbra" in tests,
# "bl_ext.<repo>.penumbra" under the extension platform).
ADDON_PACKAGE = __package__.rpartition(".")[0]

_DEFAULTS = Preferences()


class PenumbraPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    backend: EnumProperty(
        name="Ray Tracer",
        items=enums.BACKEND_ITEMS,
        default=_DEFAULTS.backend,
        description="Which ray tracer tests whether the light is blocked",
    )
    chunk_points: IntProperty(
        name="Texels per Step",
        default=_DEFAULTS.chunk_points,
        min=MIN_CHUNK_POINTS,
        soft_max=1 << 20,
        description=(
            "How many texels are baked between progress updates. Smaller keeps Blender more "
            "responsive during a bake; the result is the same either way"
        ),
    )
    workers: IntProperty(
        name="Worker Processes",
        default=_DEFAULTS.workers,
        min=0,
        max=MAX_WORKERS,
        description=(
            "Processes baking at once with Embree, each on its own core (0: one per core, up to 8; "
            "1: only Blender itself). Fewer leave cores free for other work; the result is the same"
        ),
    )
    default_resolution: IntProperty(
        name="Default Resolution",
        default=_DEFAULTS.default_resolution,
        min=1,
        max=MAX_RESOLUTION,
        subtype="PIXEL",
        description="Lightmap size used by scripts (the Python API) when they do not give one",
    )

    dask: StringProperty(
        name="Dask Scheduler",
        default=_DEFAULTS.dask,
        description=(
            "Bake on a Dask cluster: its scheduler's address (tcp://HOST:8786), or local:N for N worker "
            "processes on this computer; empty bakes here. Needs the distributed package in Blender's "
            "Python (see farm/README.md); the result is the same"
        ),
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "backend")
        layout.prop(self, "chunk_points")
        layout.prop(self, "workers")
        layout.prop(self, "default_resolution")
        layout.prop(self, "dask")
        if self.dask.strip() and not _has_distributed():
            layout.label(text="Install distributed in Blender's Python to bake on Dask (farm/README.md)",
                         icon="ERROR")


def _has_distributed() -> bool:
    import importlib.util

    return importlib.util.find_spec("distributed") is not None


def get_preferences(context=None):
    """The add-on's preferences, or their defaults when not enabled."""
    ctx = context if context is not None else bpy.context
    prefs = getattr(ctx, "preferences", None) or bpy.context.preferences
    addon = prefs.addons.get(ADDON_PACKAGE) if prefs is not None else None
    if addon is not None and addon.preferences is not None:
        return addon.preferences
    return _DEFAULTS  # not enabled as an add-on (tests, the repo launcher): the defaults


classes = (PenumbraPreferences,)
