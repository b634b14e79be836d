"""Penumbra's light units against Cycles itself.

Bakes Cycles' DIFFUSE direct pass (colour off) on a small floor lit by
(a) a triangular emissive mesh and (b) a square area light, and checks an
unoccluded texel against radiance x F, with radiance from
``pipeline/gather.gather_lights`` and F from Lambert's polygon formula
(written out here, independent of the core). This is what fixes the area
light conversion radiance = power / (pi x area).
"""
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.dev import cycles_bake  # noqa: E402
from penumbra.pipeline import blender_compat, gather  # noqa: E402

RES = 16
SAMPLES = 8192


def lambert_F(p, n, poly):
    """Point-to-polygon form factor (1/2pi) sum Theta_i (n . u_i), unsigned."""
    r = poly - p
    r1 = np.roll(r, -1, axis=0)
    c = np.cross(r, r1)
    theta = np.arctan2(np.linalg.norm(c, axis=1), np.einsum("ij,ij->i", r, r1))
    u = c / np.linalg.norm(c, axis=1)[:, None]
    return abs(float((theta * (u @ n)).sum()) / (2 * math.pi))


def _floor_with_image():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = SAMPLES
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False  # else it stops at 1 % noise
    scene.cycles.max_bounces = 0
    scene.render.bake.margin = 0
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 0, 0))
    floor = bpy.context.active_object
    floor.name = "Floor"
    img = bpy.data.images.new("bake", RES, RES, float_buffer=True)
    mat = bpy.data.materials.new("FloorMat")
    nt = blender_compat.ensure_material_nodes(mat)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    nt.nodes.active = tex
    floor.data.materials.append(mat)
    return scene, floor, img


def _bake(floor, img):
    bpy.ops.object.select_all(action="DESELECT")
    floor.select_set(True)
    bpy.context.view_layer.objects.active = floor
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT"}, margin=0)
    px = np.array(img.pixels[:], dtype=np.float64).reshape(RES, RES, 4)
    return px[..., :3]  # rows bottom-up: row j is v in [j/RES, (j+1)/RES]


def _expected(floor, light_poly, radiance, i, j):
    """radiance x F averaged over the part of texel (i, j) Cycles jitters its
    bake samples over (``dev/cycles_bake``)."""
    dg = bpy.context.evaluated_depsgraph_get()
    rec = gather.gather_receiver(dg, floor)
    # The default plane maps world (x, y) = (2u - 1, 2v - 1) on z = 0.
    uv = rec.uv.reshape(-1, 2)
    xy = rec.positions.reshape(-1, 3)[:, :2]
    assert np.allclose(xy, 2 * uv - 1)
    offs = cycles_bake.footprint_offsets(4, bpy.app.version)  # 4 x 4 points
    fs = [
        lambert_F(np.array([2 * (i + a) / RES - 1, 2 * (j + b) / RES - 1, 0.0]), np.array([0, 0, 1.0]), light_poly)
        for a in offs
        for b in offs
    ]
    return radiance * float(np.mean(fs))


def test_emissive_triangle_matches_cycles():
    scene, floor, img = _floor_with_image()
    verts = [(-0.6, -0.5, 0.8), (0.6, -0.5, 0.8), (0.0, 0.6, 0.8)]
    me = bpy.data.meshes.new("Tri")
    me.from_pydata(verts, [], [(0, 1, 2)])
    ob = bpy.data.objects.new("TriLight", me)
    scene.collection.objects.link(ob)
    mat = bpy.data.materials.new("Emit")
    nt = blender_compat.ensure_material_nodes(mat)
    nt.nodes.remove(nt.nodes["Principled BSDF"])
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = 5.0
    em.inputs["Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    nt.links.new(em.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    me.materials.append(mat)
    ob.visible_shadow = False  # unoccluded: the light's own triangle
    lights = gather.gather_lights(bpy.context.evaluated_depsgraph_get())
    assert [l.name for l in lights] == ["TriLight"]
    rad = lights[0].radiance[0]
    assert np.allclose(rad, [5.0, 2.5, 1.25])
    got = _bake(floor, img)
    i = j = RES // 2  # texel just below the light's middle
    want = _expected(floor, lights[0].vertices, rad, i, j)
    print("emissive: cycles", got[j, i], "expected", want)
    assert np.allclose(got[j, i], want, rtol=0.03)


def test_area_light_matches_cycles():
    scene, floor, img = _floor_with_image()
    ld = bpy.data.lights.new("Area", "AREA")
    ld.shape = "RECTANGLE"
    ld.size, ld.size_y = 1.0, 0.8
    ld.energy = 40.0
    ld.color = (1.0, 0.8, 0.6)
    ob = bpy.data.objects.new("AreaLight", ld)
    ob.location = (0.1, 0.0, 0.9)  # default orientation emits down (-Z)
    scene.collection.objects.link(ob)
    lights = gather.gather_lights(bpy.context.evaluated_depsgraph_get())
    assert [l.name for l in lights] == ["AreaLight"]
    rad = lights[0].radiance[0]
    assert np.allclose(rad, 40.0 * np.array([1.0, 0.8, 0.6]) / (math.pi * 0.8))
    got = _bake(floor, img)
    i = j = RES // 2
    want = _expected(floor, lights[0].vertices, rad, i, j)
    print("area: cycles", got[j, i], "expected", want, "ratio", got[j, i] / want)
    assert np.allclose(got[j, i], want, rtol=0.03)
