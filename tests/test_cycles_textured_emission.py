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

from test_cycles_lamp_units import ON_DIAGONAL, RES, _bake, _floor, _penumbra_texels  # noqa: E402

from penumbra.core.light import PolygonLight  # noqa: E402
from penumbra.core.settings import Settings  # noqa: E402
from penumbra.core.shade import shade_light  # noqa: E402
from penumbra.core.visibility.backends import make_visibility  # noqa: E402
from penumbra.dev import cycles_bake  # noqa: E402
from penumbra.pipeline import blender_compat, gather  # noqa: E402


def _emission_material(name, strength):
    """(material, node tree, Emission node): a material holding only its
    output and an Emission shader of ``strength`` (not yet linked)."""
    mat = bpy.data.materials.new(name)
    nt = blender_compat.ensure_material_nodes(mat)
    for n in list(nt.nodes):
        if n.type != "OUTPUT_MATERIAL":
            nt.nodes.remove(n)
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = strength
    return mat, nt, em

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
    mat, nt, em = _emission_material("Gradient", 3.0)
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
    offs = cycles_bake.footprint_offsets(4, bpy.app.version)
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


# ---------------------------------------------------------------------------
# An Image Texture on the emission colour: a screen showing a test card.

CARD_W, CARD_H = 32, 16
HIGH_SAMPLES = 1024  # the reference; Penumbra's error is set against Cycles' own at 256 samples


