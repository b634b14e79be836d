"""The panel's pre-bake checks: the bake's own validation, run cheaply.

``precheck`` calls the functions of ``validation.py`` that the jobs call,
on data read without evaluating the scene (object and mesh data, no
depsgraph), so the panel can run it while drawing and what it reports is
what the bake refuses. It writes nothing.
"""
from __future__ import annotations

import numpy as np

from ..core.points import raster
from . import gather, validation
from .request import BakeRequest, complete
from .validation import BakeError

_OVERLAP_RES = 96  # coarse texel grid for the UV-overlap estimate
_OVERLAP_MAX_TRIANGLES = 200_000  # above: no estimate while drawing (the bake still warns)
_precheck_cache: dict = {}  # (object, UV map, grid, digest of triangles and UVs) -> overlap fraction
_PRECHECK_CACHE_SIZE = 64


def _has_active_modifiers(obj) -> bool:
    return any(m.show_viewport for m in getattr(obj, "modifiers", ()))


def _mesh_world_triangles(obj, polygons: bool = True):
    """World-space vertex positions (V,3), loop triangles' vertex (T,3) and
    corner (T,3) indices and polygon index (T,) of ``obj``'s own mesh data
    (read in Blender's native float32/int32, the fast ``foreach_get``)."""
    mesh = obj.data
    nv = len(mesh.vertices)
    co = np.empty(nv * 3, dtype=np.float32)
    position = mesh.attributes.get("position")
    if position is not None:
        position.data.foreach_get("vector", co)
    else:
        mesh.vertices.foreach_get("co", co)
    tris = mesh.loop_triangles
    if len(tris) == 0 and len(mesh.polygons):
        mesh.calc_loop_triangles()
        tris = mesh.loop_triangles
    nt = len(tris)
    tl = np.empty(nt * 3, dtype=np.int32)
    tris.foreach_get("loops", tl)
    corner_vert = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    tv = corner_vert[tl]  # faster than loop_triangles' derived "vertices"
    tp = np.empty(nt if polygons else 0, dtype=np.int32)
    if polygons:
        mesh.loop_triangle_polygons.foreach_get("value", tp)  # every supported Blender has it
    m = np.array(obj.matrix_world, dtype=np.float64).reshape(4, 4)
    with np.errstate(invalid="ignore", over="ignore"):
        co_w = co.reshape(nv, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    return co_w, tv.reshape(nt, 3), tl.reshape(nt, 3), tp


def _triangle_area2(p) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        return np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def _light_problems(obj, label, memo):
    """(usable, [(severity, message)]) for one light candidate, the way
    ``gather.gather_lights`` decides (zero area or emission: skipped)."""
    import math as _m

    from . import blender_compat

    kind = gather.light_kind(obj, memo)
    if kind is None:
        if obj.type == "LIGHT":
            return False, [("WARNING", f"light {label!r}: {obj.data.type.lower()} lights are not supported; ignored")]
        if obj.type in gather.MESH_LIKE and any(gather.has_emitter(s.material) for s in obj.material_slots):
            return False, [("WARNING", f"light {label!r}: emissive material with zero strength; it is skipped")]
        return False, []
    if kind in ("point", "spot", "sun"):  # soft lights (pipeline/lamps.py)
        if not np.all(np.isfinite(np.array(obj.matrix_world, dtype=np.float64))):
            return False, [("ERROR", f"light {label!r}: its transform has NaN or infinite values")]
        if not np.any(blender_compat.light_colour(obj.data) * float(obj.data.energy) > 0.0):
            return False, [("WARNING", f"light {label!r} has zero emission (power or colour is 0); it is skipped")]
        return True, []
    if kind == "area":
        light = obj.data
        a = float(light.size)
        b = float(light.size_y) if light.shape in ("RECTANGLE", "ELLIPSE") else a
        m = np.array(obj.matrix_world, dtype=np.float64).reshape(4, 4)
        area = a * b * float(np.linalg.norm(np.cross(m[:3, 0], m[:3, 1])))
        if not (area > 0.0 and _m.isfinite(area)):
            return False, [("WARNING", f"light {label!r} has zero area (size {a:g} x {b:g} with its scale); "
                                       "it is skipped")]
        colour = blender_compat.light_colour(light)
        if not np.any(colour * float(light.energy) > 0.0):
            return False, [("WARNING", f"light {label!r} has zero emission (power or colour is 0); it is skipped")]
        return True, []
    if obj.type != "MESH" or _has_active_modifiers(obj):
        return True, []  # geometry known only after evaluation: trust it
    emission = []
    for slot in obj.material_slots:
        key = gather.material_key(slot.material)
        if key not in memo:
            memo[key] = gather.material_emission(slot.material)
        emission.append(memo[key])
    co_w, tv, _tl, tp = _mesh_world_triangles(obj)
    if len(tv) == 0:
        return False, [("WARNING", f"light {label!r}: emissive mesh has no faces; it is skipped")]
    mat_idx = np.empty(len(obj.data.polygons), dtype=np.int64)
    obj.data.polygons.foreach_get("material_index", mat_idx)
    emits = np.any(np.array(emission)[np.clip(mat_idx, 0, len(emission) - 1)] > 0.0, axis=1)[tp]
    area2 = _triangle_area2(co_w[tv[emits]])
    s = gather.scene_scale(co_w)
    if not np.any(area2 > 1e-12 * s * s):
        return False, [("WARNING", f"light {label!r}: its emissive faces have zero area; it is skipped")]
    return True, []


def _light_candidates(scene, view_layer):
    """(object, instancer name or None) for what the depsgraph would offer
    as lights: visible, render-enabled scene objects and the contents of
    visible collection instances (one level)."""
    for obj in scene.objects:
        if obj.hide_render or not obj.visible_get(view_layer=view_layer):
            continue
        yield obj, None
        coll = obj.instance_collection if obj.instance_type == "COLLECTION" else None
        if coll is not None:
            for sub in coll.all_objects:
                if not sub.hide_render:
                    yield sub, obj.name


def _receiver_geometry_problems(obj, layer, request: BakeRequest) -> list:
    """NaN, zero-area, out-of-range and overlapping-UV checks on ``obj``'s
    own mesh. The overlap estimate (the one rasterising step) is cached by a
    digest of the UVs and triangles, so moving an object does not redo it."""
    co_w, tv, tl, _tp = _mesh_world_triangles(obj, polygons=False)
    nl = len(layer.uv)
    uv = np.empty(nl * 2, dtype=np.float32)
    layer.uv.foreach_get("vector", uv)
    uv = uv.reshape(nl, 2).astype(np.float64)
    name = obj.name
    if len(tv) == 0:
        return [("ERROR", f"receiver {name!r} has no faces")]
    tuv = uv[tl]
    positions = co_w[tv]
    out, degenerate = validation.triangle_problems(name, positions, tuv, gather.scene_scale(positions))
    if out and not degenerate.any():
        return out  # non-finite data: nothing more can be judged
    uv_errors = validation.uv_problems(name, layer.name, tuv)
    if uv_errors or len(tl) > _OVERLAP_MAX_TRIANGLES:
        return out + uv_errors
    res = _OVERLAP_RES
    if not request.texel_density and isinstance(request.resolution, (int, np.integer)) and request.resolution >= 1:
        res = min(res, int(request.resolution))
    key = (obj.name, layer.name, res, hash(tl.tobytes()), hash(uv.tobytes()))
    overlap = _precheck_cache.get(key)
    if overlap is None:
        overlap = raster.uv_overlap_fraction(tuv, (res, res))
        if len(_precheck_cache) >= _PRECHECK_CACHE_SIZE:
            _precheck_cache.clear()
        _precheck_cache[key] = overlap
    return out + validation.uv_problems(name, layer.name, tuv, overlap)


def precheck(scene, request: BakeRequest) -> list:
    """Cheap checks for the panel, before the user clicks Bake.

    Returns [(severity, message)] with severity "ERROR" (the bake cannot run)
    or "WARNING". It reads only object and mesh data (no rasterising beyond a
    coarse UV-overlap estimate, cached), writes nothing, and so panels can
    call it while drawing. It covers every bad input the jobs refuse, with
    the jobs' own checks: bad request values, an unsaved file with a relative
    output folder, a missing, non-folder or non-writable output folder, no
    usable light (zero-area and zero-emission lights are reported and
    skipped), non-mesh or missing receivers, no UV map, UVs outside [0, 1],
    NaN and zero-area triangles; warnings for hidden receivers and
    overlapping UVs. Receivers and mesh lights with active modifiers get only
    the checks that need no evaluated geometry.
    """
    import bpy

    request = complete(request)
    problems = []
    try:
        validation.validate_request(request)
    except BakeError as exc:
        problems.append(("ERROR", str(exc)))
    output_dir = validation.resolve_output_dir(request.output_dir)
    if output_dir:
        msg = validation.output_folder_problem(output_dir, request.create_output_dir, probe_write=False)
        if msg:
            problems.append(("ERROR", msg))

    current = bpy.context.scene == scene and bpy.context.view_layer
    view_layer = bpy.context.view_layer if current else scene.view_layers[0]
    include = set(request.lights) if request.lights else None
    usable, matched, light_notes, memo = [], set(), [], {}
    for obj, parent in _light_candidates(scene, view_layer):
        if include is not None and obj.name not in include and parent not in include:
            continue
        ok, notes = _light_problems(obj, obj.name, memo)
        light_notes.extend(notes)
        if ok:
            usable.append(obj.name)
            matched.update(n for n in (obj.name, parent) if n)
    problems.extend(n for n in light_notes if "not supported" not in n[1] or not usable)
    problems.extend(validation.light_problems(usable, request.lights, [], request.mode, matched))

    if request.camera:  # the camera pass shades what the camera sees: no receivers or UVs
        if scene.camera is None:
            problems.append(("ERROR", "no active camera: set the scene's camera for the camera pass"))
        return problems
    objs, receiver_problems = validation.receiver_problems(scene, request, view_layer)
    problems.extend(receiver_problems)
    for obj in objs:
        if _has_active_modifiers(obj):
            continue  # its triangles are known only after evaluation; the bake checks them
        uv_layers = obj.data.uv_layers
        if request.unwrap and gather.DEFAULT_UV_MAP not in uv_layers:
            continue  # the bake unwraps it first; its UVs are checked then
        layer = uv_layers[request.uv_map] if request.uv_map else uv_layers.get(gather.default_uv_map(obj.data))
        problems.extend(_receiver_geometry_problems(obj, layer, request))
    return problems
