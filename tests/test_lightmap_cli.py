"""The lightmapping flags of the command line: the whole round trip on the
room (unwrap, atlas, apply, save a copy; then changed-only) and the bad
inputs, each refused in one line with nothing written."""
import hashlib
import json
import pathlib
import subprocess
import sys

import pytest

bpy = pytest.importorskip("bpy")

from penumbra.dev import lightmap_room  # noqa: E402
from penumbra.ui import cli  # noqa: E402

LAUNCH = pathlib.Path(__file__).resolve().parents[1] / "tools" / "launch.py"


def _launch(*args):
    return subprocess.run([sys.executable, str(LAUNCH), "bake", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def room_blend(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cliroom")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    path = tmp / "room.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def test_round_trip_and_changed_only(room_blend, tmp_path):
    before = hashlib.sha256(room_blend.read_bytes()).hexdigest()
    out = tmp_path / "out"
    flags = ["--output", out, "--unwrap", "--atlas", 256, "--apply", "--save-blend", out / "baked.blend",
             "--quality", "draft", "--margin", 4, "--quiet"]
    r = _launch(room_blend, *flags)
    assert r.returncode == 0, r.stderr
    assert "1 atlas page(s) of 256²" in r.stdout
    assert (out / "Scene_atlas_shadow.1001.exr").exists() and (out / "baked.blend").exists()
    assert hashlib.sha256(room_blend.read_bytes()).hexdigest() == before  # the input is never modified
    stats = json.loads((out / "Scene_stats.json").read_text())
    assert sorted(o["name"] for o in stats["objects"]) == sorted(lightmap_room.RECEIVERS)
    # Unchanged file, changed-only: the layouts the first unwrap made are reused
    # (Smart UV Project is not repeatable run to run), so nothing is re-baked.
    assert (out / "Scene_lightmap_uvs.npz").exists()
    r = _launch(room_blend, *flags, "--changed-only")
    assert r.returncode == 0, r.stderr
    assert f"{len(lightmap_room.RECEIVERS)} receivers unchanged, not re-baked" in r.stdout
    stats = json.loads((out / "Scene_stats.json").read_text())
    assert stats["rebaked"] == [] and stats["texels"] == 0


@pytest.mark.parametrize("flags, needle", [
    (["--apply"], "--apply needs --save-blend"),
    (["--save-blend", "x2.blend"], "add --apply"),
    (["--atlas", "8"], "atlas size must be in 16.."),
    (["--apply", "--save-blend", "x.blend"], "must not be the input file"),
])
def test_bad_lightmapping_flags_exit_2(capsys, flags, needle, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    code = cli.main(["bake", "x.blend", "--output", str(tmp_path / "o"), *flags])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.strip().count("\n") == 0, err
    assert not (tmp_path / "o").exists()


def test_atlas_too_small_for_the_density_exits_1_writing_nothing(room_blend, tmp_path):
    out = tmp_path / "small"
    r = _launch(room_blend, "--output", out, "--unwrap", "--atlas", 64, "--texel-density", 100, "--quiet")
    assert r.returncode == 1 and r.stderr.strip().count("\n") == 0
    assert "needs" in r.stderr and "atlas page" in r.stderr, r.stderr
    assert not out.exists()


def test_unwrap_of_a_mesh_without_faces_exits_1(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    edges = bpy.data.objects.new("Edges", bpy.data.meshes.new("Edges"))
    edges.data.from_pydata([(0, 0, 0), (1, 0, 0)], [(0, 1)], [])
    bpy.context.scene.collection.objects.link(edges)
    blend = tmp_path / "edges.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    out = tmp_path / "o"
    r = _launch(blend, "--output", out, "--unwrap", "--objects", "Floor", "Edges", "--quiet")
    assert r.returncode == 1 and "cannot unwrap receiver 'Edges'" in r.stderr and "no faces" in r.stderr, r.stderr
    assert not out.exists()


def test_panel_settings_reach_the_request():
    import penumbra
    from penumbra.ui import properties

    bpy.ops.wm.read_factory_settings(use_empty=True)
    fresh = not hasattr(bpy.types.Scene, "penumbra")
    if fresh:
        penumbra.register()
    try:
        s = bpy.context.scene.penumbra
        s.unwrap, s.atlas_size, s.apply_materials, s.changed_only, s.fix_seams = True, 512, True, True, False
        req = properties.request_from_scene(bpy.context.scene)
    finally:
        if fresh:  # as test_ui_registration does: Blender 4.2 crashes at exit with the classes left registered
            penumbra.unregister()
    assert (req.unwrap, req.atlas_size, req.apply, req.changed_only, req.fix_seams) == (True, 512, True, True, False)
    assert req.save_blend == ""  # the panel wires the open file (Ctrl+Z undoes it); it saves no copy
