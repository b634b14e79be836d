"""Gathering Blender data: lights, occluders and receivers (pipeline/gather.py)."""
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from mathutils import Matrix  # noqa: E402

from penumbra.pipeline import blender_compat, gather  # noqa: E402


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


def dg():
    return bpy.context.evaluated_depsgraph_get()


def link(ob):
    bpy.context.scene.collection.objects.link(ob)
    return ob


def area_light(name, shape, size, size_y=None, energy=100.0, matrix=None):
    ld = bpy.data.lights.new(name, "AREA")
    ld.shape = shape
    ld.size = size
    if size_y is not None:
        ld.size_y = size_y
    ld.energy = energy
    ob = link(bpy.data.objects.new(name, ld))
    if matrix is not None:
        ob.matrix_world = matrix
    return ob


def mesh_object(name, verts, faces, materials=(), mat_index=None):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    for m in materials:
        me.materials.append(m)
    if mat_index is not None:
        me.polygons.foreach_set("material_index", mat_index)
    me.update()
    return link(bpy.data.objects.new(name, me))


def emission_material(strength, colour=(1, 1, 1)):
    mat = bpy.data.materials.new("Emit")
    nt = blender_compat.ensure_material_nodes(mat)
    nt.nodes.remove(nt.nodes["Principled BSDF"])
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = strength
    em.inputs["Color"].default_value = (*colour, 1)
    nt.links.new(em.outputs[0], nt.nodes["Material Output"].inputs["Surface"])
    return mat


def principled_material(strength, colour=(1, 1, 1)):
    mat = bpy.data.materials.new("Princ")
    p = blender_compat.ensure_material_nodes(mat).nodes["Principled BSDF"]
    p.inputs["Emission Strength"].default_value = strength
    p.inputs["Emission Color"].default_value = (*colour, 1)
    return mat


M = Matrix.Translation((1.0, 2.0, 3.0)) @ Matrix.Rotation(math.radians(90), 4, "X") @ Matrix.Scale(2.0, 4)


def test_square_and_rectangle_area_lights():
    area_light("Sq", "SQUARE", 1.0, matrix=M)
    area_light("Rect", "RECTANGLE", 1.0, 0.5, energy=50.0)
    lights = {l.name: l for l in gather.gather_lights(dg())}
    sq, rect = lights["Sq"], lights["Rect"]
    m = np.array(M)
    corners = np.array([[-0.5, -0.5, 0], [-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, -0.5, 0]])
    assert np.allclose(sq.vertices, corners @ m[:3, :3].T + m[:3, 3])
    # Emits towards local -Z: Rotation(90, X) maps -Z to +Y.
    assert np.allclose(sq.normals[0], [0, 1, 0], atol=1e-6)
    assert sq.one_sided and len(sq.faces) == 1 and len(sq.faces[0]) == 4
    assert math.isclose(sq.area, 4.0)  # 1 m square scaled by 2
    assert np.allclose(sq.radiance, 100.0 / (math.pi * 4.0))
    assert np.allclose(rect.normals[0], [0, 0, -1])
    assert np.allclose(np.ptp(rect.vertices, axis=0), [1.0, 0.5, 0.0])
    assert np.allclose(rect.radiance, 50.0 / (math.pi * 0.5))


def test_disk_light_and_units_options():
    ob = area_light("Disk", "ELLIPSE", 2.0, 1.0, energy=10.0)
    ob.data.color = (1.0, 0.5, 0.0)
    # Exposure and the normalize switch exist from Blender 4.5 (not in 4.2 to 4.4:
    # there every light is exposure 0 and normalised).
    units = blender_compat.has_light_exposure()
    if units:
        blender_compat.set_light_exposure(ob.data, 1.0)
    scale = 2.0 if units else 1.0
    (disk,) = gather.gather_lights(dg(), disk_sides=12)
    assert len(disk.faces[0]) == 12
    # Same area as the ellipse (pi/4 a b) so the power matches Cycles'.
    assert math.isclose(disk.area, math.pi / 4 * 2.0, rel_tol=1e-9)
    assert np.allclose(disk.normals[0], [0, 0, -1])
    assert np.allclose(disk.radiance[0], scale * 10 * np.array([1, 0.5, 0]) / (math.pi * disk.area))
    if units:
        ob.data.normalize = False
        (disk,) = gather.gather_lights(dg())
        assert np.allclose(disk.radiance[0], 2 * 10 * np.array([1, 0.5, 0]) / math.pi)
        assert len(disk.faces[0]) == 16
    else:
        with pytest.raises(RuntimeError, match="no exposure"):
            blender_compat.set_light_exposure(ob.data, 1.0)


