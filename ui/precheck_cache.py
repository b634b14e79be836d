"""The pre-bake checks of the scene's settings, cached for drawing.

Panels redraw often and the Bake button's ``poll`` runs on every draw, so
``cached_precheck`` recomputes ``pipeline/precheck.precheck`` only after
the scene changed (a depsgraph update or a file load bumps a generation
counter) or the request did.
"""
from __future__ import annotations

import bpy

from ..pipeline.precheck import precheck
from .properties import request_from_scene

_generation = 0
_cache: dict = {"key": None, "result": []}


@bpy.app.handlers.persistent
def _bump_generation(*_args):
    global _generation
    _generation += 1


def cached_precheck(context) -> list:
    """[(severity, message)] for the scene's current settings."""
    scene = context.scene
    if scene is None or not hasattr(scene, "penumbra"):
        return []
    try:
        request = request_from_scene(scene, context)
    except Exception as exc:  # never break drawing
        return [("ERROR", f"Settings cannot be read: {exc}")]
    key = (scene.name, _generation, bpy.data.filepath, repr(request))
    if _cache["key"] == key:
        return _cache["result"]
    try:
        result = list(precheck(scene, request))
    except Exception as exc:
        result = [("ERROR", f"Pre-bake check failed: {exc}")]
    _cache["key"], _cache["result"] = key, result
    return result


def handlers():
    return [bpy.app.handlers.depsgraph_update_post, bpy.app.handlers.load_post]


def add_handlers():
    for h in handlers():
        if _bump_generation not in h:
            h.append(_bump_generation)


def remove_handlers():
    for h in handlers():
        while _bump_generation in h:
            h.remove(_bump_generation)
