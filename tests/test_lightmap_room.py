"""The room of dev/lightmap_room.py, whose receivers have no lightmap UVs
(four chairs are linked duplicates, their mesh has no material): unwrap,
one shared atlas, the materials wired, a saved copy that renders with the
lightmap, and a changed-only re-bake after moving one chair."""
import hashlib
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.dev import lightmap_room  # noqa: E402
from penumbra.pipeline import atlas, material_hookup, outputs  # noqa: E402
from penumbra.pipeline.lightmap_job import BakeError, BakeJob  # noqa: E402
from penumbra.pipeline.request import BakeRequest  # noqa: E402

ATLAS = 256


def _request(out, **kw):
    base = dict(objects=list(lightmap_room.RECEIVERS), unwrap=True, atlas_size=ATLAS, apply=True,
                output_dir=str(out), create_output_dir=True, quality="draft", write_images=False, margin=4)
    base.update(kw)
    return BakeRequest(**base)


def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("room")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    src = str(tmp / "room.blend")
    bpy.ops.wm.save_as_mainfile(filepath=src)
    digest = _sha(src)
    out = tmp / "out"
    job = BakeJob(bpy.context, _request(out, save_blend=str(out / "baked.blend")))
    outcome = job.run()
    return {"src": src, "src_sha": digest, "out": out, "job": job, "outcome": outcome}


def test_every_receiver_is_on_one_shared_page(room):
    stats = room["outcome"].stats
    assert stats["atlas"]["pages"] == 1
    assert sorted(o["name"] for o in stats["objects"]) == sorted(lightmap_room.RECEIVERS)
    assert os.path.isfile(room["out"] / "Scene_atlas_shadow.1001.exr")
    assert {o["page"] for o in stats["objects"]} == {0}


def test_input_file_is_not_modified_and_the_copy_is_saved(room):
    assert _sha(room["src"]) == room["src_sha"]
    assert os.path.isfile(room["out"] / "baked.blend")


def test_linked_duplicates_share_the_layout_and_get_their_own_rectangles(room):
    chairs = [bpy.data.objects[n] for n in lightmap_room.CHAIRS]
    assert len({c.data.name for c in chairs}) == 1
    placed = [atlas.stored(c) for c in chairs]
    offsets = {tuple(np.round(p[2], 6)) for p in placed}
    assert len(offsets) == 4  # four places on the page
    # Equal surface areas: equal scales (the same texel density).
    assert max(p[1] for p in placed) == pytest.approx(min(p[1] for p in placed))


def test_texel_density_is_even_across_receivers(room):
    """Texels per metre from each placement (scale × page size × sqrt(UV
    area / world area)) agree across receivers of very different sizes."""
    job = room["job"]
    pl = job.plan.placements
    dens = []
    for t in job.plan.targets:
        for k, name in enumerate(t.members):
            tri = t.owner == k
            p, uv = t.mesh.positions[tri], t.mesh.uv[tri]
            world = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
            e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
            page_uv = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
            dens.append(ATLAS * np.sqrt(page_uv / world))
            assert pl[name].page == 0
    assert max(dens) / min(dens) == pytest.approx(1.0, abs=1e-6)


def _nodes_of(mat):
    return {n.name: n for n in mat.node_tree.nodes}


def test_materials_read_the_lightmap_through_the_lightmap_uvs(room):
    saved = str(room["out"] / "baked.blend")
    with bpy.data.libraries.load(saved) as (src, dst):
        dst.materials = list(src.materials)
        dst.objects = list(src.objects)
    objects = {o.name.split(".")[0]: o for o in dst.objects}
    for name in lightmap_room.RECEIVERS:
        obj = objects[name]
        assert obj.get(atlas.SCALE_ATTRIBUTE) is not None
        mats = [s.material for s in obj.material_slots if s.material]
        assert mats, name
        for mat in mats:
            nodes = _nodes_of(mat)
            tex = nodes[material_hookup.IMAGE_NODE_NAME]
            assert tex.image.source == "TILED"
            assert tex.image.filepath.endswith("Scene_atlas_shadow.<UDIM>.exr")
            mapping = tex.inputs["Vector"].links[0].from_node
            assert mapping.type == "MAPPING"
            uvnode = mapping.inputs["Vector"].links[0].from_node
            assert uvnode.type == "UVMAP" and uvnode.uv_map == "Lightmap"
            assert mapping.inputs["Scale"].links[0].from_node.attribute_name == atlas.SCALE_ATTRIBUTE
            assert mapping.inputs["Location"].links[0].from_node.attribute_name == atlas.OFFSET_ATTRIBUTE
            grp = nodes[material_hookup.GROUP_NODE_NAME]
            assert grp.node_tree.name.startswith("Penumbra Lightmap (shadow)")
            bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
            assert bsdf.inputs["Base Color"].links[0].from_node == grp
    # The chairs' mesh had no material slot: one was created for it.
    assert objects["Chair 1"].material_slots[0].material.name.startswith("Chair 1 Lightmapped")