def test_skipped_lights_are_reported():
    area_light("Zero", "SQUARE", 0.0)
    area_light("Dark", "SQUARE", 1.0, energy=0.0)
    pt = bpy.data.lights.new("Pt", "POINT")
    pt.energy = 0.0  # point lamps are lights (pipeline/lamps.py); a dark one is skipped like a dark area light
    link(bpy.data.objects.new("Pt", pt))
    mesh_object("DimMesh", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)], [emission_material(0.0)])
    warnings = []
    assert gather.gather_lights(dg(), warnings=warnings) == []
    text = "\n".join(warnings)
    assert "'Zero': zero area" in text and "'Dark': zero emission" in text
    assert "'Pt': zero emission" in text and "'DimMesh'" in text
    with pytest.raises(ValueError, match="disk_sides"):
        gather.gather_lights(dg(), disk_sides=2)


def test_emissive_meshes_emission_and_principled():
    tri = [(0, 0, 1), (1, 0, 1), (0, 1, 1)]
    a = mesh_object("EmitTri", tri, [(0, 1, 2)], [emission_material(4.0, (1, 0.5, 0.25))])
    a.location = (0, 0, 1)
    # Two quads sharing an edge; only material 1 (Principled, strength 2) emits.
    quads = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0), (3, 0, 0), (3, 1, 0)]
    mesh_object("Quads", quads, [(0, 1, 2, 3), (1, 4, 5, 2), (4, 6, 7, 5)],
                [principled_material(0.0), principled_material(2.0, (0.5, 1, 1))], mat_index=[1, 1, 0])
    mesh_object("Plain", tri, [(0, 1, 2)], [principled_material(0.0)])
    lights = {l.name: l for l in gather.gather_lights(dg())}
    assert set(lights) == {"EmitTri", "Quads"}
    t = lights["EmitTri"]
    assert not t.one_sided
    assert np.allclose(t.vertices, np.array(tri) + [0, 0, 1])
    assert np.allclose(t.radiance, [[4.0, 2.0, 1.0]])
    q = lights["Quads"]
    assert len(q.faces) == 2 and len(q.vertices) == 6  # unused vertices dropped
    shared = set(q.faces[0].tolist()) & set(q.faces[1].tolist())
    assert len(shared) == 2  # faces share the vertex indices of their edge
    assert np.allclose(q.radiance, [[1.0, 2.0, 2.0]] * 2)
    only = gather.gather_lights(dg(), include=["Quads"])
    assert [l.name for l in only] == ["Quads"]


def test_emissive_mesh_with_modifier_and_concave_face():
    # A concave (L-shaped) n-gon is split into triangles; modifiers apply.
    L = [(0, 0, 0), (2, 0, 0), (2, 1, 0), (1, 1, 0), (1, 2, 0), (0, 2, 0)]
    ob = mesh_object("LShape", L, [tuple(range(6))], [emission_material(1.0)])
    mod = ob.modifiers.new("arr", "ARRAY")
    mod.count = 2
    mod.relative_offset_displace = (1.5, 0, 0)
    (light,) = gather.gather_lights(dg())
    assert len(light.faces) == 8 and all(len(f) == 3 for f in light.faces)
    assert math.isclose(light.area, 6.0)


def cube(name, location=(0, 0, 0)):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=location)
    ob = bpy.context.active_object
    ob.name = name
    return ob


