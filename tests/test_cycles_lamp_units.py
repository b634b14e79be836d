"""Point, spot and sun lamps against Cycles itself (units, radius, soft falloff, cone, sun angle).

Bakes Cycles' DIFFUSE direct pass (colour off) on a small floor lit by one
lamp and compares every lit texel with Penumbra's unshadowed light of the
lamp as ``pipeline/gather.gather_lights`` converts it (averaged over the
part of each texel where Cycles jitters its bake samples, ``dev/cycles_bake``). Cycles
is the reference: these fix the conversions in ``pipeline/lamps.py``.
"""
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.core.settings import Settings  # noqa: E402
from penumbra.core.shade import shade_light  # noqa: E402
from penumbra.core.soft_lights import SphereLight, SunLight  # noqa: E402
from penumbra.core.visibility.interface import Unoccluded  # noqa: E402
from penumbra.dev import cycles_bake  # noqa: E402
from penumbra.pipeline import blender_compat, gather  # noqa: E402

RES = 16
SAMPLES = 512
# Texels whose centre lies on the floor quad's diagonal (u = v): Cycles bakes
# each from one of the two triangles, keeps only jittered samples on that
# triangle's side (dev/cycles_bake), and so averages half the square there,
# a centroid off the texel centre (worth 1-3 % of a texel's light from 5.2 on,
# where the square is the whole texel). Comparisons leave them out.
ON_DIAGONAL = np.eye(RES, dtype=bool)


def _floor():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = SAMPLES
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 0
    scene.render.bake.margin = 0
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 0, 0))
    floor = bpy.context.active_object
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
    return np.array(img.pixels[:], dtype=np.float64).reshape(RES, RES, 4)[..., :3]  # rows bottom-up


def _penumbra_texels(light):
    """(RES, RES, 3) unshadowed light averaged over the part of each texel
    Cycles' bake averages (``dev/cycles_bake``; the default plane maps world
    (x, y) = (2u - 1, 2v - 1))."""
    offs = cycles_bake.footprint_offsets(4, bpy.app.version)
    c = np.arange(RES)
    row, col, a, b = np.meshgrid(c, c, offs, offs, indexing="ij")
    pts = np.stack([(2 * (col + b) / RES - 1).ravel(), (2 * (row + a) / RES - 1).ravel(), np.zeros(row.size)], 1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    r = shade_light(pts, nrm, light, Unoccluded(), Settings(), np.arange(len(pts)), np.full(len(pts), -1))
    return r.unshadowed.reshape(RES, RES, 16, 3).mean(axis=2)


def _lamp(scene, kind, **props):
    data = bpy.data.lights.new(kind, kind)
    ob = bpy.data.objects.new("Lamp", data)
    scene.collection.objects.link(ob)
    data.color = (1.0, 0.8, 0.6)
    for k, v in props.items():
        if k in ("location", "rotation_euler"):
            setattr(ob, k, v)
        else:
            setattr(data, k, v)
    return ob


CASES = {
    "point, soft falloff (default)": ("POINT", SphereLight, dict(energy=50.0, shadow_soft_size=0.3,
                                                                 location=(0.1, 0, 0.6))),
    "point, sphere": ("POINT", SphereLight, dict(energy=50.0, shadow_soft_size=0.3, use_soft_falloff=False,
                                                 location=(0.1, 0, 0.6))),
    "point, radius 0": ("POINT", SphereLight, dict(energy=50.0, shadow_soft_size=0.0, location=(0.1, 0, 0.6))),
    "point, not normalized": ("POINT", SphereLight, dict(energy=5.0, shadow_soft_size=0.2, normalize=False,
                                                         location=(0.1, 0, 0.6))),
    "spot, cone and blend": ("SPOT", SphereLight, dict(energy=50.0, shadow_soft_size=0.15, spot_size=math.radians(70),
                                                       spot_blend=0.3, location=(0.1, 0, 0.8),
                                                       rotation_euler=(0.2, 0, 0))),
    "sun, 10 degrees": ("SUN", SunLight, dict(energy=3.0, angle=math.radians(10), rotation_euler=(0.4, 0.1, 0))),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_lamp_matches_cycles(case):
    kind, cls, props = CASES[case]
    if "normalize" in props and not blender_compat.has_light_exposure():
        pytest.skip("this Blender's lights have no Normalize switch")
    scene, floor, img = _floor()
    _lamp(scene, kind, **props)
    warnings = []
    lights = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert [type(l) for l in lights] == [cls] and not warnings
    want = _penumbra_texels(lights[0])
    got = _bake(floor, img)
    lit = want[..., 0] > 0.05 * want[..., 0].max()
    assert lit.sum() > RES * RES // 4
    ratio = got[lit].mean(axis=0) / want[lit].mean(axis=0)
    rms = np.sqrt(((got[lit] - want[lit]) ** 2).mean()) / want[lit].mean()
    print(case, "mean ratio", ratio, "rms", rms)
    assert np.all(np.abs(ratio - 1.0) < 0.01)
    assert rms < 0.03
    dark = want[..., 0] == 0
    assert np.all(got[dark] < 0.01 * want.max())  # outside the spot's cone Cycles is dark too


def test_zero_power_lamps_are_skipped_with_a_message_and_nan_transforms_refused():
    scene, floor, img = _floor()
    _lamp(scene, "POINT", energy=0.0, shadow_soft_size=0.1, location=(0, 0, 1))
    warnings = []
    assert gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings) == []
    assert any("zero emission" in w for w in warnings)
    scene, floor, img = _floor()
    _lamp(scene, "SUN", energy=2.0, rotation_euler=(float("nan"), 0, 0))
    with pytest.raises(ValueError, match="NaN"):
        gather.gather_lights(bpy.context.evaluated_depsgraph_get())


def test_blender_clamps_spot_size_so_a_zero_cone_cannot_reach_the_core():
    scene, floor, img = _floor()
    ob = _lamp(scene, "SPOT", energy=10.0, location=(0, 0, 1))
    ob.data.spot_size = 0.0
    assert ob.data.spot_size > 0.0  # Blender's minimum is 1 degree
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get())
    assert light.spot.size == pytest.approx(ob.data.spot_size)