def _render(enable: float, path):
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.samples = 4
    sc.cycles.use_denoising = False
    sc.cycles.device = "CPU"
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 80, 60, 100
    lamp = bpy.data.objects["Lamp"]
    lamp.hide_render = True  # only the lightmap carries the lamp's shadows
    lamp.data.energy = 0.0  # (Blender 4.2 renders a light hidden after the file was opened)
    world = bpy.data.worlds.new("Sky")  # a uniform grey sky
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True  # from 5.0 a world always has its node tree
    bg = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    sc.world = world
    sc.render.film_transparent = True  # the sky seen through the open sides is left out (alpha 0)
    for mat in bpy.data.materials:
        if mat.node_tree and material_hookup.GROUP_NODE_NAME in mat.node_tree.nodes:
            mat.node_tree.nodes[material_hookup.GROUP_NODE_NAME].inputs["Enable"].default_value = enable
            mat.node_tree.update_tag()  # Blender 4.2 re-syncs the shader for a second render only when told
    sc.render.filepath = str(path)
    sc.render.image_settings.file_format = "OPEN_EXR"
    bpy.ops.render.render(write_still=True)
    pixels, names = outputs.read_image_file(str(path))  # channels by name: readers differ in their order
    rgb = np.stack([pixels[..., list(names).index(c)] for c in "RGB"], axis=2)
    return rgb.mean(axis=2), pixels[..., list(names).index("A")] > 0.99


def test_cycles_render_shows_the_lightmap_and_the_switch_turns_it_off(room, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=str(room["out"] / "baked.blend"))
    on, surface = _render(1.0, tmp_path / "on.exr")
    off, _ = _render(0.0, tmp_path / "off.exr")
    # Under the sky alone the lamp casts nothing; with the lightmap on, the
    # surfaces in its baked shadow darken, and nothing brightens (beyond noise).
    ratio = on[surface] / np.maximum(off[surface], 1e-6)
    assert on[surface].mean() < 0.9 * off[surface].mean()
    assert np.mean(ratio < 0.5) > 0.05  # a visible share of the picture is in baked shadow
    assert np.percentile(ratio, 95) < 1.2


