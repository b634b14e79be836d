"""Bad input (issues 3 and 4): every case gets a clear message naming the
problem (and the object), is refused by ``BakeJob`` before any work with
nothing written, no folder made, no Image datablock made or changed and the
scene's objects and meshes untouched, and is reported by the panel's
``precheck`` (ERROR, or WARNING for overlapping UVs and hidden receivers)
before any bake. Overlapping UVs and hidden receivers still bake, with a
warning (the overlap one carrying the percentage).

"Not writable" as root: permission bits do not stop root, so the output
folder is made unusable by putting it under a regular FILE (always run); a
chmod 0o555 folder is tried as well and skipped only when a file can still
be created in it (running as root).
"""
import math
import os
import re

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from penumbra.pipeline import blender_compat  # noqa: E402
from penumbra.pipeline import precheck as precheck_module  # noqa: E402
from penumbra.pipeline.job import IMAGE_TAG  # noqa: E402
from penumbra.pipeline.lightmap_job import BakeError, BakeJob  # noqa: E402
from penumbra.pipeline.precheck import precheck  # noqa: E402
from penumbra.pipeline.request import MAX_RESOLUTION, BakeRequest  # noqa: E402

SQUARE_UV = ((0, 0), (1, 0), (1, 1), (0, 1))
GUARD_IMAGE = "Penumbra Floor shadow"  # the Image a bake of "Floor" would write