def _test_card():
    """sRGB bytes: eight colour bars over the top half, a 4-texel checker of
    near-white and near-black below (strong contrast in every channel)."""
    bars = np.array([[0.9, 0.9, 0.9], [0.9, 0.9, 0.1], [0.1, 0.9, 0.9], [0.1, 0.9, 0.1],
                     [0.9, 0.1, 0.9], [0.9, 0.1, 0.1], [0.1, 0.1, 0.9], [0.05, 0.05, 0.05]])
    px = np.ones((CARD_H, CARD_W, 4))
    px[CARD_H // 2:, :, :3] = np.repeat(bars, CARD_W // 8, axis=0)[None]
    ii, jj = np.meshgrid(np.arange(CARD_W), np.arange(CARD_H // 2))
    px[:CARD_H // 2, :, :3] = np.where((((ii // 4) + (jj // 4)) % 2 == 0)[..., None], 0.85, 0.08)
    img = bpy.data.images.new("TestCard", CARD_W, CARD_H, alpha=False)
    img.pixels.foreach_set(px.astype(np.float32).ravel())
    img.pack()  # a packed PNG, as a user's screen image is once the .blend is saved with it
    return img


def _screen(image, interpolation="Linear", extension="REPEAT", uv_node=False):
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0.1, 0.05, 0.7))
    screen = bpy.context.active_object
    screen.name = "Screen"
    screen.scale = (1.3, 0.65, 1.0)
    screen.rotation_euler = (np.pi, 0.0, 0.15)  # faces the floor, turned a little
    mat, nt, em = _emission_material("ScreenMat", 4.0)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = interpolation
    tex.extension = extension
    nt.links.new(tex.outputs["Color"], em.inputs["Color"])
    if uv_node:
        uv = nt.nodes.new("ShaderNodeUVMap")
        uv.uv_map = "UVMap"
        nt.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    nt.links.new(em.outputs[0], next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL").inputs["Surface"])
    screen.data.materials.append(mat)
    screen.visible_shadow = False
    return screen, tex


def _compare(penumbra, cycles_hi, cycles_256, lit):
    lit = lit & ~ON_DIAGONAL
    mean = cycles_hi[lit].mean(axis=0)
    ratio = penumbra[lit].mean(axis=0) / mean
    rms = np.sqrt(((penumbra[lit] - cycles_hi[lit]) ** 2).mean()) / mean.mean()
    rms_256 = np.sqrt(((cycles_256[lit] - cycles_hi[lit]) ** 2).mean()) / mean.mean()
    return ratio, rms, rms_256


def _bake_at(scene, floor, img, samples, seed):
    scene.cycles.samples = samples
    scene.cycles.seed = seed
    return _bake(floor, img)


def _against_cycles(want, scene, floor, img, lit=None):
    """Penumbra's texels ``want`` scored against Cycles at HIGH_SAMPLES, with
    Cycles at 256 samples (another seed) as the bar: (ratio, rms, rms_256,
    (hi, low, lit)) where ``lit`` defaults to the texels holding at least 5 %
    of the brightest one's light."""
    hi = _bake_at(scene, floor, img, HIGH_SAMPLES, 1)
    low = _bake_at(scene, floor, img, 256, 2)
    if lit is None:
        lit = want.mean(axis=2) > 0.05 * want.mean(axis=2).max()
    return (*_compare(want, hi, low, lit), (hi, low, lit))


def _mean_colour_rms(light, bakes):
    """The relative RMS of the same light with its emission's mean colour
    only: how much the picture itself matters on this floor."""
    flat = PolygonLight("flat", light.vertices, light.faces, light.radiance)
    return _compare(_penumbra_texels(flat), *bakes)[1]


def _shadowed_texels(light, vis):
    offs = cycles_bake.footprint_offsets(4, bpy.app.version)
    c = np.arange(RES)
    r_, c_, a, b = np.meshgrid(c, c, offs, offs, indexing="ij")
    pts = np.stack([(2 * (c_ + b) / RES - 1).ravel(), (2 * (r_ + a) / RES - 1).ravel(), np.zeros(r_.size)], 1)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    res = shade_light(pts, nrm, light, vis, Settings(), np.arange(len(pts)), np.full(len(pts), -1))
    return res.shadowed.reshape(RES, RES, 16, 3).mean(axis=2), int(res.tests.sum())


@pytest.mark.parametrize("interpolation, extension, uv_node", [("Linear", "REPEAT", False),
                                                                ("Closest", "EXTEND", True)])
def test_image_texture_emitter_matches_cycles_unoccluded_and_shadowed(interpolation, extension, uv_node):
    from penumbra.pipeline import lamps

    scene, floor, img = _floor()
    _screen(_test_card(), interpolation, extension, uv_node)
    warnings = []
    dg = bpy.context.evaluated_depsgraph_get()
    (light,) = gather.gather_lights(dg, warnings=warnings)
    assert light.texture is not None and any("image 'TestCard'" in w and "cubature" in w for w in warnings)
    assert "cubature" in lamps.light_kind(light)
    ratio, rms, rms_256, bakes = _against_cycles(_penumbra_texels(light), scene, floor, img)
    print(f"\n{interpolation}/{extension} unoccluded: mean ratio {ratio}, rms {rms:.4f}, Cycles-256 rms {rms_256:.4f}")
    assert np.all(np.abs(ratio - 1) < 0.01) and rms <= rms_256
    # The picture shows: against the screen's mean colour alone the floor is wrong by more.
    assert _mean_colour_rms(light, bakes) > 2 * rms
    if interpolation == "Closest":
        return  # the shadowed case once (Linear), for the suite's time

    # A box between them: the visible part of the picture lights each texel.
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(0.05, 0.0, 0.35))
    dg = bpy.context.evaluated_depsgraph_get()
    (light,) = gather.gather_lights(dg)
    verts, tris = gather.gather_occluders(dg, exclude=("Plane",))
    vis, _ = make_visibility(verts, tris, backend="bvh")
    want, tests = _shadowed_texels(light, vis)
    ratio, rms, rms_256, _ = _against_cycles(want, scene, floor, img, lit=bakes[2])
    print(f"{interpolation}/{extension} shadowed: mean ratio {ratio}, rms {rms:.4f}, Cycles-256 rms {rms_256:.4f}, "
          f"{tests / (RES * RES * 16):.1f} tests per point")
    assert np.all(np.abs(ratio - 1) < 0.01) and rms <= rms_256


def _plain_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def test_missing_image_falls_back_to_the_emission_colour_with_a_warning(tmp_path):
    _plain_scene()
    img = bpy.data.images.new("Gone", 4, 4)
    img.filepath_raw = str(tmp_path / "gone.png")
    img.file_format = "PNG"
    img.save()
    missing = bpy.data.images.load(str(tmp_path / "gone.png"))
    (tmp_path / "gone.png").unlink()
    missing.reload()
    _screen(missing)
    warnings = []
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert light.texture is None
    (w,) = [w for w in warnings if "Screen" in w]
    assert "image 'gone.png' has no pixels" in w and "own colour" in w
    np.testing.assert_allclose(light.radiance, 4.0)  # the Emission node's white x strength


def test_no_uv_map_uses_the_images_mean_colour_with_a_warning():
    _plain_scene()
    screen, _tex = _screen(_test_card())
    screen.data.uv_layers.remove(screen.data.uv_layers[0])
    warnings = []
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert light.texture is None and not light.textured
    (w,) = [w for w in warnings if "Screen" in w]
    assert "no UV map" in w and "mean colour" in w


def test_reroutes_and_a_muted_vector_link_are_read_as_cycles_reads_them():
    """Image -> Reroute -> Emission is the image itself; a muted link on the
    Vector input is no link (the active render UV map), as in Cycles."""
    _plain_scene()
    screen, tex = _screen(_test_card())
    nt = screen.data.materials[0].node_tree
    em = next(n for n in nt.nodes if n.type == "EMISSION")
    reroute = nt.nodes.new("NodeReroute")
    nt.links.new(tex.outputs["Color"], reroute.inputs[0])
    nt.links.new(reroute.outputs[0], em.inputs["Color"])
    mapping = nt.nodes.new("ShaderNodeMapping")
    nt.links.new(mapping.outputs[0], tex.inputs["Vector"]).is_muted = True
    warnings = []
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert light.texture is not None
    assert not [w for w in warnings if "Screen" in w and ("mean colour" in w or "baked" in w)], warnings


def test_unsupported_vector_input_is_baked_by_cycles():
    """A Mapping on the Image Texture's Vector: the image path cannot follow
    it, so Cycles bakes the emission; an identity Mapping gives back the card."""
    _plain_scene()
    screen, tex = _screen(_test_card())
    nt = screen.data.materials[0].node_tree
    mapping = nt.nodes.new("ShaderNodeMapping")
    nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs[0], tex.inputs["Vector"])
    warnings = []
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert light.texture is not None
    (w,) = [w for w in warnings if "Screen" in w]
    assert "Vector input comes from MAPPING" in w and "baked by Cycles" in w
    # The same floor as the image path (checked against Cycles above) gives, Mapping unlinked.
    baked = _penumbra_texels(light)
    nt.links.remove(tex.inputs["Vector"].links[0])
    (direct,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get())
    assert direct.texture is not None
    want = _penumbra_texels(direct)
    lit = want.mean(axis=2) > 0.05 * want.mean(axis=2).max()
    ratio = baked[lit].mean(axis=0) / want[lit].mean(axis=0)
    rms = np.sqrt(((baked[lit] - want[lit]) ** 2).mean()) / want[lit].mean()
    print(f"\nbaked Mapping vs image path: mean ratio {ratio}, rms {rms:.4f}")
    assert np.all(np.abs(ratio - 1) < 0.01) and rms < 0.01


# ---------------------------------------------------------------------------
# An emission graph Penumbra cannot evaluate: Cycles bakes it into a picture
# (``pipeline/emission_bake.py``) that the emission-image path integrates.


def _graph_screen():
    """A screen whose colour is a Mix between orange and blue by a Gradient
    Texture (Generated coordinates): a node graph, not an image."""
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0.1, 0.05, 0.7))
    screen = bpy.context.active_object
    screen.name = "Screen"
    screen.scale = (1.3, 0.65, 1.0)
    screen.rotation_euler = (np.pi, 0.0, 0.15)
    mat, nt, em = _emission_material("GraphMat", 4.0)
    grad = nt.nodes.new("ShaderNodeTexGradient")
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.inputs["A"].default_value = (1.0, 0.2, 0.05, 1.0)
    mix.inputs["B"].default_value = (0.05, 0.3, 1.0, 1.0)
    nt.links.new(grad.outputs["Fac"], mix.inputs["Factor"])
    nt.links.new(mix.outputs["Result"], em.inputs["Color"])
    nt.links.new(em.outputs[0], next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL").inputs["Surface"])
    screen.data.materials.append(mat)
    screen.visible_shadow = False
    return screen


def test_unreadable_emission_graph_is_baked_by_cycles_and_matches_it():
    from penumbra.pipeline import lamps

    scene, floor, img = _floor()
    _graph_screen()
    warnings, emission_baked = [], set()
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings,
                                    emission_baked=emission_baked)
    assert light.texture is not None and emission_baked == {light.name}
    assert lamps.light_kind(light, light.name in emission_baked).endswith("cubature (emission baked by Cycles)")
    (w,) = [w for w in warnings if "Screen" in w]
    assert "Mix node" in w and "baked by Cycles" in w
    ratio, rms, rms_256, bakes = _against_cycles(_penumbra_texels(light), scene, floor, img)
    print(f"\nbaked graph unoccluded: mean ratio {ratio}, rms {rms:.4f}, Cycles-256 rms {rms_256:.4f}")
    assert np.all(np.abs(ratio - 1) < 0.01) and rms <= rms_256
    # The gradient shows: against the mean colour alone the floor is wrong by more.
    rms_f = _mean_colour_rms(light, bakes)
    print(f"mean colour only: rms {rms_f:.4f}")
    assert rms_f > 2 * rms


