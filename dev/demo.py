"""The paper's Fig. 7 test scene, built from scratch in the current bpy scene.

Ouellette & Fiume's Fig. 7: a floor with a sphere, a cone and a box under a
triangular area light, placed so that the penumbrae fall on the floor in
front of the objects. The three occluders are convex meshes (UV sphere,
cone, slightly rotated cube) so the exact convex-polyhedra reference applies
(``fig7_occluder_hulls``). ``light="square"`` swaps the emissive triangle for
a square Blender area light of similar brightness (for benchmarks).

``main`` is the ``./penumbra demo`` entry: build, save, then hand over to the
bake pipeline (``pipeline/lightmap_job.BakeJob``), 512² floor lightmap, EXR, PNG and stats.
"""
from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

from ..pipeline import blender_compat
from .procedural_scenes import fig7_scene

OCCLUDERS = ("Sphere", "Cone", "Box")
DEMO_RESOLUTION = 512


def _clear_scene(bpy):
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    for coll in (bpy.data.meshes, bpy.data.lights, bpy.data.materials, bpy.data.cameras):
        for block in list(coll):
            if block.users == 0:
                coll.remove(block)


def _material(bpy, name, colour=(0.8, 0.8, 0.8)):
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    bsdf = blender_compat.ensure_material_nodes(mat).nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    return mat


def _emission_material(bpy, name, strength):
    mat = bpy.data.materials.new(name)
    nt = blender_compat.ensure_material_nodes(mat)
    for node in list(nt.nodes):
        if node.type != "OUTPUT_MATERIAL":
            nt.nodes.remove(node)
    out = next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL")
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    em.inputs["Strength"].default_value = strength
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def _link(bpy, name, mesh):
    ob = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _floor(bpy, size):
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=8, y_segments=8, size=size / 2)
    uv = bm.loops.layers.uv.new("Lightmap")
    half = size / 2
    for face in bm.faces:
        for loop in face.loops:
            x, y, _ = loop.vert.co
            # The lightmap covers [0,1]^2 exactly: u = x, v = y rescaled.
            loop[uv].uv = ((x + half) / size, (y + half) / size)
    me = bpy.data.meshes.new("Floor")
    bm.to_mesh(me)
    bm.free()
    me.materials.append(_material(bpy, "FloorMat"))
    return _link(bpy, "Floor", me)


def _mesh_object(bpy, name, vertices, triangles, material):
    me = bpy.data.meshes.new(name)
    me.from_pydata(vertices.tolist(), [], triangles.tolist())
    me.validate()
    me.materials.append(material)
    return _link(bpy, name, me)