@pytest.fixture(autouse=True)
def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.fixture
def out(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    return d


# -- scene pieces -------------------------------------------------------------

def link(ob):
    bpy.context.scene.collection.objects.link(ob)
    return ob


def receiver(name="Floor", verts=None, faces=None, uvs=None, uv=True):
    """A mesh (default: a 2 x 2 m quad at z = 0) with UV map "Lightmap"
    (one UV per loop, in face-corner order; default: the unit square)."""
    verts = verts or [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]
    faces = faces or [(0, 1, 2, 3)]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    if uv:
        layer = me.uv_layers.new(name="Lightmap")
        uvs = uvs or SQUARE_UV * len(faces)
        for loop, c in zip(layer.uv, uvs):
            loop.vector = c
    return link(bpy.data.objects.new(name, me))


def area_light(name="Key", size=1.0, energy=100.0, colour=(1, 1, 1), location=(0, 0, 2)):
    ld = bpy.data.lights.new(name, "AREA")
    ld.size = size
    ld.energy = energy
    ld.color = colour
    ob = link(bpy.data.objects.new(name, ld))
    ob.location = location  # default orientation emits down (-Z)
    return ob


def emissive_mesh(name="Glow", verts=None, strength=5.0):
    verts = verts or [(-0.5, -0.5, 2), (0.5, -0.5, 2), (0.5, 0.5, 2), (-0.5, 0.5, 2)]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], [tuple(range(len(verts)))])
    mat = bpy.data.materials.new(name + "Mat")
    nt = blender_compat.ensure_material_nodes(mat)
    for node in list(nt.nodes):
        if node.type != "OUTPUT_MATERIAL":
            nt.nodes.remove(node)
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = strength
    nt.links.new(em.outputs["Emission"], next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL").inputs["Surface"])
    me.materials.append(mat)
    return link(bpy.data.objects.new(name, me))


def guard_image():
    """A Penumbra-made Image where the bake would write, with known pixels:
    a refused bake must leave it exactly as it is."""
    img = bpy.data.images.new(GUARD_IMAGE, 4, 4, float_buffer=True)
    img.pixels.foreach_set(np.linspace(0.0, 1.0, 64, dtype=np.float32))
    img[IMAGE_TAG] = True
    return img


def request(out=None, **kw):
    base = dict(objects=["Floor"], resolution=16, margin=1, chunk_points=64,
                output_dir=str(out) if out is not None else "", write_images=True)
    base.update(kw)
    return BakeRequest(**base)


# -- what must not change --------------------------------------------------

def snapshot():
    def mesh_state(me):
        co = np.empty(len(me.vertices) * 3)
        me.vertices.foreach_get("co", co)
        uvs = []
        for layer in me.uv_layers:
            a = np.empty(len(layer.uv) * 2)
            layer.uv.foreach_get("vector", a)
            uvs.append((layer.name, a.tobytes()))
        return (me.name, len(me.vertices), len(me.polygons), len(me.loops), co.tobytes(), tuple(uvs))

    def image_state(img):
        px = np.empty(len(img.pixels), np.float32)
        img.pixels.foreach_get(px)
        return (img.name, tuple(img.size), px.tobytes(), bool(img.get(IMAGE_TAG)))

    return {
        "objects": sorted((o.name, o.type, o.data.name if o.data else None) for o in bpy.data.objects),
        "scene_objects": sorted(o.name for o in bpy.context.scene.objects),
        "meshes": sorted(mesh_state(me) for me in bpy.data.meshes),
        "lights": sorted((l.name, l.type, l.energy, getattr(l, "size", None)) for l in bpy.data.lights),
        "images": sorted(image_state(i) for i in bpy.data.images),
        "filepath": bpy.data.filepath,
    }


def folder_state(path):
    path = str(path)
    if not os.path.exists(path):
        return None
    if not os.path.isdir(path):
        return ("file", os.path.getsize(path))
    return sorted(os.listdir(path))


def has(message, *fragments):
    return all(f.lower() in message.lower() for f in fragments)


def refused(req, job_says, precheck_says, severity="ERROR", watch=None):
    """Run ``precheck`` then ``BakeJob`` on ``req``: precheck must report a
    ``severity`` line containing every fragment of ``precheck_says`` (before
    the bake) and BakeJob must raise a BakeError containing every fragment of
    ``job_says``; neither may change the scene, Images or folders. ``watch``:
    extra paths whose state must stay the same (the output folder always is).
    Returns (precheck lines, BakeError message)."""
    guard_image()
    bpy.context.view_layer.update()
    scene = bpy.context.scene
    watched = [p for p in [req.output_dir, *(watch or [])] if p and not p.startswith("//")]
    before, folders = snapshot(), [folder_state(p) for p in watched]
    checks = precheck(scene, req)
    assert snapshot() == before, "precheck changed the scene"
    assert any(sev == severity and has(m, *precheck_says) for sev, m in checks), checks
    with pytest.raises(BakeError) as exc:
        BakeJob(bpy.context, req)
    message = str(exc.value)
    assert has(message, *job_says), message
    assert "\n" not in message
    assert snapshot() == before, "a refused bake changed the scene or an Image"
    assert [folder_state(p) for p in watched] == folders, "a refused bake wrote or made something"
    return checks, message


def errors(checks):
    return [m for sev, m in checks if sev == "ERROR"]


# -- a good scene bakes: the refusals below come from the bad input alone ----

def test_good_scene_passes_precheck_and_bakes(out):
    receiver()
    area_light()
    req = request(out)
    assert precheck(bpy.context.scene, req) == []
    outcome = BakeJob(bpy.context, req).run()
    assert outcome.warnings == [] and sorted(os.listdir(out)) == ["Floor_shadow.exr", "Scene_stats.json"]


# -- lights -----------------------------------------------------------------

def test_no_lights(out):
    receiver()
    point = bpy.data.lights.new("Bulb", "POINT")
    point.energy = 0.0  # a point lamp is a light, but a dark one is skipped
    link(bpy.data.objects.new("Bulb", point))
    checks, _ = refused(request(out), ["no lights found", "area light"], ["no lights"])
    assert any(sev == "WARNING" and has(m, "'Bulb'", "zero emission") for sev, m in checks), checks


def test_hidden_light_is_no_light(out):
    receiver()
    area_light().hide_set(True)  # the viewport depsgraph leaves it out
    refused(request(out), ["no lights found"], ["no lights"])


def _zero_size(ob):
    ob.data.size = 0.0


def _zero_scale(ob):
    ob.scale = (0.0, 0.0, 0.0)


@pytest.mark.parametrize("make_flat", [_zero_size, _zero_scale], ids=["size0", "scale0"])
def test_zero_area_area_light(out, make_flat):
    receiver()
    make_flat(area_light())
    checks, _ = refused(request(out), ["no lights found", "zero-area"], ["no lights"])
    assert any(sev == "WARNING" and has(m, "'Key'", "zero area") for sev, m in checks), checks
    # Asked for by name, the refusal names it.
    refused(request(out, lights=["Key"]), ["'Key'", "non-zero area"], ["'Key'", "zero area"], severity="WARNING")


def test_zero_area_emissive_mesh(out):
    receiver()
    emissive_mesh(verts=[(-0.5, 0, 2), (0.0, 0, 2), (0.5, 0, 2)])  # a collinear triangle
    checks, _ = refused(request(out), ["no lights found", "zero-area"], ["no lights"])
    assert any(sev == "WARNING" and has(m, "'Glow'", "zero area") for sev, m in checks), checks


@pytest.mark.parametrize("kind", ["energy0", "black", "mesh_strength0"])
def test_zero_emission_light(out, kind):
    receiver()
    if kind == "energy0":
        name = area_light(energy=0.0).name
    elif kind == "black":
        name = area_light(colour=(0, 0, 0)).name
    else:
        name = emissive_mesh(strength=0.0).name
    checks, _ = refused(request(out), ["no lights found", "zero-strength"], ["no lights"])
    assert any(sev == "WARNING" and has(m, f"'{name}'", "zero") for sev, m in checks), checks
    refused(request(out, lights=[name]), [f"'{name}'", "emission"], [f"'{name}'", "zero"], severity="WARNING")


def test_zero_area_light_is_named_without_a_light_list(out):
    receiver()
    area_light(size=0.0)
    refused(request(out), ["'Key'"], ["'Key'"], severity="WARNING")


def test_unusable_light_next_to_a_good_one_only_warns(out):
    receiver()
    area_light()
    area_light("Dead", energy=0.0, location=(1, 0, 2))
    checks = precheck(bpy.context.scene, request(out))
    assert errors(checks) == [] and any(has(m, "'Dead'", "zero emission") for _, m in checks), checks
    job = BakeJob(bpy.context, request(out))
    assert [l.name for l in job.lights] == ["Key"]
    assert any(has(w, "'Dead'", "zero emission") for w in job.warnings), job.warnings


# -- receivers ----------------------------------------------------------------

def test_receiver_without_uv_map(out):
    receiver(uv=False)
    area_light()
    refused(request(out), ["'Floor'", "no UV map"], ["'Floor'", "no UV map"])


def test_receiver_without_the_chosen_uv_map(out):
    receiver()
    area_light()
    refused(request(out, uv_map="Bake"), ["'Floor'", "no UV map 'Bake'"], ["'Floor'", "no UV map 'Bake'"])


def test_uvs_outside_unit_square(out):
    receiver(uvs=((0, 0), (2, 0), (2, 1), (0, 1)))
    area_light()
    refused(request(out), ["'Floor'", "outside [0, 1]", "'Lightmap'"], ["'Floor'", "outside [0, 1]"])


def _overlapping_receiver():
    # Two side-by-side quads, both mapped onto the whole unit square.
    verts = [(-1, -1, 0), (0, -1, 0), (0, 1, 0), (-1, 1, 0), (0, -1, 0), (1, -1, 0), (1, 1, 0), (0, 1, 0)]
    return receiver(verts=verts, faces=[(0, 1, 2, 3), (4, 5, 6, 7)], uvs=SQUARE_UV * 2)


def _percent(message):
    m = re.search(r"(\d+(?:\.\d+)?)%", message)
    assert m, message
    return float(m.group(1))


def test_overlapping_uvs_warn_with_percentage_and_still_bake(out):
    _overlapping_receiver()
    area_light()
    req = request(out)
    checks = precheck(bpy.context.scene, req)  # before the bake
    assert errors(checks) == [], checks
    warned = [m for sev, m in checks if sev == "WARNING" and has(m, "'Floor'", "overlapping UVs", "'Lightmap'")]
    assert len(warned) == 1, checks
    outcome = BakeJob(bpy.context, req).run()
    baked = [w for w in outcome.warnings if has(w, "'Floor'", "overlapping UVs")]
    assert len(baked) == 1, outcome.warnings
    assert 50.0 < _percent(baked[0]) <= 100.0  # about all of them: the two quads share the square
    assert abs(_percent(warned[0]) - _percent(baked[0])) < 10.0  # the coarse estimate agrees
    assert "Floor_shadow.exr" in os.listdir(out) and GUARD_IMAGE in bpy.data.images
    assert any(has(w, "overlapping UVs") for w in outcome.stats["warnings"])


def test_precheck_overlap_estimate_follows_the_uvs(out):
    ob = _overlapping_receiver()
    area_light()
    req = request(out)
    assert any(has(m, "overlapping UVs") for _, m in precheck(bpy.context.scene, req))
    assert precheck(bpy.context.scene, req) == precheck(bpy.context.scene, req)  # cached, same answer
    layer = ob.data.uv_layers["Lightmap"]
    halves = [(0, 0), (0.5, 0), (0.5, 1), (0, 1), (0.5, 0), (1, 0), (1, 1), (0.5, 1)]
    for loop, c in zip(layer.uv, halves):
        loop.vector = c
    assert precheck(bpy.context.scene, req) == []


def test_hidden_receiver_warns_and_still_bakes(out):
    receiver().hide_set(True)
    area_light()
    req = request(out)
    checks = precheck(bpy.context.scene, req)
    assert errors(checks) == [] and any(sev == "WARNING" and has(m, "'Floor'", "hidden") for sev, m in checks), checks
    outcome = BakeJob(bpy.context, req).run()
    assert any(has(w, "hidden", "Floor") for w in outcome.warnings), outcome.warnings
    assert "Floor_shadow.exr" in os.listdir(out)


def _curve(name):
    cu = bpy.data.curves.new(name, "CURVE")
    cu.splines.new("POLY").points.add(1)
    return link(bpy.data.objects.new(name, cu))


def _empty(name):
    return link(bpy.data.objects.new(name, None))


def _camera(name):
    return link(bpy.data.objects.new(name, bpy.data.cameras.new(name)))


@pytest.mark.parametrize("make, kind", [(_empty, "empty"), (_curve, "curve"), (_camera, "camera")],
                         ids=["empty", "curve", "camera"])
def test_non_mesh_receiver(out, make, kind):
    receiver()
    area_light()
    make("Thing")
    refused(request(out, objects=["Floor", "Thing"]), ["'Thing'", kind, "not a mesh"], ["'Thing'", "not a mesh"])


def test_light_chosen_as_receiver(out):
    receiver()
    area_light()
    refused(request(out, objects=["Key"]), ["'Key'", "light", "not a mesh"], ["'Key'", "not a mesh"])


def test_missing_receiver_and_no_receivers(out):
    receiver()
    area_light()
    refused(request(out, objects=["Gone"]), ["no object named 'Gone'"], ["'Gone'"])
    refused(request(out, objects=[]), ["no receivers"], ["no receivers"])


def test_zero_area_triangle(out):
    # The quad plus a degenerate (collinear) triangle with UVs inside [0, 1].
    verts = [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0), (0, 0, 0), (0.5, 0, 0), (1, 0, 0)]
    uvs = SQUARE_UV + ((0.1, 0.1), (0.2, 0.1), (0.3, 0.1))
    receiver(verts=verts, faces=[(0, 1, 2, 3), (4, 5, 6)], uvs=uvs)
    area_light()
    refused(request(out), ["'Floor'", "zero area"], ["'Floor'", "zero area"])


