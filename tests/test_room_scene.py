"""The room benchmark's scene (bench/room_scene.py) is built as a user builds one.

Checks what the benchmark claims about it: a ``Lightmap`` UV map next to the
default one on each receiver, Blender's default shadow visibility on the
glowing screen, an unapplied Subdivision Surface modifier, 24 stools sharing
one mesh, objects resting on each other, and that Penumbra finds its three
lights (two area lights and the screen).
"""
import pathlib
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "bench"))
import room_scene  # noqa: E402

from penumbra.pipeline import gather  # noqa: E402


def _low_high(ob):
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    me = ev.to_mesh()
    z = [(ev.matrix_world @ v.co).z for v in me.vertices]
    ev.to_mesh_clear()
    return min(z), max(z)


def test_room_is_built_as_a_user_would():
    names = room_scene.build_room()
    assert names == ["Floor", "Wall", "TableTop"]
    for n in names:
        uv = bpy.data.objects[n].data.uv_layers
        assert [u.name for u in uv] == ["UVMap", "Lightmap"]
        a = np.empty(len(uv["Lightmap"].data) * 2)
        uv["Lightmap"].data.foreach_get("uv", a)
        assert a.min() >= 0.0 and a.max() <= 1.0
    screen = bpy.data.objects["Screen"]
    assert screen.visible_shadow  # Blender's default, left as it is
    suz = bpy.data.objects["Suzanne"]
    assert [m.type for m in suz.modifiers] == ["SUBSURF"] and suz.modifiers[0].levels == 2
    assert len(suz.data.polygons) == 500  # the modifier is not applied
    stools = [o for o in bpy.data.objects if o.name.startswith("Stool.")]
    assert len(stools) == 24 and len({o.data.name for o in stools}) == 1
    top = room_scene.TABLE["top"]
    for i in range(4):
        lo, hi = _low_high(bpy.data.objects[f"TableLeg.{i}"])
        assert abs(lo) < 1e-6 and abs(hi - (top - room_scene.TABLE["thickness"])) < 1e-6
    for n in ("Suzanne", "Torus"):
        assert abs(_low_high(bpy.data.objects[n])[0] - top) < 1e-5
    assert abs(_low_high(stools[0])[0]) < 1e-6
    lights = gather.gather_lights(bpy.context.evaluated_depsgraph_get())
    assert sorted(lt.name for lt in lights) == ["DiskLight", "RectLight", "Screen"]