def build_fig7_scene(light: str = "triangle", resting: bool = False, light_shadow: bool = True) -> None:
    """Replace the current scene's objects by the Fig. 7 scene of
    ``dev/procedural_scenes.fig7_scene`` (the same geometry the core tests
    and benchmarks use): "Floor" (4 × 4 m at z = 0, UV map "Lightmap" over
    [0, 1]²), "Sphere", "Cone", "Box", a camera above and in front, and
    "TriangleLight" (an emissive triangle whose Emission strength is the
    scene's radiance) or, for ``light="square"``, "SquareLight" (a Blender
    square area light whose power gives the same radiance).
    ``resting``: the sphere touches the floor (``fig7_scene(resting=True)``);
    ``light_shadow``: the emissive triangle keeps Blender's default
    *Visibility › Shadow* on (it casts shadows, as any glowing mesh); False
    turns it off (the paper's set-up, for comparisons).
    """
    import bpy

    spec = fig7_scene(light, resting=resting)  # validates ``light``
    _clear_scene(bpy)
    scene = bpy.context.scene
    _floor(bpy, 2 * spec.floor_half_size)
    grey = _material(bpy, "OccluderMat", (0.6, 0.6, 0.7))
    for name, (v, t) in zip(OCCLUDERS, spec.occluders):
        _mesh_object(bpy, name, v, t, grey)
    lamp = spec.light
    radiance = float(lamp.radiance[0, 0])
    if light == "triangle":
        tri = np.array([lamp.faces[0]])
        # Blender's defaults: the glowing mesh keeps Visibility > Shadow on.
        ob = _mesh_object(bpy, "TriangleLight", lamp.vertices, tri,
                          _emission_material(bpy, "TriangleEmission", radiance))
        ob.visible_shadow = bool(light_shadow)
    else:
        corners = lamp.vertices
        size = float(np.ptp(corners[:, 0]))
        ld = bpy.data.lights.new("SquareLight", "AREA")
        ld.shape = "SQUARE"
        ld.size = size
        # Cycles (normalised area light): radiance = power / (pi * area).
        ld.energy = radiance * math.pi * size * size
        ob = bpy.data.objects.new("SquareLight", ld)
        ob.location = corners.mean(axis=0)  # default orientation emits down (-Z)
        scene.collection.objects.link(ob)
    cam_data = bpy.data.cameras.new("Camera")
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (0.0, -5.5, 3.6)
    cam.rotation_euler = (math.radians(58.0), 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    bpy.context.view_layer.update()


def fig7_occluder_hulls() -> list:
    """World-space vertex arrays (N_i, 3) of "Sphere", "Cone" and "Box" of
    the Fig. 7 scene in the current bpy scene (their convex hulls are the
    objects themselves)."""
    import bpy

    hulls = []
    for name in OCCLUDERS:
        ob = bpy.data.objects.get(name)
        if ob is None or ob.type != "MESH":
            raise ValueError(f"no mesh object {name!r}: build the scene with build_fig7_scene() first")
        co = np.empty(len(ob.data.vertices) * 3)
        ob.data.vertices.foreach_get("co", co)
        m = np.array(ob.matrix_world, dtype=np.float64)
        hulls.append(co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3])
    return hulls


def main(argv=None) -> int:
    """``./penumbra demo``: build the Fig. 7 scene, save it, bake the floor's
    512² lightmap, write EXR, PNG and stats under out/demo/, print the figures."""
    parser = argparse.ArgumentParser(prog="penumbra demo", description="Build and bake the paper's Fig. 7 scene")
    parser.add_argument("--light", choices=("triangle", "square"), default="triangle")
    parser.add_argument("--out", default=os.path.join("out", "demo"), help="output folder (default out/demo)")
    parser.add_argument("--resolution", type=int, default=DEMO_RESOLUTION)
    args = parser.parse_args(argv)
    import bpy

    from ..pipeline import outputs
    from ..pipeline.lightmap_job import BakeError, BakeJob
    from ..pipeline.request import BakeRequest

    build_fig7_scene(args.light)
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    blend = os.path.join(out, "fig7.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    # The demo owns out/demo: re-running it replaces its own previous results.
    request = BakeRequest(objects=["Floor"], resolution=args.resolution, output_dir=out, file_format="exr",
                          overwrite=True)
    try:
        job = BakeJob(bpy.context, request)
        outcome = job.run(report=lambda j: print(f"penumbra demo: {j.message}", file=sys.stderr, flush=True))
    except BakeError as exc:
        print(f"penumbra demo: error: {exc}", file=sys.stderr)
        return 1
    shadow = outcome.arrays["Floor/shadow"]
    png = os.path.join(out, "Floor_shadow.png")
    outputs.write_image_file(png, shadow, "png", bit_depth=8, overwrite=True)
    bpy.ops.wm.save_as_mainfile(filepath=blend)  # keep the baked Image datablock with the scene
    stats = outcome.stats
    print(f"penumbra demo: scene   {blend}")
    for path in [*outcome.files, png]:
        print(f"penumbra demo: wrote   {path}")
    print(
        f"penumbra demo: {stats['texels']} texels, {stats['tests_per_texel_mean']:.1f} visibility tests per texel, "
        f"{stats['seconds_total']:.1f} s"
    )
    return 0