def _nan_vertex(ob):
    ob.data.vertices[0].co = (math.nan, 0.0, 0.0)


def _nan_uv(ob):
    ob.data.uv_layers["Lightmap"].uv[0].vector = (math.nan, 0.5)


@pytest.mark.parametrize("spoil", [_nan_vertex, _nan_uv], ids=["vertex", "uv"])
def test_nan_receiver_is_refused_with_nothing_written(out, spoil):
    """The safety half of the NaN case (passes today): refused before any
    work, nothing written or changed, and precheck names it."""
    spoil(receiver())
    area_light()
    guard_image()
    bpy.context.view_layer.update()
    before, listing = snapshot(), folder_state(out)
    checks = precheck(bpy.context.scene, request(out))
    assert any(sev == "ERROR" and has(m, "'Floor'", "NaN") for sev, m in checks), checks
    with pytest.raises((BakeError, ValueError)):
        BakeJob(bpy.context, request(out))
    assert snapshot() == before and folder_state(out) == listing


def test_nan_uv_message(out):
    _nan_uv(receiver())
    area_light()
    refused(request(out), ["'Floor'", "NaN"], ["'Floor'", "NaN"])


def test_nan_vertex_message(out):
    _nan_vertex(receiver())
    area_light()
    refused(request(out), ["'Floor'", "NaN"], ["'Floor'", "NaN"])


