"""The Bake operator (``penumbra.bake``): the panel's button and the script call.

Invoked from the UI it runs modally: a window-manager timer ticks a
``pipeline/modal_driver.ModalBakeDriver`` in slices of about 0.1 s, so
Blender stays responsive, shows progress and ETA, and Esc cancels with
nothing written. Called from a script (``bpy.ops.penumbra.bake(...)``) it
runs to the end at once; keyword arguments override the scene's Penumbra
settings.

Undo: with ``bl_options = {"REGISTER", "UNDO"}`` Blender pushes one undo step
("Penumbra Bake") when the operator returns FINISHED, from ``execute`` and
from a modal run alike, so the image datablocks a bake made or changed go
back in one Ctrl+Z. A cancelled or failed bake returns CANCELLED: no undo
step, and nothing was changed.
"""
from __future__ import annotations

import dataclasses

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..pipeline import enums, modal_driver
from ..pipeline.modal_driver import ModalBakeDriver, outcome_summary
from ..pipeline.request import (
    DEFAULT_MARGIN,
    DEFAULT_RESOLUTION,
    DEFAULT_TOLERANCES,
    MAX_MARGIN,
    MAX_RESOLUTION,
    BakeRequest,
)
from ..pipeline.validation import BakeError, resolve_output_dir
from .precheck_cache import cached_precheck
from .properties import request_from_scene

# --------------------------------------------------------------------------
# The operator
# --------------------------------------------------------------------------

def _tag_redraw(context):
    screen = getattr(context, "screen", None)
    if screen is None:
        return
    for area in screen.areas:
        if area.type in {"PROPERTIES", "VIEW_3D"}:
            area.tag_redraw()


_SKIP = {"SKIP_SAVE"}
# Operator property -> BakeRequest field (value conversion in _apply_overrides).
OVERRIDES = (
    "mode", "per_light", "resolution", "texel_density", "uv_map", "quality",
    "epsilon", "nu", "mu", "seed", "margin", "backend", "output_dir",
    "file_format", "half_float", "overwrite", "write_images", "camera", "stats_path",
)


