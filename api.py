"""Penumbra's Python API: bake lightmaps and camera passes from a script.

The same job as the panel's Bake button and the headless command
(``pipeline/modal_driver.ModalBakeDriver``) runs underneath, so the same settings and seed give the same pixels. By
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

    # the chunks baked on a Dask cluster (farm/README.md), the same pixels:
    api.bake_lightmaps(["Floor"], settings=api.BakeSettings(dask="tcp://10.0.0.5:8786"))
"""
from __future__ import annotations

import dataclasses
import os

from .pipeline.request import BakeRequest, complete

__all__ = ["BakeSettings", "bake_lightmaps", "bake_camera_pass", "request_for"]

# The settings of an API bake are a BakeRequest (``pipeline/request.py``):
# one type for the API, the panel and the command line. Left unsaid (None),
# ``resolution``, ``backend``, ``chunk_points``, ``workers`` and ``dask`` come
# from the add-on preferences ("Default Resolution": 512 unless changed), and
# ``write_images`` is off: by default an API bake writes nothing. The
# receivers, lights and camera flag are the call's arguments.
BakeSettings = BakeRequest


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
    # "//" paths stay relative to the .blend (the job resolves them); the
    # folder is made when the bake ends, as the command line does.
    request = dataclasses.replace(
        s, objects=_names(objects) or [], lights=_names(lights), camera=camera, create_output_dir=bool(write),
        output_dir=os.path.expanduser(out_dir) if (write and out_dir) else "",
        stats_path=s.stats_path if write else "",
    )
    return complete(request, preferences, write_images=False)


def _run(request, scene, progress):
    import bpy

    from .pipeline.modal_driver import ModalBakeDriver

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
    BakeError (from ``pipeline.validation``) with a one-line reason."""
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