def test_baking_an_emission_graph_leaves_the_users_scene_as_it_was():
    _plain_scene()
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"  # not Cycles, and named alike in every Blender
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    floor = bpy.context.active_object
    screen = _graph_screen()
    nt = screen.data.materials[0].node_tree
    active_node = nt.nodes.active
    bpy.ops.object.select_all(action="DESELECT")
    floor.select_set(True)
    bpy.context.view_layer.objects.active = floor
    before = (scene.render.engine, len(bpy.data.scenes), len(bpy.data.images), len(nt.nodes),
              [o.name for o in screen.users_collection])
    warnings = []
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert light.texture is not None and any("baked by Cycles" in w for w in warnings)
    after = (scene.render.engine, len(bpy.data.scenes), len(bpy.data.images), len(nt.nodes),
             [o.name for o in screen.users_collection])
    assert after == before and bpy.context.scene == scene
    assert bpy.context.view_layer.objects.active == floor and nt.nodes.active == active_node
    assert [o.name for o in bpy.context.selected_objects] == [floor.name]


def test_emission_graph_without_a_uv_map_keeps_the_unlinked_colour_with_a_warning():
    _plain_scene()
    screen = _graph_screen()
    screen.data.uv_layers.remove(screen.data.uv_layers[0])
    n_images = len(bpy.data.images)
    warnings = []
    (light,) = gather.gather_lights(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert light.texture is None and len(bpy.data.images) == n_images
    assert any("Mix node" in w and "no UV map" in w for w in warnings)