def test_occluders_modifiers_instances_and_visibility():
    arr = cube("Arr")
    mod = arr.modifiers.new("arr", "ARRAY")
    mod.count = 3  # three cubes along x: [-0.5, 2.5]
    no_shadow = cube("NoShadow", (0, 5, 0))
    no_shadow.visible_shadow = False
    hidden = cube("HiddenRender", (0, -5, 0))
    hidden.hide_render = True
    vp_hidden = cube("HiddenViewport", (0, -8, 0))
    vp_hidden.hide_set(True)
    # A collection instance, offset by (10, 0, 0).
    coll = bpy.data.collections.new("Inst")
    src = bpy.data.objects.new("InstCube", bpy.data.objects["Arr"].data)
    coll.objects.link(src)
    empty = link(bpy.data.objects.new("Instancer", None))
    empty.instance_type = "COLLECTION"
    empty.instance_collection = coll
    empty.location = (10, 0, 0)
    # A geometry-nodes instancer: a cube instanced on 2 points of a line at y = 20.
    host = mesh_object("GNHost", [(0, 0, 0)], [])
    host.location = (0, 20, 0)
    ng = bpy.data.node_groups.new("Inst", "GeometryNodeTree")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    out = ng.nodes.new("NodeGroupOutput")
    line = ng.nodes.new("GeometryNodeMeshLine")
    line.inputs["Count"].default_value = 2
    line.inputs["Offset"].default_value = (0, 0, 3)
    box = ng.nodes.new("GeometryNodeMeshCube")
    iop = ng.nodes.new("GeometryNodeInstanceOnPoints")
    ng.links.new(line.outputs["Mesh"], iop.inputs["Points"])
    ng.links.new(box.outputs["Mesh"], iop.inputs["Instance"])
    ng.links.new(iop.outputs["Instances"], out.inputs[0])
    host.modifiers.new("gn", "NODES").node_group = ng

    v, t = gather.gather_occluders(dg())
    assert v.dtype == np.float64 and t.shape[1] == 3
    tri_c = v[t].mean(axis=1)
    def count(lo, hi):
        return int(np.all((tri_c > lo) & (tri_c < hi), axis=1).sum())
    assert count([-1, -1, -1], [3, 1, 1]) == 36  # array modifier: 3 cubes
    # collection instance: InstCube shares the mesh but not the Array modifier
    assert count([9, -1, -1], [11, 1, 1]) == 12
    assert count([-1, 19, -1], [1, 21, 1]) == 12  # GN instance at z = 0
    assert count([-1, 19, 2], [1, 21, 4]) == 12  # GN instance at z = 3
    assert count([-1, 4, -1], [1, 6, 1]) == 0  # visible_shadow off
    assert count([-1, -6, -1], [1, -4, 1]) == 0  # hide_render
    assert count([-1, -9, -1], [1, -7, 1]) == 0  # hidden in the viewport
    assert len(t) == 36 + 12 + 24
    v2, t2 = gather.gather_occluders(dg(), exclude=["Arr", "Instancer"])
    assert len(t2) == 24


def test_receiver_uv_choice_and_normals():
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    ob = bpy.context.active_object
    ob.matrix_world = Matrix.Rotation(math.radians(30), 4, "Y") @ Matrix.Diagonal((2.0, 1.0, 3.0, 1.0))
    rec = gather.gather_receiver(dg(), ob)
    assert rec.uv_map == "UVMap" and rec.n_triangles == 2
    assert rec.uv.shape == (2, 3, 2) and rec.positions.shape == (2, 3, 3) and rec.normals.shape == (2, 3, 3)
    p = rec.positions
    n_geo = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n_geo /= np.linalg.norm(n_geo, axis=1)[:, None]
    assert np.allclose(rec.normals, n_geo[:, None, :])  # inverse transpose, unit length
    me = ob.data
    me.uv_layers.new(name="Second")
    me.uv_layers["Second"].active_render = True
    assert gather.gather_receiver(dg(), ob).uv_map == "Second"
    me.uv_layers.new(name="Lightmap")
    assert gather.gather_receiver(dg(), ob).uv_map == "Lightmap"
    assert gather.gather_receiver(dg(), ob, uv_map="UVMap").uv_map == "UVMap"
    with pytest.raises(ValueError, match="no UV map 'Nope'"):
        gather.gather_receiver(dg(), ob, uv_map="Nope")


