"""An emissive mesh whose colour varies over its faces (a Color Attribute) against Cycles.

Cycles interpolates a colour attribute linearly over each triangle, so each
emissive triangle is an affine emitter; Penumbra integrates it with the
cubature path (``core/shade.py``). The reference is Cycles' DIFFUSE direct
bake (colour off) of a floor under a gradient panel, unoccluded and with a
box between them.
"""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_cycles_lamp_units import RES, _bake, _floor, _penumbra_texels  # noqa: E402

from penumbra.core.settings import Settings  # noqa: E402
from penumbra.core.shade import shade_light  # noqa: E402
from penumbra.core.visibility.backends import make_visibility  # noqa: E402
from penumbra.pipeline import blender_compat, gather  # noqa: E402


def _gradient_panel(scene):
    bpy.ops.mesh.primitive_plane_add(size=1.2, location=(0.0, 0.0, 0.7))
    panel = bpy.context.active_object
    panel.name = "Panel"
    panel.rotation_euler = (np.pi, 0.0, 0.0)  # faces the floor (emits from both sides anyway)
    mesh = panel.data
    attr = mesh.color_attributes.new("Glow", "FLOAT_COLOR", "POINT")
    co = np.array([v.co[:] for v in mesh.vertices])
    for i, v in enumerate(co):
        t = (v[0] + 0.6) / 1.2  # 0 at x = -0.6, 1 at x = +0.6
        attr.data[i].color = (t, 0.2, 1.0 - t, 1.0)
    mat = bpy.data.materials.new("Gradient")
    nt = blender_compat.ensure_material_nodes(mat)
    for n in list(nt.nodes):
        if n.type != "OUTPUT_MATERIAL":
            nt.nodes.remove(n)
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = 3.0
    ca = nt.nodes.new("ShaderNodeVertexColor")
    ca.layer_name = "Glow"
    nt.links.new(ca.outputs["Color"], em.inputs["Color"])
    nt.links.new(em.outputs[0], next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL").inputs["Surface"])
    mesh.materials.append(mat)
    panel.visible_shadow = False
    return panel


def test_colour_attribute_emitter_matches_cycles_unoccluded_and_shadowed():
    scene, floor, img = _floor()
    _gradient_panel(scene)
    warnings = []
    dg = bpy.context.evaluated_depsgraph_get()
    (light,) = gather.gather_lights(dg, warnings=warnings)
    assert light.textured and any("cubature" in w for w in warnings)
    want = _penumbra_texels(light)
    got = _bake(floor, img)
    lit = want[..., 1] > 0.05 * want[..., 1].max()
    ratio = got[lit].mean(axis=0) / want[lit].mean(axis=0)
    rms = np.sqrt(((got[lit] - want[lit]) ** 2).mean(axis=0)) / want[lit].mean(axis=0)
    print("unoccluded: mean ratio", ratio, "rms", rms)
    assert np.all(np.abs(ratio - 1) < 0.01) and np.all(rms < 0.03)
    # The gradient shows on the floor: red rises towards +x, blue towards -x.
    row = want[RES // 2]
    assert row[-2, 0] > 1.5 * row[1, 0] and row[1, 2] > 1.5 * row[-2, 2]

    # A box between them: shadowed light through the cubature path.
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(0.1, 0.0, 0.35))
    dg = bpy.context.evaluated_depsgraph_get()
    (light,) = gather.gather_lights(dg)
    verts, tris = gather.gather_occluders(dg, exclude=("Plane",))
    vis, _ = make_visibility(verts, tris, backend="bvh")
    got = _bake(floor, img)
    offs = (np.arange(4) + 0.5) / 4 * 0.5 + 0.25
    c = np.arange(RES)
    r_, c_, a, b = np.meshgrid(c, c, offs, offs, indexing="ij")
    pts = np.stack([(2 * (c_ + b) / RES - 1).ravel(), (2 * (r_ + a) / RES - 1).ravel(), np.zeros(r_.size)], 1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    res = shade_light(pts, nrm, light, vis, Settings(), np.arange(len(pts)), np.full(len(pts), -1))
    want = res.shadowed.reshape(RES, RES, 16, 3).mean(axis=2)
    ratio = got[lit].mean(axis=0) / want[lit].mean(axis=0)
    rms = np.sqrt(((got[lit] - want[lit]) ** 2).mean(axis=0)) / want[lit].mean(axis=0)
    print("shadowed: mean ratio", ratio, "rms", rms)
    assert np.all(np.abs(ratio - 1) < 0.01) and np.all(rms < 0.05)


@pytest.mark.parametrize("spread_deg", [60.0, 150.0])
def test_area_light_spread_matches_cycles(spread_deg):
    """Spread below 180 degrees: Cycles' soft-box attenuation per light sample
    (``kernel/light/area.h``), integrated by cubature."""
    scene, floor, img = _floor()
    ld = bpy.data.lights.new("Area", "AREA")
    ld.shape = "RECTANGLE"
    ld.size, ld.size_y = 0.8, 0.5
    ld.energy = 40.0
    ld.spread = np.radians(spread_deg)
    ob = bpy.data.objects.new("AreaLight", ld)
    ob.location = (0.1, 0.0, 0.6)
    ob.rotation_euler = (0.3, 0.0, 0.0)
    scene.collection.objects.link(ob)
    warnings = []
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert light.textured and not warnings
    want = _penumbra_texels(light)
    got = _bake(floor, img)
    lit = want[..., 0] > 0.05 * want[..., 0].max()
    ratio = got[lit].mean(axis=0) / want[lit].mean(axis=0)
    rms = np.sqrt(((got[lit] - want[lit]) ** 2).mean()) / want[lit].mean()
    print(spread_deg, "mean ratio", ratio, "rms", rms)
    assert np.all(np.abs(ratio - 1) < 0.01) and rms < 0.03
    if spread_deg < 90:
        assert np.all(got[want[..., 0] == 0] < 0.01 * want.max())  # outside the spread Cycles is dark too
