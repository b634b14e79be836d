"""A room built the way a user builds one in Blender (the room benchmark's scene).

``build_room()`` clears the current bpy scene and builds, with Blender's own
operators and default settings (nothing tuned for Penumbra):

- receivers, each with a new UV map ``Lightmap`` unwrapped in Edit Mode
  (the default ``UVMap`` is kept, as a user's would be): ``Floor`` (6 x 6 m
  plane, Smart UV Project), ``Wall`` (a plane rotated upright with an
  unapplied scale, 6 x 3 m, Smart UV Project) and ``TableTop`` (a scaled
  cube, 1.4 x 0.9 x 0.04 m, Lightmap Pack);
- lights: ``RectLight`` (2 x 1 m rectangle area light), ``DiskLight`` (0.8 m
  disk area light, tilted) and ``Screen`` (a plane with an Emission shader,
  default visibility settings, so it casts shadows as in Cycles) standing on
  a ``Cabinet``;
- occluders: four table legs resting on the floor and touching the top, a
  ``Torus`` lying on the table, ``Suzanne`` with a Subdivision Surface
  modifier (level 2, not applied) sitting on the table, and 24 stools
  (``Stool.000`` ...), linked duplicates of one mesh (seat and four legs)
  standing on the floor.

Import it after ``bpy`` (``bench/_common.py`` does). The room benchmark
(``bench/room.py``) keys its cached Cycles references by a hash of this
file, so any change here invalidates them.
"""
from __future__ import annotations

import math

RECEIVERS = ("Floor", "Wall", "TableTop")
LIGHTS = ("RectLight", "DiskLight", "Screen")
UV_MAP = "Lightmap"
TABLE = dict(x=0.6, y=1.0, top=0.77, half=(0.7, 0.45), thickness=0.04)


def _active():
    import bpy

    return bpy.context.view_layer.objects.active


def _material(name, colour=(0.8, 0.8, 0.8)):
    import bpy

    from penumbra.pipeline.blender_compat import ensure_material_nodes

    mat = bpy.data.materials.new(name)
    bsdf = ensure_material_nodes(mat).nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    return mat


def _emission(name, strength):
    import bpy

    from penumbra.pipeline.blender_compat import ensure_material_nodes

    mat = bpy.data.materials.new(name)
    nt = ensure_material_nodes(mat)
    for node in list(nt.nodes):
        if node.type != "OUTPUT_MATERIAL":
            nt.nodes.remove(node)
    out = next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL")
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = strength
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def _unwrap(ob, method):
    """Add a ``Lightmap`` UV map and unwrap it in Edit Mode, as in the UI."""
    import bpy

    layer = ob.data.uv_layers.new(name=UV_MAP)
    ob.data.uv_layers.active = layer
    bpy.ops.object.select_all(action="DESELECT")
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    if method == "smart":
        bpy.ops.uv.smart_project(island_margin=0.02)
    else:
        bpy.ops.uv.lightmap_pack(PREF_CONTEXT="ALL_FACES", PREF_MARGIN_DIV=0.2)
    bpy.ops.object.mode_set(mode="OBJECT")


def _cube(name, location, half, material):
    import bpy

    bpy.ops.mesh.primitive_cube_add(size=2.0, location=location, scale=half)
    ob = _active()
    ob.name = name
    ob.data.materials.append(material)
    return ob


