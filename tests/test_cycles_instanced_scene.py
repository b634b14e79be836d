"""A scene put together the ways users do, against Cycles' bake.

A disk area light inside a collection that is not in the scene, instanced
twice by empties (the lights exist only as instances); a spot light parented
to a rotated empty; a cube with an Array modifier resting on the ground and a
cylinder under a non-uniformly scaled parent; a wall receiver with a negative
scale (mirrored, so its winding flips). Penumbra's irradiance bake (API,
default preset) against Cycles' DIFFUSE direct pass (colour off) of the same
texels: the mean per receiver, and texel by texel away from hard shadow
edges (where a texel-centre value and Cycles' footprint average differ by
design, ``dev/cycles_bake``).
"""
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra import api  # noqa: E402
from penumbra.pipeline import blender_compat  # noqa: E402

RES = 32
SAMPLES = 256
RECEIVERS = ("Ground", "Wall")


def _scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add(size=6.0)
    bpy.context.active_object.name = "Ground"
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 2.0, 1.0), rotation=(math.radians(90), 0.0, 0.0))
    wall = bpy.context.active_object
    wall.name = "Wall"
    wall.scale = (-1.5, 1.0, 1.0)
    bpy.ops.mesh.primitive_cube_add(size=0.4, location=(-1.0, 0.0, 0.2))
    arr = bpy.context.active_object.modifiers.new("Array", "ARRAY")
    arr.count = 4
    arr.relative_offset_displace = (1.5, 0.0, 0.0)
    holder = bpy.data.objects.new("Holder", None)
    holder.location, holder.scale = (0.5, 1.0, 0.0), (1.0, 2.0, 1.0)
    sc.collection.objects.link(holder)
    bpy.ops.mesh.primitive_cylinder_add(radius=0.2, depth=1.0, location=(0.0, 0.0, 0.5))
    bpy.context.active_object.parent = holder
    lamps = bpy.data.collections.new("Lamps")  # not linked to the scene: only its instances render
    disk = bpy.data.lights.new("Panel", "AREA")
    disk.shape, disk.size, disk.energy = "DISK", 0.6, 200.0
    panel = bpy.data.objects.new("Panel", disk)
    panel.location = (0.0, 0.0, 2.5)
    lamps.objects.link(panel)
    for i, x in enumerate((-1.2, 1.2)):
        inst = bpy.data.objects.new(f"LampInstance{i}", None)
        inst.instance_type, inst.instance_collection = "COLLECTION", lamps
        inst.location = (x, -0.5, 0.0)
        sc.collection.objects.link(inst)
    rig = bpy.data.objects.new("Rig", None)
    rig.rotation_euler = (0.0, 0.0, math.radians(30))
    sc.collection.objects.link(rig)
    spot = bpy.data.lights.new("Spot", "SPOT")
    spot.energy, spot.shadow_soft_size = 250.0, 0.1
    spot.spot_size, spot.spot_blend = math.radians(60), 0.2
    so = bpy.data.objects.new("Spot", spot)
    so.location, so.rotation_euler, so.parent = (0.0, -2.0, 2.0), (math.radians(50), 0.0, 0.0), rig
    sc.collection.objects.link(so)
    bpy.context.view_layer.update()
    return sc


def _cycles(sc):
    sc.render.engine = "CYCLES"
    sc.cycles.device, sc.cycles.samples, sc.cycles.seed = "CPU", SAMPLES, 1
    sc.cycles.use_denoising = sc.cycles.use_adaptive_sampling = False
    sc.cycles.max_bounces = 0
    images = {}
    bpy.ops.object.select_all(action="DESELECT")
    for name in RECEIVERS:
        ob = bpy.data.objects[name]
        mat = bpy.data.materials.new(name)
        nt = blender_compat.ensure_material_nodes(mat)
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = images[name] = bpy.data.images.new(f"Bake{name}", RES, RES, float_buffer=True)
        nt.nodes.active = tex
        ob.data.materials.append(mat)
        ob.select_set(True)
    bpy.context.view_layer.objects.active = bpy.data.objects[RECEIVERS[0]]
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT"}, margin=0, uv_layer="UVMap")
    return {n: np.array(im.pixels[:]).reshape(RES, RES, 4)[..., :3].mean(axis=2) for n, im in images.items()}


def test_instanced_lights_mirrored_receiver_and_parented_spot_match_cycles():
    sc = _scene()
    out = api.bake_lightmaps(list(RECEIVERS), settings=api.BakeSettings(mode="irradiance", resolution=RES))
    assert sorted(out.stats["lights"]) == ["Panel", "Panel#1", "Spot"]  # two instances of one light, and the spot
    cyc = _cycles(sc)
    for name in RECEIVERS:
        ours = out.arrays[f"{name}/irradiance"][..., :3].mean(axis=2)
        ref = cyc[name]
        lit = ref > 0
        mean = ref[lit].mean()
        assert ours[lit].mean() == pytest.approx(mean, rel=0.01)
        # Away from hard edges (a 4-neighbour differing by over a fifth of the mean).
        step = np.zeros_like(ref)
        for axis in (0, 1):
            for shift in (1, -1):
                step = np.maximum(step, np.abs(np.roll(ref, shift, axis=axis) - ref))
        smooth = lit & (step < 0.2 * mean)
        assert smooth.sum() > 0.5 * lit.sum()
        rel = np.abs(ours[smooth] - ref[smooth]) / mean
        assert np.sqrt(np.mean(rel ** 2)) < 0.02 and np.median(rel) < 0.01