# -- request values -----------------------------------------------------------

@pytest.mark.parametrize("res", [0, -4, MAX_RESOLUTION + 1])
def test_resolution_out_of_range(out, res):
    receiver()
    area_light()
    refused(request(out, resolution=res), ["resolution", str(MAX_RESOLUTION), str(res)],
            ["resolution", str(MAX_RESOLUTION)])


def test_per_object_resolution_out_of_range(out):
    receiver()
    area_light()
    refused(request(out, resolutions={"Floor": 0}), ["'Floor'", "resolution"], ["'Floor'", "resolution"])


@pytest.mark.parametrize("value", [1.0, -0.01, float("nan")])
def test_light_threshold_out_of_range(out, value):
    receiver()
    area_light()
    refused(request(out, light_threshold=value), ["light threshold", "[0, 1)"], ["light threshold"])


def test_largest_resolution_is_accepted_by_precheck(out):
    receiver()
    area_light()
    assert errors(precheck(bpy.context.scene, request(out, resolution=MAX_RESOLUTION))) == []


# -- output folder ------------------------------------------------------------

def test_output_folder_missing(tmp_path):
    receiver()
    area_light()
    missing = tmp_path / "missing"
    refused(request(missing), [str(missing), "does not exist"], [str(missing), "does not exist"])
    assert not missing.exists()


