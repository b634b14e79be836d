"""Make a ``Lightmap`` UV map where a receiver has none, with Blender's own
unwrapping (Smart UV Project, which packs its islands itself).

Why this operator and not ``uv.lightmap_pack``: Lightmap Pack gives every
face (or pair of triangles) its own box, so every edge becomes a UV seam,
each seam a place where the two sides are baked apart; it fills the square
better (measured: 60 % of the unit square on a subdivided Suzanne against
39 %) but at the price of seams everywhere. Smart UV Project keeps faces
within its angle limit together, so the seams are few and follow creases,
and packs the islands with a margin that is an exact fraction of the
square (``margin_method='FRACTION'``), set from the texel size the map will
be baked at, so islands never share a texel and the bake's dilation has
room. A following ``uv.pack_islands`` was measured to gain nothing (the same
coverage on a sphere, a cube and Suzanne, Blender 4.2 and 5.0) and, with
its default concave shapes, to take 8-26 s a mesh in Blender 5.0's
background mode, so it is not run.

xatlas (MIT; pip wheels) was measured against it on the same meshes
(``xatlas.Atlas``, padding 2 texels at 256²): it covers 51 % of the square
on a subdivided Suzanne (Smart UV Project: 39 %, 41 % of its bounding box,
which is what an atlas rectangle takes), 55 % on a UV sphere (Smart UV
Project: 48 %, 71 % of its box) and 90 % on a cube (61 %, 95 % of its box),
at 40 times the time on Suzanne (0.38 s against 0.009 s) and a native
wheel per platform to bundle. Inside the atlas, where a receiver takes its
UV bounding box, it wins only on Suzanne (by a quarter), so it is not used.

What is never touched: the mesh's other UV maps (the new map is made with
``do_init=False`` and only it is active while the operators run), the
active and render UV maps, the object and face/edge/vertex selection, the
active object and the interaction mode; all are restored, also on error.
A mesh shared by several objects (linked duplicates) is unwrapped once:
its objects share the layout and get their own part of an atlas through
a scale and offset (``atlas.py``).

Smart UV Project is not repeatable from run to run (measured: a UV sphere's
equal islands are packed in a different order in one run of two), so a
bake records the layouts it made (``geometry_key`` -> UVs, in the output
folder) and a changed-only bake reuses them for unchanged meshes
(``add_lightmap_uvs``) instead of unwrapping again.
"""
from __future__ import annotations

import math

import numpy as np

LIGHTMAP_UV_NAME = "Lightmap"
# Texels between islands: one on each side for the bake's dilation and
# bilinear filtering, so a texel is never shared by two islands.
ISLAND_GAP_TEXELS = 2.0
SMART_PROJECT_ANGLE = math.radians(66.0)  # Blender's default angle limit


class UnwrapError(Exception):
    """A receiver that cannot be unwrapped, with a one-line message."""


def needs_unwrap(obj) -> bool:
    return obj.type == "MESH" and LIGHTMAP_UV_NAME not in obj.data.uv_layers


def unwrap_margin(resolution: int) -> float:
    """Smart UV Project's island margin (a fraction of the unit square) for a map baked
    at ``resolution`` texels a side."""
    return min(0.25, ISLAND_GAP_TEXELS / max(1, int(resolution)))


def meshes_to_unwrap(objects) -> dict:
    """{mesh: [objects using it]} for the receivers that have no
    ``Lightmap`` map; raises UnwrapError for one that cannot be unwrapped
    (not a mesh, no faces, linked from a library), before anything is
    changed."""
    out = {}
    for obj in objects:
        if obj.type != "MESH":
            raise UnwrapError(f"cannot unwrap {obj.name!r}: it is a {obj.type.lower()}, not a mesh")
        if not needs_unwrap(obj):
            continue
        mesh = obj.data
        if len(mesh.polygons) == 0:
            raise UnwrapError(f"cannot unwrap {obj.name!r}: its mesh {mesh.name!r} has no faces")
        if mesh.library is not None or not getattr(mesh, "is_editable", True):
            raise UnwrapError(f"cannot unwrap {obj.name!r}: its mesh {mesh.name!r} is linked from a library; "
                              "make it local first")
        out.setdefault(mesh, []).append(obj)
    return out


def _flags(mesh, attr):
    """The mesh's vertex, edge and face ``attr`` flags (select or hide)."""
    out = []
    for seq in (mesh.vertices, mesh.edges, mesh.polygons):
        flags = np.zeros(len(seq), dtype=bool)
        seq.foreach_get(attr, flags)
        out.append(flags)
    return out


def _restore_flags(mesh, attr, flags) -> None:
    for seq, f in zip((mesh.vertices, mesh.edges, mesh.polygons), flags):
        seq.foreach_set(attr, f)


def _uv_state(mesh):
    active = mesh.uv_layers.active.name if mesh.uv_layers.active is not None else None
    render = next((l.name for l in mesh.uv_layers if l.active_render), None)
    return active, render


def _restore_uv_state(mesh, state) -> None:
    active, render = state
    layers = mesh.uv_layers
    if active is not None and active in layers:
        layers.active = layers[active]
    if render is not None and render in layers:
        layers[render].active_render = True


def world_area(obj) -> float:
    """Surface area (m²) of the object's own mesh in world space (before
    modifiers: an estimate, for the unwrap margin)."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    tv = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("vertices", tv)
    m = np.array(obj.matrix_world, dtype=np.float64).reshape(4, 4)
    p = (co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3])[tv.reshape(-1, 3)]
    return 0.5 * float(np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def geometry_key(mesh) -> str:
    """A digest of what a mesh's unwrap depends on (vertex positions, face
    corners): equal keys, the same faces to lay out."""
    import hashlib

    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    corners = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    totals = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", totals)
    h = hashlib.sha256()
    for a in (co, corners, totals):
        h.update(a.tobytes())
    return h.hexdigest()


def lightmap_uv_array(mesh) -> np.ndarray:
    """The mesh's ``Lightmap`` UVs, (loops, 2) float32."""
    a = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    mesh.uv_layers[LIGHTMAP_UV_NAME].uv.foreach_get("vector", a)
    return a.reshape(-1, 2)


