"""Penumbra's Python API: bake lightmaps and camera passes from a script.

The same ``BakeJob`` as the panel's Bake button and the headless command
runs underneath, so the same settings and seed give the same pixels. By
default nothing is written: you get numpy arrays and statistics back.

Finding the module. Under Blender's extension platform the add-on lives at
``bl_ext.<repository>.penumbra`` (``bl_ext.user_default.penumbra`` when
installed from a file into the default user repository); never hard-code
the repository. This helper finds it wherever it is installed::

    import importlib
    import bpy

    def penumbra_api():
        for name in bpy.context.preferences.addons.keys():
            if name == "penumbra" or name.endswith(".penumbra"):
                return importlib.import_module(name + ".api")
        raise RuntimeError("enable the Penumbra add-on first")

Example (``blender --background scene.blend --python bake.py``)::

    import bpy
    api = penumbra_api()                    # or: from bl_ext.user_default.penumbra import api
    out = api.bake_lightmaps(["Floor"], lights=["AreaLight"],
                             settings=api.BakeSettings(resolution=256, seed=1))
    floor = out.arrays["Floor/shadow"]      # (256, 256, 1) float32, row 0 = v = 0
    print(out.stats["texels"], out.stats["tests_per_texel_mean"])

    # write EXR files and Blender images as well:
    api.bake_lightmaps(["Floor"], write=True, output_dir="/tmp/lightmaps",
                       settings=api.BakeSettings(write_images=True))
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

from .core.settings import DEFAULT_QUALITY
from .pipeline.request import BakeRequest

__all__ = ["BakeSettings", "bake_lightmaps", "bake_camera_pass", "request_for"]


@dataclass
class BakeSettings:
    """Settings of a bake, with defaults that write nothing.

    Field names and meanings are those of ``BakeRequest`` (see
    ``pipeline/request.py``); ``resolution=None`` means the add-on
    preference "Default Resolution" (512 unless changed)."""

    mode: str = "shadow"
    per_light: bool = False
    resolution: int | None = None
    resolutions: dict = dataclasses.field(default_factory=dict)
    texel_density: float = 0.0
    uv_map: str = ""
    quality: str = DEFAULT_QUALITY  # one of core.settings.QUALITY_PRESETS
    epsilon: float | None = None
    nu: float | None = None
    mu: float | None = None
    seed: int = 0
    light_threshold: float = 0.0  # skip lights below this fraction of a texel's strongest light
    margin: int = 16
    disk_sides: int = 16
    backend: str | None = None  # None = the add-on preference
    output_dir: str | None = None
    file_format: str = "exr"
    half_float: bool = False
    png_bit_depth: int = 16
    overwrite: bool = False
    write_images: bool = False
    stats_path: str = ""
    chunk_points: int | None = None  # None = the add-on preference
    workers: int | None = None  # worker processes (Embree): None = the add-on preference, 0 = one per core, 1 = none


def _names(items) -> list:
    if items is None:
        return None
    if isinstance(items, str) or hasattr(items, "name") and not isinstance(items, (list, tuple, set)):
        items = [items]
    out = []
    for it in items:
        name = it if isinstance(it, str) else getattr(it, "name", None)
        if not isinstance(name, str):
            raise ValueError(f"expected an object or an object name, got {it!r}")
        out.append(name)
    return out


def request_for(objects, lights=None, settings: BakeSettings | None = None, write: bool = False,
                output_dir: str | None = None, camera: bool = False, preferences=None) -> BakeRequest:
    """The BakeRequest the API call describes (no bpy needed when
    ``preferences`` is given)."""
    s = settings if settings is not None else BakeSettings()
    if preferences is None:
        from .ui.preferences import get_preferences

        preferences = get_preferences()
    out_dir = output_dir if output_dir is not None else s.output_dir
    if write and not out_dir:
        raise ValueError("write=True needs an output_dir (argument or BakeSettings.output_dir)")
    values = {f.name: getattr(s, f.name) for f in dataclasses.fields(BakeSettings)}
    values["resolution"] = int(preferences.default_resolution) if s.resolution is None else s.resolution
    values["backend"] = preferences.backend if s.backend is None else s.backend
    values["chunk_points"] = int(preferences.chunk_points) if s.chunk_points is None else s.chunk_points
    values["workers"] = int(getattr(preferences, "workers", 0)) if s.workers is None else s.workers
    # "//" paths stay relative to the .blend (BakeJob resolves them); the
    # folder is made when the bake ends, as the command line does.
    values["output_dir"] = os.path.expanduser(out_dir) if (write and out_dir) else ""
    if not write:
        values["stats_path"] = ""
    return BakeRequest(objects=_names(objects) or [], lights=_names(lights), camera=camera,
                       create_output_dir=bool(write), **values)


def _run(request, scene, progress):
    import bpy

    from .ui.bake_operator import ModalBakeDriver

    scene = bpy.context.scene if scene is None else (bpy.data.scenes[scene] if isinstance(scene, str) else scene)
    return ModalBakeDriver(scene, request, budget=0.5).run(progress=progress)


def bake_lightmaps(objects, lights=None, settings: BakeSettings | None = None, scene=None,
                   write: bool = False, output_dir: str | None = None, progress=None):
    """Bake the lightmaps of ``objects`` (bpy objects or names).

    ``lights``: objects or names (None = every area light and emissive mesh).
    ``write=True`` writes files (and stats) to ``output_dir``; Blender images
    are made only with ``settings.write_images``. ``progress(driver)`` is
    called between steps (``driver.progress`` 0..1, ``driver.eta_seconds``).
    Returns the BakeOutcome: ``arrays`` {receiver or pass: (h, w, C) float32,
    bottom-up}, ``stats``, ``files``, ``images``, ``warnings``. Raises
    BakeError (from ``pipeline.lightmap_job``) with a one-line reason."""
    return _run(request_for(objects, lights, settings, write, output_dir), scene, progress)


def bake_camera_pass(objects=None, lights=None, settings: BakeSettings | None = None, scene=None,
                     write: bool = False, output_dir: str | None = None, progress=None):
    """Bake the camera pass (the shadows as seen from the scene camera).

    ``objects`` None = every mesh object in the scene. Otherwise as
    ``bake_lightmaps``."""
    if objects is None:
        import bpy

        sc = bpy.context.scene if scene is None else (bpy.data.scenes[scene] if isinstance(scene, str) else scene)
        objects = sorted(o.name for o in sc.objects if o.type == "MESH")
    return _run(request_for(objects, lights, settings, write, output_dir, camera=True), scene, progress)