def test_output_folder_under_a_file_is_not_writable(tmp_path):
    """Root can write anywhere, so "not writable" is a folder that would
    have to be made inside a regular file (and a file given as the folder)."""
    receiver()
    area_light()
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    target = blocker / "out"
    refused(request(target, create_output_dir=True), [str(blocker), "not a folder", "needed to create"],
            [str(blocker), "not a folder"], watch=[str(blocker)])
    refused(request(target), [str(target), "does not exist"], [str(target), "does not exist"], watch=[str(blocker)])
    refused(request(blocker), [str(blocker), "not a folder"], [str(blocker), "not a folder"])
    assert blocker.read_text() == "not a folder"


def test_output_folder_read_only(tmp_path):
    receiver()
    area_light()
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    try:
        try:  # permission bits do not stop root
            (ro / "probe").write_text("x")
            (ro / "probe").unlink()
            pytest.skip("a read-only folder is writable here (running as root)")
        except PermissionError:
            pass
        refused(request(ro), [str(ro), "not writable"], [str(ro), "not writable"])
        refused(request(ro / "sub", create_output_dir=True), [str(ro), "not writable"], [str(ro), "not writable"],
                watch=[str(ro)])
    finally:
        os.chmod(ro, 0o755)


def test_missing_folder_that_can_be_made_is_fine(tmp_path):
    receiver()
    area_light()
    req = request(tmp_path / "new" / "deeper", create_output_dir=True)
    assert errors(precheck(bpy.context.scene, req)) == []
    BakeJob(bpy.context, req)
    assert not (tmp_path / "new").exists()  # made only when the bake finishes


def test_relative_output_folder_needs_a_saved_file(tmp_path):
    receiver()
    area_light()
    assert bpy.data.filepath == ""
    refused(request(None, output_dir="//bakes"), ["'//bakes'", "not saved"], ["save the .blend", "relative"])
    assert not os.path.exists(os.path.join(os.getcwd(), "bakes"))
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    assert errors(precheck(bpy.context.scene, request(None, output_dir="//"))) == []
    (tmp_path / "bakes").mkdir()
    assert errors(precheck(bpy.context.scene, request(None, output_dir="//bakes"))) == []


def test_precheck_writes_nothing_to_the_output_folder(tmp_path):
    receiver()
    area_light()
    target = tmp_path / "made_at_finish"
    precheck(bpy.context.scene, request(target, create_output_dir=True))
    precheck(bpy.context.scene, request(tmp_path))
    assert sorted(os.listdir(tmp_path)) == []


def test_precheck_module_cache_is_bounded():
    receiver()
    area_light()
    for res in range(1, 2 * precheck_module._PRECHECK_CACHE_SIZE + 2):
        precheck(bpy.context.scene, request(None, resolution=res))
    assert len(precheck_module._precheck_cache) <= precheck_module._PRECHECK_CACHE_SIZE