def test_changed_only_rebakes_what_moving_one_chair_affects(room, tmp_path):
    """Bake, move Chair 1, re-bake changed-only. What it re-bakes is (a)
    every receiver whose pixels a full bake changes (so nothing stale is
    kept), (b) within the receivers whose box with the lamp's meets the
    chair's old or new place (the digest takes no more than it must by a
    plain bounding-box argument), and the page equals a full bake of the
    moved scene texel for texel (seam blending off: it is applied once per
    bake, over the whole page)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    out = tmp_path / "cache"
    first_job = BakeJob(bpy.context, _request(out, apply=False, fix_seams=False))
    first = first_job.run()
    again = BakeJob(bpy.context, _request(out, apply=False, fix_seams=False, changed_only=True)).run()
    assert again.stats["rebaked"] == [] and again.stats["texels"] == 0
    assert sorted(again.stats["skipped_unchanged"]) == sorted(lightmap_room.RECEIVERS)

    chair = bpy.data.objects["Chair 1"]
    old_box = _world_box(chair)
    chair.location.x += 0.3
    bpy.context.view_layer.update()
    new_box = _world_box(chair)
    lamp = _world_box(bpy.data.objects["Lamp"], light=True)
    by_boxes = {n for n in lightmap_room.RECEIVERS
                if n == "Chair 1" or any(_meets(_union(_world_box(bpy.data.objects[n]), lamp), b)
                                         for b in (old_box, new_box))}
    part = BakeJob(bpy.context, _request(out, apply=False, fix_seams=False, changed_only=True)).run()
    rebaked = set(part.stats["rebaked"])
    partial = outputs.read_image_file(str(out / "Scene_atlas_shadow.1001.exr"))[0]
    full = next(iter(BakeJob(bpy.context, _request(tmp_path / "full", apply=False, fix_seams=False)).run()
                     .arrays.values()))
    before = next(iter(first.arrays.values()))
    # The texels each receiver covers on the page (its triangles rasterised).
    from penumbra.core.points import raster

    page = first_job.receivers[0]
    tex = raster.rasterize(page.mesh.uv, page.mesh.positions, page.mesh.normals, (ATLAS, ATLAS), margin=0)
    who = np.asarray(page.members)[page.owner[tex.face]]
    x, y = tex.xy[:, 0], tex.xy[:, 1]
    moved = np.any(before[y, x] != full[y, x], axis=1)
    changed = set(who[moved].tolist())
    assert "Chair 1" in changed and "Floor" in changed  # the chair and its shadow moved
    assert changed <= rebaked <= by_boxes, (changed, rebaked, by_boxes)
    assert rebaked != by_boxes  # the 26-DOP rules out more than the boxes do
    assert 0 < part.stats["texels"] < first.stats["texels"]
    assert np.array_equal(partial, full)


def _world_box(obj, light=False):
    import mathutils

    if light:
        a, b = obj.data.size / 2, obj.data.size_y / 2
        pts = [obj.matrix_world @ mathutils.Vector((x, y, 0)) for x in (-a, a) for y in (-b, b)]
    else:
        pts = [obj.matrix_world @ v.co for v in obj.data.vertices]
    p = np.array([tuple(v) for v in pts])
    return p.min(axis=0), p.max(axis=0)


def _union(a, b):
    return np.minimum(a[0], b[0]), np.maximum(a[1], b[1])


def _meets(a, b):
    return bool(np.all(a[1] >= b[0]) and np.all(b[1] >= a[0]))


def test_atlas_too_small_is_refused_and_nothing_is_written(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    out = tmp_path / "small"
    with pytest.raises(BakeError, match=r"receiver 'Floor' needs .* texels at 200 texels per metre.*atlas"):
        BakeJob(bpy.context, _request(out, texel_density=200.0))
    assert not out.exists()
    # The unwrap is taken back: the file is as it was.
    assert all("Lightmap" not in bpy.data.objects[n].data.uv_layers for n in lightmap_room.RECEIVERS)


def test_save_blend_over_the_input_is_refused(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    src = str(tmp_path / "room.blend")
    bpy.ops.wm.save_as_mainfile(filepath=src)
    with pytest.raises(BakeError, match="never modified"):
        BakeJob(bpy.context, _request(tmp_path / "o", save_blend=src))
    assert not (tmp_path / "o").exists()


def test_changed_only_without_an_atlas_skips_unchanged_receivers_files_untouched(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    out = tmp_path / "own"
    names = ["Table", "Ball", "Chair 3", "Chair 4"]
    req = dict(objects=names, atlas_size=0, apply=False, resolution=32, fix_seams=False)
    BakeJob(bpy.context, _request(out, **req)).run()
    stamp = {n: os.stat(out / f"{n}_shadow.exr").st_mtime_ns for n in names}
    # Chair 4 stands outside the box of each other receiver with the lamp.
    bpy.data.objects["Chair 4"].location.x -= 0.1
    bpy.context.view_layer.update()
    again = BakeJob(bpy.context, _request(out, changed_only=True, **req)).run()
    assert again.stats["rebaked"] == ["Chair 4"]
    assert sorted(again.stats["skipped_unchanged"]) == ["Ball", "Chair 3", "Table"]
    for n in ("Ball", "Chair 3", "Table"):
        assert os.stat(out / f"{n}_shadow.exr").st_mtime_ns == stamp[n]
    assert os.stat(out / "Chair 4_shadow.exr").st_mtime_ns != stamp["Chair 4"]


def test_each_receiver_lands_inside_its_own_rectangle(room):
    """page_uv = uv × scale + offset puts every triangle of a receiver inside
    its rectangle's inner part (padding kept free), and rectangles are disjoint."""
    from penumbra.core.atlas_layout import RECT_PADDING

    job = room["job"]
    rects = {}
    for t in job.plan.targets:
        for k, name in enumerate(t.members):
            x, y, w, h = job.plan.placements[name].rect
            uv = t.mesh.uv[t.owner == k].reshape(-1, 2) * ATLAS
            assert uv[:, 0].min() >= x + RECT_PADDING - 1e-6 and uv[:, 0].max() <= x + w - RECT_PADDING + 1e-6
            assert uv[:, 1].min() >= y + RECT_PADDING - 1e-6 and uv[:, 1].max() <= y + h - RECT_PADDING + 1e-6
            rects[name] = (x, y, w, h)
    names = sorted(rects)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            ax, ay, aw, ah = rects[a]
            bx, by, bw, bh = rects[b]
            assert not (ax < bx + bw and bx < ax + aw and ay < by + bh and by < ay + ah), (a, b)


