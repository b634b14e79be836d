"""Lightmap UVs made by Blender's Smart UV Project (pipeline/lightmap_uvs.py):
the new map only, nothing else of the user's changed."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.core.points import raster  # noqa: E402
from penumbra.pipeline import lightmap_uvs  # noqa: E402


def _uv(mesh, name):
    a = np.empty(len(mesh.loops) * 2)
    mesh.uv_layers[name].uv.foreach_get("vector", a)
    return a.reshape(-1, 2)


def _triangles_uv(mesh, name):
    mesh.calc_loop_triangles()
    tl = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("loops", tl)
    return _uv(mesh, name)[tl.reshape(-1, 3)]


@pytest.fixture()
def scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    monkey = bpy.context.object
    me = monkey.data
    me.uv_layers.new(name="Paint")
    me.uv_layers.active = me.uv_layers["Paint"]
    me.uv_layers["UVMap"].active_render = True
    twin = bpy.data.objects.new("Twin", me)  # a linked duplicate
    bpy.context.scene.collection.objects.link(twin)
    bpy.ops.mesh.primitive_cube_add(location=(4, 0, 0))
    cube = bpy.context.object
    for layer in list(cube.data.uv_layers):
        cube.data.uv_layers.remove(layer)
    return monkey, twin, cube


def test_lightmap_map_is_added_and_nothing_else_changes(scene):
    monkey, twin, cube = scene
    me = monkey.data
    before = {name: _uv(me, name).copy() for name in ("UVMap", "Paint")}
    sel = np.zeros(len(me.polygons), dtype=bool)
    sel[::3] = True
    me.polygons.foreach_set("select", sel)
    vl = bpy.context.view_layer
    for o in vl.objects:
        o.select_set(o is cube)
    vl.objects.active = cube

    done = lightmap_uvs.unwrap_lightmaps(vl, [monkey, twin, cube], lambda mesh, users: 256)

    assert sorted(done) == sorted([me.name, cube.data.name])  # the shared mesh once
    assert [l.name for l in me.uv_layers] == ["UVMap", "Paint", "Lightmap"]
    assert me.uv_layers.active.name == "Paint"
    assert [l.name for l in me.uv_layers if l.active_render] == ["UVMap"]
    for name, uv in before.items():
        assert np.array_equal(_uv(me, name), uv), name
    after_sel = np.zeros(len(me.polygons), dtype=bool)
    me.polygons.foreach_get("select", after_sel)
    assert np.array_equal(after_sel, sel)
    assert vl.objects.active is cube and cube.select_get() and not monkey.select_get()
    assert monkey.mode == "OBJECT"
    # A mesh with no UV map at all gets "Lightmap" as its only (and so render) map.
    assert [l.name for l in cube.data.uv_layers] == ["Lightmap"]


def test_new_map_is_a_packed_lightmap(scene):
    monkey, _twin, cube = scene
    lightmap_uvs.unwrap_lightmaps(bpy.context.view_layer, [monkey, cube], lambda mesh, users: 256)
    for obj in (monkey, cube):
        tuv = _triangles_uv(obj.data, "Lightmap")
        assert not raster.uv_out_of_range(tuv).any()
        # Below the bake's overlap warning (0.1 % of texels) at the resolution
        # the margin was set for (Suzanne's folds claim a few texels twice).
        assert raster.uv_overlap_fraction(tuv, (256, 256)) < 0.001
        area = 0.5 * np.abs((tuv[:, 1, 0] - tuv[:, 0, 0]) * (tuv[:, 2, 1] - tuv[:, 0, 1])
                            - (tuv[:, 1, 1] - tuv[:, 0, 1]) * (tuv[:, 2, 0] - tuv[:, 0, 0])).sum()
        assert area > 0.3  # packed, not a speck in a corner


def test_edit_mode_is_restored(scene):
    monkey, _twin, cube = scene
    vl = bpy.context.view_layer
    vl.objects.active = monkey
    bpy.ops.object.mode_set(mode="EDIT")
    lightmap_uvs.unwrap_lightmaps(vl, [cube], lambda mesh, users: 128)
    assert monkey.mode == "EDIT" and vl.objects.active is monkey
    bpy.ops.object.mode_set(mode="OBJECT")
    assert "Lightmap" in cube.data.uv_layers and "Lightmap" not in monkey.data.uv_layers


def test_existing_lightmap_map_is_kept(scene):
    monkey, _twin, _cube = scene
    monkey.data.uv_layers.new(name="Lightmap")
    mine = _uv(monkey.data, "Lightmap").copy()
    assert lightmap_uvs.unwrap_lightmaps(bpy.context.view_layer, [monkey], None) == []
    assert np.array_equal(_uv(monkey.data, "Lightmap"), mine)


def test_mesh_without_faces_is_refused_before_anything_changes(scene):
    monkey, _twin, _cube = scene
    empty = bpy.data.objects.new("Edges", bpy.data.meshes.new("Edges"))
    empty.data.from_pydata([(0, 0, 0), (1, 0, 0)], [(0, 1)], [])
    bpy.context.scene.collection.objects.link(empty)
    with pytest.raises(lightmap_uvs.UnwrapError, match="'Edges'.*has no faces"):
        lightmap_uvs.unwrap_lightmaps(bpy.context.view_layer, [monkey, empty], None)
    assert "Lightmap" not in monkey.data.uv_layers