def test_light_faces_must_be_convex():
    # The core works on convex faces only (Section 4: case (d) tests the
    # diagonals' crossing, which a non-convex quad does not contain).
    from penumbra.core.light import PolygonLight
    dart = np.array([[0, 0, 0], [2, 1, 0], [0, 2, 0], [0.8, 1, 0]], float)
    with pytest.raises(ValueError, match="face 0 is not convex"):
        PolygonLight("dart", dart, (np.arange(4),), np.ones(3))
    a = np.pi / 2 + 4 * np.pi / 5 * np.arange(5)
    star = np.stack([np.cos(a), np.sin(a), np.zeros(5)], axis=1)
    with pytest.raises(ValueError, match="face 0 is self-intersecting"):
        PolygonLight("star", star, (np.arange(5),), np.ones(3))
    # Convex, either orientation, and with a collinear (zero-turn) vertex: accepted.
    sq = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0]], float)
    assert PolygonLight("sq", sq, (np.arange(5),), np.ones(3)).area == pytest.approx(4.0)
    assert PolygonLight("sq", sq[::-1], (np.arange(5),), np.ones(3)).area == pytest.approx(4.0)
    # The tolerance is relative to the face's size: a 50 m face whose edge
    # vertex sits 1e-10 m inside the edge (rounding) is convex.
    big = sq * 25.0
    big[1, 1] = 1e-10
    assert PolygonLight("big", big, (np.arange(5),), np.ones(3)).area == pytest.approx(2500.0)


def test_light_indices_and_spread_are_checked():
    from penumbra.core.light import PolygonLight
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    for face in ([0, 1, 3], [0, 1, -1], [0, 1, 1], [0, 1]):
        with pytest.raises(ValueError, match="invalid vertex indices"):
            PolygonLight("tri", tri, (np.array(face),), np.ones(3))
    for spread in (0.0, -0.5, 3.2, "wide"):
        with pytest.raises(ValueError, match=r"spread must be an angle in \(0, 180\] degrees"):
            PolygonLight("tri", tri, (np.arange(3),), np.ones(3), spread=spread)
    assert PolygonLight("tri", tri, (np.arange(3),), np.ones(3), spread=np.pi + 1e-10).spread == np.pi


# -- point, spot and sun lamps ---------------------------------------------

def lamp(kind, name="Bulb", energy=100.0, location=(0, 0, 2), rotation=(0, 0, 0), **props):
    ld = bpy.data.lights.new(name, kind)
    ld.energy = energy
    for k, v in props.items():
        setattr(ld, k, v)
    ob = link(bpy.data.objects.new(name, ld))
    ob.location = location
    ob.rotation_euler = rotation
    return ob


@pytest.mark.parametrize("kind", ["POINT", "SPOT", "SUN"])
def test_dark_lamp_is_skipped_with_a_message(out, kind):
    receiver()
    lamp(kind, energy=0.0)
    checks, message = refused(request(out), ["no lights found", "'Bulb'", "zero emission"], ["no lights"])
    assert any(sev == "WARNING" and has(m, "'Bulb'", "zero emission") for sev, m in checks), checks


@pytest.mark.parametrize("kind", ["POINT", "SPOT", "SUN"])
def test_lamp_with_a_nan_transform_is_refused(out, kind):
    receiver()
    ob = lamp(kind)
    ob.location = (float("nan"), 0.0, 2.0)
    refused(request(out), ["'Bulb'", "NaN"], ["'Bulb'", "NaN"])


@pytest.mark.parametrize("kind, props", [("POINT", dict(shadow_soft_size=0.0)),
                                         ("SPOT", dict(shadow_soft_size=0.0, spot_size=0.0)),
                                         ("SUN", dict(angle=0.0))])
def test_hard_lamps_and_the_smallest_spot_bake(out, kind, props):
    """Radius 0 (or a sun angle of 0) is a hard shadow, not an error; a spot of
    size 0 is clamped by Blender to its 1 degree minimum."""
    receiver()
    ob = lamp(kind, **props)
    if kind == "SPOT":
        assert ob.data.spot_size > 0.0
    req = request(out)
    assert errors(precheck(bpy.context.scene, req)) == []
    outcome = BakeJob(bpy.context, req).run()
    assert outcome.warnings == [] and "Floor_shadow.exr" in os.listdir(out)


def test_sun_below_the_horizon_bakes_with_a_warning(out):
    receiver()
    area_light()
    lamp("SUN", rotation=(math.pi, 0.0, 0.0))  # shines upwards
    outcome = BakeJob(bpy.context, request(out)).run()
    assert any(has(w, "'Bulb'", "below the horizon") for w in outcome.warnings), outcome.warnings


def test_stats_say_how_each_light_is_integrated(out):
    receiver()
    area_light()
    lamp("SPOT", name="Spot", shadow_soft_size=0.1)
    outcome = BakeJob(bpy.context, request(out)).run()
    kinds = outcome.stats["light_kinds"]
    assert kinds["Key"].endswith("Lambert (uniform emission)")
    assert kinds["Spot"] == "spot, soft falloff, radius 0.1 m"