def add_lightmap_uvs(mesh, uv) -> None:
    """Give ``mesh`` a ``Lightmap`` map with the UVs ``uv`` (loops, 2) (a
    previous unwrap of the same geometry), other maps untouched."""
    state = _uv_state(mesh)
    layer = mesh.uv_layers.new(name=LIGHTMAP_UV_NAME, do_init=False)
    if layer is None:
        raise UnwrapError(f"cannot add a {LIGHTMAP_UV_NAME!r} UV map to {mesh.name!r}: "
                          "it has the most UV maps Blender allows")
    layer.uv.foreach_set("vector", np.ascontiguousarray(uv, dtype=np.float32).ravel())
    _restore_uv_state(mesh, state)
    mesh.update()


def remove_lightmaps(meshes) -> None:
    """Take out the ``Lightmap`` maps ``unwrap_lightmaps`` added (a bake
    refused after unwrapping leaves the file as it was)."""
    import bpy

    for name in meshes:
        mesh = bpy.data.meshes.get(name)
        if mesh is not None and LIGHTMAP_UV_NAME in mesh.uv_layers:
            state = _uv_state(mesh)
            mesh.uv_layers.remove(mesh.uv_layers[LIGHTMAP_UV_NAME])
            _restore_uv_state(mesh, state)


def unwrap_lightmaps(view_layer, objects, resolution_of=None) -> list:
    """Give every mesh among ``objects`` that has no ``Lightmap`` UV map one,
    unwrapped and packed into the unit square by Smart UV Project.
    ``resolution_of(mesh, objects) -> int``: the texels a side the mesh's
    map will be baked at (the smallest over its objects, so the
    margin holds for each); 1024 when not given. Returns the names of the
    meshes unwrapped. Raises UnwrapError before changing anything when a
    receiver cannot be unwrapped."""
    import bpy

    todo = meshes_to_unwrap(objects)
    if not todo:
        return []
    with bpy.context.temp_override(view_layer=view_layer, scene=_scene_of(view_layer)):
        return _unwrap_all(bpy.context, view_layer, todo, resolution_of)


def _scene_of(view_layer):
    import bpy

    for scene in bpy.data.scenes:
        if any(vl == view_layer for vl in scene.view_layers):
            return scene
    return bpy.context.scene


def _unwrap_all(context, view_layer, todo, resolution_of) -> list:
    import bpy

    prev_active = view_layer.objects.active
    prev_selected = [o for o in view_layer.objects if o.select_get()]
    prev_mode = prev_active.mode if prev_active is not None else "OBJECT"
    if prev_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    done = []
    try:
        for mesh, users in todo.items():
            obj = users[0]
            res = resolution_of(mesh, users) if resolution_of else 1024
            _unwrap_one(context, view_layer, obj, unwrap_margin(res))
            done.append(mesh.name)
    finally:
        if view_layer.objects.active is not None and view_layer.objects.active.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        for o in view_layer.objects:
            o.select_set(o in prev_selected)
        view_layer.objects.active = prev_active
        if prev_mode != "OBJECT" and prev_active is not None:
            bpy.ops.object.mode_set(mode=prev_mode)
    return done


def _unwrap_one(context, view_layer, obj, margin: float) -> None:
    import bpy

    mesh = obj.data
    state = _uv_state(mesh)
    selection = _flags(mesh, "select")
    hide = _flags(mesh, "hide")
    hidden = obj.hide_get(view_layer=view_layer)
    layer = mesh.uv_layers.new(name=LIGHTMAP_UV_NAME, do_init=False)
    if layer is None:  # Blender's limit of 8 UV maps
        raise UnwrapError(f"cannot add a {LIGHTMAP_UV_NAME!r} UV map to {mesh.name!r}: "
                          "it has the most UV maps Blender allows")
    ok = False
    try:
        mesh.uv_layers.active = layer
        # Every face takes part, whatever the user had selected (restored below).
        _restore_flags(mesh, "hide", [np.zeros_like(f) for f in hide])
        _restore_flags(mesh, "select", [np.ones_like(f) for f in selection])
        if hidden:
            obj.hide_set(False, view_layer=view_layer)
        for o in view_layer.objects:
            o.select_set(o == obj)
        view_layer.objects.active = obj
        with context.temp_override(active_object=obj, object=obj, selected_objects=[obj],
                                   selected_editable_objects=[obj]):
            bpy.ops.object.mode_set(mode="EDIT")
            try:
                bpy.ops.mesh.select_all(action="SELECT")
                bpy.ops.uv.smart_project(angle_limit=SMART_PROJECT_ANGLE, island_margin=margin,
                                         margin_method="FRACTION", area_weight=0.0,
                                         correct_aspect=True, scale_to_bounds=False)
            finally:
                bpy.ops.object.mode_set(mode="OBJECT")
        ok = True
    finally:
        if not ok and LIGHTMAP_UV_NAME in mesh.uv_layers:
            mesh.uv_layers.remove(mesh.uv_layers[LIGHTMAP_UV_NAME])
        _restore_uv_state(mesh, state)
        _restore_flags(mesh, "hide", hide)
        _restore_flags(mesh, "select", selection)
        if hidden:
            obj.hide_set(True, view_layer=view_layer)
        mesh.update()