def test_receiver_errors():
    empty = link(bpy.data.objects.new("Empty", None))
    with pytest.raises(ValueError, match="'Empty' is not a mesh"):
        gather.gather_receiver(dg(), empty)
    nouv = mesh_object("NoUV", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    with pytest.raises(ValueError, match="'NoUV' has no UV map"):
        gather.gather_receiver(dg(), nouv)
    bad = mesh_object("Degen", [(0, 0, 0), (1, 0, 0), (0, 1, 0), (2, 0, 0)], [(0, 1, 2), (0, 1, 3)])
    bad.data.uv_layers.new(name="UVMap")
    with pytest.raises(ValueError, match="'Degen': 1 of 2 triangles have zero area"):
        gather.gather_receiver(dg(), bad)
    assert gather.gather_receiver(dg(), bad, drop_degenerate=True).n_triangles == 1


def test_scene_scale():
    assert math.isclose(gather.scene_scale([[0, 0, 0], [3, 4, 0]]), 5.0)
    assert gather.scene_scale(np.zeros((0, 3))) == 1.0


@pytest.mark.parametrize("light", ["triangle", "square"])
def test_fig7_demo_scene(light):
    from penumbra.dev import demo
    from penumbra.dev.procedural_scenes import fig7_scene

    demo.build_fig7_scene(light)
    warnings = []
    (l,) = gather.gather_lights(dg(), warnings=warnings)
    assert warnings == [] and l.one_sided == (light == "square")
    spec = fig7_scene(light)
    assert np.allclose(l.normals[0], [0, 0, -1])
    # The gathered light is the procedural one: same corners, same radiance.
    assert np.allclose(np.sort(l.vertices, axis=0), np.sort(spec.light.vertices, axis=0), atol=1e-5)
    assert np.allclose(l.radiance, spec.light.radiance, rtol=1e-5)
    top = spec.light.vertices[:, 2].min()
    rec = gather.gather_receiver(dg(), bpy.data.objects["Floor"])
    assert rec.uv_map == "Lightmap" and rec.uv.min() == 0.0 and rec.uv.max() == 1.0
    hulls = demo.fig7_occluder_hulls()
    assert len(hulls) == 3
    for h in hulls:  # resting on (or just above) the floor, below the light
        assert -1e-6 <= h[:, 2].min() < 0.05 and h[:, 2].max() < top
    v, t = gather.gather_occluders(dg())
    # Floor + 3 objects, and the glowing triangle itself (Blender's default:
    # it casts shadows); an area lamp is never an occluder.
    light_tris = 1 if light == "triangle" else 0
    assert len(t) == 128 + light_tris + sum(len(ob.data.loop_triangles) for ob in bpy.data.objects
                                            if ob.name in demo.OCCLUDERS)


def test_emissive_mesh_with_non_convex_quad_and_star_face():
    # PolygonLight refuses non-convex and self-intersecting faces (Section 4
    # needs a convex quad: case (d) tests the diagonals' crossing), so the
    # gatherer must split them: a dart-shaped quad and a pentagram become
    # triangles, a convex quad stays whole.
    dart = [(0, 0, 0), (2, 1, 0), (0, 2, 0), (0.8, 1, 0)]  # reflex corner at (0.8, 1)
    star = [(np.cos(a) + 5, np.sin(a), 0) for a in np.pi / 2 + 4 * np.pi / 5 * np.arange(5)]
    square = [(10, 0, 0), (11, 0, 0), (11, 1, 0), (10, 1, 0)]
    mesh_object("Dart", dart + star + square, [(0, 1, 2, 3), tuple(range(4, 9)), (9, 10, 11, 12)],
                [emission_material(1.0)])
    (light,) = gather.gather_lights(dg())
    sizes = sorted(len(f) for f in light.faces)
    assert sizes.count(4) == 1 and all(s == 3 for s in sizes if s != 4)
    assert len(sizes) == 1 + 2 + 3  # the square; the dart's 2 triangles; the star's 3
    assert math.isclose(sum(light.areas[i] for i, f in enumerate(light.faces) if len(f) == 4), 1.0)
