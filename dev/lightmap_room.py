"""A small room whose receivers have no lightmap UVs: the scene the
lightmapping tests and the README's render use.

A floor and two walls, a table, four chairs that are linked duplicates
(one mesh), a sphere on the table, one rectangular area light under the
ceiling, a camera. No receiver has a ``Lightmap`` UV map; the chairs' mesh
has no material slot at all (the hookup must create one); the others share
two materials. Build it with ``build_room()`` in an empty file, or save it:

    .venv/bin/python dev/lightmap_room.py OUT.blend
"""
from __future__ import annotations

import math
import sys

RECEIVERS = ("Floor", "Wall Back", "Wall Left", "Table", "Chair 1", "Chair 2", "Chair 3", "Chair 4", "Ball")
CHAIRS = ("Chair 1", "Chair 2", "Chair 3", "Chair 4")


def _material(name, colour):
    import bpy

    from ..pipeline import blender_compat

    mat = bpy.data.materials.new(name)
    blender_compat.ensure_material_nodes(mat)
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    return mat


def _box(name, size, location, mesh=None):
    """A box object (a new cube mesh, or ``mesh`` shared), without UV maps."""
    import bpy

    import bmesh

    if mesh is None:
        mesh = bpy.data.meshes.new(name)
        bm = bmesh.new()
        bmesh.ops.create_cube(bm, size=1.0)
        bmesh.ops.scale(bm, vec=size, verts=bm.verts)
        bm.to_mesh(mesh)
        bm.free()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _plane(name, size, location, rotation=(0.0, 0.0, 0.0)):
    import bpy

    import bmesh

    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=0.5)
    bmesh.ops.scale(bm, vec=(size[0], size[1], 1.0), verts=bm.verts)
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new(name, mesh)
    obj.location, obj.rotation_euler = location, rotation
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _chair_mesh():
    """A seat and a back as one mesh (two boxes), no material slot."""
    import bpy

    import bmesh

    mesh = bpy.data.meshes.new("Chair")
    bm = bmesh.new()
    seat = bmesh.ops.create_cube(bm, size=1.0)["verts"]
    bmesh.ops.scale(bm, vec=(0.45, 0.45, 0.06), verts=seat)
    bmesh.ops.translate(bm, vec=(0.0, 0.0, 0.45), verts=seat)
    back = bmesh.ops.create_cube(bm, size=1.0)["verts"]
    bmesh.ops.scale(bm, vec=(0.45, 0.05, 0.5), verts=back)
    bmesh.ops.translate(bm, vec=(0.0, 0.2, 0.73), verts=back)
    for leg_x in (-0.19, 0.19):
        for leg_y in (-0.19, 0.19):
            leg = bmesh.ops.create_cube(bm, size=1.0)["verts"]
            bmesh.ops.scale(bm, vec=(0.05, 0.05, 0.42), verts=leg)
            bmesh.ops.translate(bm, vec=(leg_x, leg_y, 0.21), verts=leg)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def build_room():
    """Build the room in the current (empty) file; returns the scene."""
    import bpy

    import bmesh

    scene = bpy.context.scene
    grey = _material("Plaster", (0.8, 0.8, 0.78))
    wood = _material("Wood", (0.55, 0.35, 0.2))
    floor = _plane("Floor", (4.0, 4.0), (0.0, 0.0, 0.0))
    back = _plane("Wall Back", (4.0, 2.5), (0.0, 2.0, 1.25), (math.radians(90), 0.0, 0.0))
    left = _plane("Wall Left", (4.0, 2.5), (-2.0, 0.0, 1.25), (math.radians(90), 0.0, math.radians(90)))
    for o in (floor, back, left):
        o.data.materials.append(grey)
    table = _box("Table", (1.2, 0.8, 0.05), (0.0, 0.0, 0.75))
    table.data.materials.append(wood)
    chair = _chair_mesh()
    places = [(0.0, 0.75, 0.0), (0.0, -0.75, 180.0), (0.85, 0.0, 90.0), (-0.85, 0.0, -90.0)]
    for name, (x, y, rz) in zip(CHAIRS, places):
        o = bpy.data.objects.new(name, chair)
        o.location, o.rotation_euler = (x, y, 0.0), (0.0, 0.0, math.radians(rz))
        scene.collection.objects.link(o)
    ball_mesh = bpy.data.meshes.new("Ball")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=0.15)
    for f in bm.faces:
        f.smooth = True
    bm.to_mesh(ball_mesh)
    bm.free()
    ball = bpy.data.objects.new("Ball", ball_mesh)
    ball.location = (0.25, -0.1, 0.925)
    ball.data.materials.append(wood)
    scene.collection.objects.link(ball)

    light_data = bpy.data.lights.new("Lamp", "AREA")
    light_data.shape = "RECTANGLE"
    light_data.size, light_data.size_y = 1.0, 0.6
    light_data.energy = 250.0
    lamp = bpy.data.objects.new("Lamp", light_data)
    lamp.location = (0.6, -0.4, 2.4)
    scene.collection.objects.link(lamp)

    cam_data = bpy.data.cameras.new("Camera")
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (3.3, -3.3, 2.3)
    cam.rotation_euler = (math.radians(65), 0.0, math.radians(45))
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene


def main(argv) -> int:
    import bpy

    if len(argv) != 1:
        print("usage: lightmap_room.py OUT.blend", file=sys.stderr)
        return 2
    bpy.ops.wm.read_factory_settings(use_empty=True)
    build_room()
    bpy.ops.wm.save_as_mainfile(filepath=argv[0])
    return 0


if __name__ == "__main__":
    import pathlib

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tools"))
    from package_loader import load_package

    load_package()
    from penumbra.dev.lightmap_room import main as _main  # the package's copy (relative imports)

    sys.exit(_main(sys.argv[1:]))
