"""The choices of a bake, declared once: every enum the panel, the operator,
the preferences and the command line offer is derived from these tables
(the Cycles add-on keeps its items in one ``enums.py`` the same way).

Ids are what ``BakeRequest`` stores (lower case); the Blender enum items use
the upper-case spelling where Blender's own enums do (quality, file format).
"""
from __future__ import annotations

from ..core.settings import DEFAULT_QUALITY, PRESET_DESCRIPTIONS, QUALITY_PRESETS  # noqa: F401  (re-exported)

MODES = ("shadow", "irradiance", "shadowmask")
FORMATS = ("exr", "png")
BACKENDS = ("auto", "embree", "bvh")

MODE_ITEMS = [
    ("shadow", "Shadow", "How much of the light reaches each texel: 1 = fully lit, 0 = fully in shadow"),
    ("irradiance", "Irradiance", "Direct light arriving at each texel, in colour, as Cycles' direct diffuse bake"),
    ("shadowmask", "Shadow Mask", "One shadow value per light in the colour channels (up to four lights)"),
]

# The presets of core.settings; the panel adds Custom (the default preset's
# repairs with the user's own tolerances).
QUALITY_ITEMS = [(name.upper(), name.capitalize(), PRESET_DESCRIPTIONS[name]) for name in QUALITY_PRESETS]
QUALITY_ITEMS_WITH_CUSTOM = QUALITY_ITEMS + [
    ("CUSTOM", "Custom", f"Your own tolerance values (set below), with the {DEFAULT_QUALITY} preset's repairs"),
]
CUSTOM_INDEX = len(QUALITY_PRESETS)  # the integer value of CUSTOM in QUALITY_ITEMS_WITH_CUSTOM

FORMAT_ITEMS = [
    ("EXR", "OpenEXR", "Floating point: keeps values above 1 (use for irradiance)"),
    ("PNG", "PNG", "16 bits per channel, values clamped to 0..1 (fine for shadow maps)"),
]

BACKEND_ITEMS = [
    ("auto", "Automatic", "Use Embree when it is available on this computer, otherwise Blender's own BVH"),
    ("embree", "Embree", "Intel Embree ray tracing: about ten times faster. Fails if Embree is not installed"),
    ("bvh", "Blender BVH", "Blender's built-in ray tracer: always available, slower"),
]

assert tuple(i[0] for i in MODE_ITEMS) == MODES
assert tuple(i[0].lower() for i in FORMAT_ITEMS) == FORMATS
assert tuple(i[0] for i in BACKEND_ITEMS) == BACKENDS