def _stool_mesh(material):
    """One mesh: a 0.4 m seat 0.45 m up on four legs standing at z = 0."""
    import bpy

    import bmesh

    bm = bmesh.new()
    parts = [((0.0, 0.0, 0.43), (0.2, 0.2, 0.02))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(((sx * 0.16, sy * 0.16, 0.205), (0.015, 0.015, 0.205)))
    for (cx, cy, cz), (hx, hy, hz) in parts:
        geom = bmesh.ops.create_cube(bm, size=1.0)
        vs = geom["verts"]
        bmesh.ops.scale(bm, vec=(2 * hx, 2 * hy, 2 * hz), verts=vs)
        bmesh.ops.translate(bm, vec=(cx, cy, cz), verts=vs)
    me = bpy.data.meshes.new("Stool")
    bm.to_mesh(me)
    bm.free()
    me.materials.append(material)
    return me


def _rest_on(ob, z):
    """Move ``ob`` up or down so its evaluated mesh's lowest point is at ``z``."""
    import bpy

    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    me = ev.to_mesh()
    low = min((ev.matrix_world @ v.co).z for v in me.vertices)
    ev.to_mesh_clear()
    ob.location.z += z - low


def build_room():
    """Build the room in the current (emptied) scene; returns the receiver names."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    white = _material("Plaster", (0.8, 0.8, 0.8))
    wood = _material("Wood", (0.5, 0.35, 0.2))
    grey = _material("Grey", (0.5, 0.5, 0.55))

    bpy.ops.mesh.primitive_plane_add(size=6.0, location=(0.0, 0.0, 0.0))
    floor = _active()
    floor.name = "Floor"
    floor.data.materials.append(_material("FloorMat", (0.6, 0.6, 0.6)))
    _unwrap(floor, "smart")

    bpy.ops.mesh.primitive_plane_add(size=6.0, location=(0.0, 3.0, 1.5), rotation=(math.radians(90), 0.0, 0.0))
    wall = _active()
    wall.scale = (1.0, 0.5, 1.0)  # scaled in Object Mode, not applied
    wall.name = "Wall"
    wall.data.materials.append(white)
    _unwrap(wall, "smart")

    t = TABLE
    top = _cube("TableTop", (t["x"], t["y"], t["top"] - t["thickness"] / 2),
                (t["half"][0], t["half"][1], t["thickness"] / 2), wood)
    _unwrap(top, "lightmap")
    leg_h = t["top"] - t["thickness"]
    for i, (sx, sy) in enumerate(((-1, -1), (1, -1), (-1, 1), (1, 1))):
        _cube(f"TableLeg.{i}", (t["x"] + sx * (t["half"][0] - 0.08), t["y"] + sy * (t["half"][1] - 0.08), leg_h / 2),
              (0.025, 0.025, leg_h / 2), wood)

    bpy.ops.mesh.primitive_torus_add(major_radius=0.18, minor_radius=0.05, location=(0.95, 0.85, t["top"] + 0.05))
    torus = _active()
    torus.name = "Torus"
    torus.data.materials.append(grey)

    bpy.ops.mesh.primitive_monkey_add(size=0.5, location=(0.15, 1.15, 1.0))
    monkey = _active()
    monkey.name = "Suzanne"
    monkey.data.materials.append(grey)
    sub = monkey.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = 2
    sub.render_levels = 2
    _rest_on(monkey, t["top"])

    stool = _stool_mesh(wood)
    for j, y in enumerate((-2.6, -1.9, -1.2, -0.5)):
        for i, x in enumerate((-2.0, -1.2, -0.4, 0.4, 1.2, 2.0)):
            ob = bpy.data.objects.new(f"Stool.{6 * j + i:03d}", stool)  # linked duplicate
            ob.location = (x, y, 0.0)
            ob.rotation_euler.z = math.radians(7.0 * (i - j))
            scene.collection.objects.link(ob)

    _cube("Cabinet", (-2.6, 0.5, 0.375), (0.2, 0.7, 0.375), wood)
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(-2.6, 0.5, 0.75 + 0.35),
                                     rotation=(0.0, math.radians(90), 0.0))
    screen = _active()
    screen.scale = (0.7, 1.2, 1.0)
    screen.name = "Screen"
    screen.data.materials.append(_emission("ScreenGlow", 4.0))

    rect = bpy.data.lights.new("RectLight", "AREA")
    rect.shape = "RECTANGLE"
    rect.size, rect.size_y = 2.0, 1.0
    rect.energy = 300.0
    ob = bpy.data.objects.new("RectLight", rect)
    ob.location = (t["x"], t["y"], 2.6)
    scene.collection.objects.link(ob)

    disk = bpy.data.lights.new("DiskLight", "AREA")
    disk.shape = "DISK"
    disk.size = 0.8
    disk.energy = 200.0
    ob = bpy.data.objects.new("DiskLight", disk)
    ob.location = (-1.4, -1.4, 2.5)
    ob.rotation_euler = (math.radians(-15.0), math.radians(-20.0), 0.0)
    scene.collection.objects.link(ob)

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = (0.0, -6.5, 2.6)
    cam.rotation_euler = (math.radians(75.0), 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    bpy.context.view_layer.update()
    return list(RECEIVERS)