@pytest.mark.parametrize("mode", ["irradiance", "shadowmask"])
def test_hookup_per_mode_and_again_without_duplicates(mode):
    """Irradiance adds light through the Principled emission; a shadowmask
    averages the channels of the lights baked; hooking up twice leaves one
    set of nodes."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_plane_add()
    obj = bpy.context.object
    from penumbra.pipeline import atlas as atlas_mod

    atlas_mod.store_whole(obj)
    img = bpy.data.images.new("lm", 4, 4, float_buffer=True)
    for _ in range(2):
        report = material_hookup.hook_up([obj], lambda o: img, mode, lights=2)
    mat = obj.material_slots[0].material
    assert report["created"] == [] and mat.name in report["materials"]
    names = [n.name for n in mat.node_tree.nodes]
    assert names.count(material_hookup.GROUP_NODE_NAME) == 1 and not any(n.endswith(".001") for n in names)
    grp = mat.node_tree.nodes[material_hookup.GROUP_NODE_NAME]
    assert grp.node_tree.name == f"Penumbra Lightmap ({mode})"
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    if mode == "irradiance":
        assert bsdf.inputs["Emission Color"].links[0].from_node == grp
        assert bsdf.inputs["Emission Strength"].default_value == 1.0
    else:
        assert not bsdf.inputs["Emission Color"].is_linked
        assert grp.inputs["Lights"].default_value == 2.0


def test_api_takes_the_lightmapping_fields(tmp_path):
    from penumbra import api

    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    out = api.bake_lightmaps(["Table", "Ball", "Chair 1"], write=True, output_dir=str(tmp_path / "api"),
                             settings=api.BakeSettings(unwrap=True, atlas_size=128, apply=True, quality="draft",
                                                       margin=2))
    assert out.stats["atlas"]["pages"] == 1 and list(out.arrays) == ["atlas0/shadow"]
    mat = bpy.data.objects["Chair 1"].material_slots[0].material  # the chairs' mesh had none: made
    assert material_hookup.GROUP_NODE_NAME in mat.node_tree.nodes


def test_apply_without_an_atlas_copies_a_material_shared_by_two_lightmaps(tmp_path):
    """Floor and Wall Back share "Plaster" but have a lightmap each: the
    wall gets its own copy of the material, reading its own image."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    BakeJob(bpy.context, _request(tmp_path / "own", objects=["Floor", "Wall Back"], atlas_size=0, resolution=16,
                                  fix_seams=False)).run()
    floor, wall = bpy.data.objects["Floor"], bpy.data.objects["Wall Back"]
    images = []
    for obj in (floor, wall):
        mat = obj.material_slots[0].material
        images.append(mat.node_tree.nodes[material_hookup.IMAGE_NODE_NAME].image)
        assert tuple(obj[atlas.SCALE_ATTRIBUTE]) == (1.0, 1.0, 1.0)
    assert floor.material_slots[0].material.name == "Plaster"
    assert wall.material_slots[0].material.name.startswith("Plaster ") and wall.material_slots[0].link == "OBJECT"
    assert [os.path.basename(i.filepath) for i in images] == ["Floor_shadow.exr", "Wall Back_shadow.exr"]
    # The third user of Plaster, not baked, keeps the material as it was.
    assert bpy.data.objects["Wall Left"].material_slots[0].material.name == "Plaster"