class PENUMBRA_OT_bake(bpy.types.Operator):
    """Bake soft shadows from the scene's lights (area, point, spot, sun) and glowing meshes into lightmaps"""

    bl_idname = "penumbra.bake"
    bl_label = "Bake Penumbra"
    bl_options = {"REGISTER", "UNDO"}

    # Optional overrides of the scene settings (for scripts). Only those set
    # in the call are used; SKIP_SAVE so a value is never remembered for the
    # next press of the button.
    objects: CollectionProperty(type=bpy.types.OperatorFileListElement, name="Objects", options={"SKIP_SAVE"},
                                description="Receiver objects, e.g. objects=[{'name': 'Floor'}]")
    lights: CollectionProperty(type=bpy.types.OperatorFileListElement, name="Lights", options={"SKIP_SAVE"},
                               description="Lights to bake, e.g. lights=[{'name': 'Area'}]")
    mode: EnumProperty(name="Bake", items=enums.MODE_ITEMS, options=_SKIP, description="What the lightmap stores")
    per_light: BoolProperty(name="One Map per Light", options=_SKIP, description="A separate shadow map per light")
    resolution: IntProperty(name="Resolution", default=DEFAULT_RESOLUTION, min=1, max=MAX_RESOLUTION, options=_SKIP,
                            description="Lightmap width and height in texels")
    texel_density: FloatProperty(name="Texels per Metre", default=0.0, min=0.0, options=_SKIP,
                                 description="Size lightmaps by surface area (0 = use Resolution)")
    uv_map: StringProperty(name="UV Map", options=_SKIP, description="UV map to bake into")
    quality: EnumProperty(name="Quality", items=enums.QUALITY_ITEMS, default=enums.DEFAULT_QUALITY.upper(),
                          options=_SKIP, description="Tolerance preset")
    epsilon: FloatProperty(name="\u03b5", default=DEFAULT_TOLERANCES.epsilon, min=0.001, max=0.999, options=_SKIP,
                           description="Edge tolerance")
    nu: FloatProperty(name="\u03bd", default=DEFAULT_TOLERANCES.nu, min=0.001, max=0.999, options=_SKIP,
                      description="Gap tolerance")
    mu: FloatProperty(name="\u03bc", default=DEFAULT_TOLERANCES.mu, min=0.001, max=0.999, options=_SKIP,
                      description="Minimum tolerance")
    seed: IntProperty(name="Seed", default=0, min=0, options=_SKIP, description="Random seed")
    margin: IntProperty(name="Margin", default=DEFAULT_MARGIN, min=0, max=MAX_MARGIN, options=_SKIP,
                        description="Dilation margin in texels")
    backend: EnumProperty(name="Ray Tracer", items=enums.BACKEND_ITEMS, default=enums.BACKENDS[0], options=_SKIP,
                          description="Visibility backend")
    output_dir: StringProperty(name="Output Folder", subtype="DIR_PATH", options=_SKIP,
                               description="Folder for the lightmap files (empty = no files)")
    file_format: EnumProperty(name="File Format", items=enums.FORMAT_ITEMS, default="EXR", options=_SKIP,
                              description="File type")
    half_float: BoolProperty(name="Half Float", options=_SKIP, description="Half-precision EXR")
    overwrite: BoolProperty(name="Overwrite", options=_SKIP, description="Replace existing files")
    write_images: BoolProperty(name="Images", default=True, options=_SKIP,
                               description="Create or update Blender images with the result")
    camera: BoolProperty(name="Camera Pass", options=_SKIP, description="Bake the camera pass")
    stats_path: StringProperty(name="Stats File", subtype="FILE_PATH", options=_SKIP,
                               description="Where to write the bake statistics (JSON)")

    _driver = None
    _timer = None

    @classmethod
    def poll(cls, context):
        if context.scene is None or not hasattr(context.scene, "penumbra"):
            cls.poll_message_set("No scene")
            return False
        running = modal_driver.running_driver()
        if running is not None and running.running:
            cls.poll_message_set("A Penumbra bake is already running")
            return False
        # In the UI the button is greyed out with the first pre-bake error;
        # from scripts (no area) the call may carry overrides, so the job's
        # own validation decides.
        if getattr(context, "area", None) is not None:
            errors = [m for sev, m in cached_precheck(context) if sev == "ERROR"]
            if errors:
                cls.poll_message_set(errors[0])
                return False
        return True

    # -- request -----------------------------------------------------------
    def build_request(self, context) -> BakeRequest:
        req = request_from_scene(context.scene, context)
        props = self.properties
        changes = {}
        for name in OVERRIDES:
            if not props.is_property_set(name):
                continue
            value = getattr(self, name)
            if name in ("quality", "file_format"):
                value = value.lower()
            elif name == "output_dir":
                value = resolve_output_dir(value)
            elif name == "stats_path":
                value = bpy.path.abspath(value) if value else ""
            changes[name] = value
        if "quality" in changes and not any(props.is_property_set(n) for n in ("epsilon", "nu", "mu")):
            # A preset named in the call wins over the scene's tolerances.
            changes.update(epsilon=None, nu=None, mu=None)
        if props.is_property_set("resolution") and not props.is_property_set("texel_density"):
            changes["texel_density"] = 0.0
        if props.is_property_set("objects"):
            changes["objects"] = [e.name for e in self.objects]
        if props.is_property_set("lights"):
            changes["lights"] = [e.name for e in self.lights]
        return dataclasses.replace(req, **changes)

    def _report_outcome(self, outcome):
        self.report({"INFO"}, "Penumbra bake done: " + outcome_summary(outcome))
        for w in getattr(outcome, "warnings", []) or []:
            self.report({"WARNING"}, f"Penumbra: {w}")

    def _run_to_end(self, make_driver):
        """Bake at once (no event loop): the operator's result."""
        try:
            driver = make_driver()
            modal_driver.set_running(driver)
            outcome = driver.run()
        except BakeError as exc:
            self.report({"ERROR"}, f"Penumbra: {exc}")
            return {"CANCELLED"}
        finally:
            modal_driver.set_running(None)
        self._report_outcome(outcome)
        return {"FINISHED"}

    # -- script path -------------------------------------------------------
    def execute(self, context):
        return self._run_to_end(lambda: ModalBakeDriver(context, self.build_request(context), budget=3600.0))

    # -- interactive path --------------------------------------------------
    def invoke(self, context, event):
        try:
            self._driver = ModalBakeDriver(context, self.build_request(context))
        except BakeError as exc:
            self.report({"ERROR"}, f"Penumbra: {exc}")
            return {"CANCELLED"}
        if context.window is None or bpy.app.background:  # no event loop: bake now
            return self._run_to_end(lambda: self._driver)
        modal_driver.set_running(self._driver)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)
        self._status(context)
        return {"RUNNING_MODAL"}

    def _status(self, context):
        ws = getattr(context, "workspace", None)
        if ws is not None:
            ws.status_text_set(self._driver.status_line())
        context.window_manager.progress_update(int(1000 * self._driver.progress))
        _tag_redraw(context)

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        ws = getattr(context, "workspace", None)
        if ws is not None:
            ws.status_text_set(None)
        modal_driver.set_running(None)
        _tag_redraw(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._driver.cancel()
            self._cleanup(context)
            self.report({"WARNING"}, "Penumbra bake cancelled: nothing was written")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            finished = self._driver.tick()
        except BakeError as exc:
            self._cleanup(context)
            self.report({"ERROR"}, f"Penumbra: {exc}")
            return {"CANCELLED"}
        except Exception:
            self._cleanup(context)
            raise
        if not finished:
            self._status(context)
            return {"RUNNING_MODAL"}
        self._cleanup(context)
        self._report_outcome(self._driver.outcome)
        return {"FINISHED"}

    def cancel(self, context):
        # Blender calls this when the window closes or a file loads mid-bake.
        if self._driver is not None:
            self._driver.cancel()
        self._cleanup(context)


classes = (PENUMBRA_OT_bake,)
