"""The headless command: flags -> BakeRequest, exit codes and messages."""
import pathlib
import subprocess
import sys

import bpy

import pytest

import penumbra
from penumbra.ui import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "tools" / "launch.py"

ALL_FLAGS = [
    "--output", "--scene", "--objects", "--lights", "--mode", "--per-light", "--camera", "--resolution",
    "--texel-density", "--uv-map", "--margin", "--quality", "--epsilon", "--nu", "--mu", "--seed", "--light-threshold",
    "--backend", "--workers", "--format", "--half", "--overwrite", "--stats", "--quiet",
]


@pytest.fixture(scope="module")
def scene():
    fresh = not hasattr(bpy.types.Scene, "penumbra")
    if fresh:
        penumbra.register()
    sc = bpy.context.scene
    made = []
    for name, uv in (("CliFloor", "Lightmap"), ("CliWall", "Lightmap"), ("CliPlain", "UVMap")):
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
        mesh.uv_layers.new(name=uv)
        ob = bpy.data.objects.new(name, mesh)
        sc.collection.objects.link(ob)
        made.append(ob)
    yield sc
    for ob in made:
        mesh = ob.data
        bpy.data.objects.remove(ob)
        bpy.data.meshes.remove(mesh)
    if fresh:
        penumbra.unregister()


def req(scene, *flags):
    return cli.request_from_args(cli.parse_args(["x.blend", "--output", "/tmp/o", *flags]), scene)


def test_every_flag_maps_into_request(scene, tmp_path):
    r = req(scene, "--objects", "A", "B", "--lights", "L1", "L2", "--mode", "irradiance", "--per-light",
            "--resolution", "256", "--uv-map", "Bake", "--quality", "high", "--epsilon", "0.07", "--nu", "0.3",
            "--mu", "0.4", "--seed", "9", "--format", "exr", "--half", "--overwrite", "--stats",
            str(tmp_path / "s.json"), "--camera", "--backend", "bvh", "--margin", "4",
            "--light-threshold", "0.02", "--workers", "3")
    assert r.objects == ["A", "B"] and r.lights == ["L1", "L2"]
    assert r.mode == "irradiance" and r.per_light and r.resolution == 256 and r.texel_density == 0.0
    assert r.uv_map == "Bake" and r.quality == "high" and (r.epsilon, r.nu, r.mu) == (0.07, 0.3, 0.4)
    assert r.seed == 9 and r.file_format == "exr" and r.half_float and r.overwrite
    assert r.stats_path == str(tmp_path / "s.json") and r.camera and r.backend == "bvh" and r.margin == 4
    assert r.output_dir == "/tmp/o" and r.write_images is False and r.light_threshold == 0.02 and r.workers == 3
    r = req(scene, "--texel-density", "20", "--format", "PNG", "--quality", "draft")
    assert r.texel_density == 20.0 and r.file_format == "png"
    assert r.quality == "draft" and r.epsilon is None and r.nu is None and r.mu is None  # the preset's values
    r = req(scene, "--quality", "paper")
    assert r.quality == "paper" and r.epsilon is None


def test_defaults_come_from_scene(scene):
    r = req(scene)
    assert [o for o in r.objects if o.startswith("Cli")] == ["CliFloor", "CliWall"]  # "Lightmap" UV map
    assert "CliPlain" not in r.objects
    assert r.lights is None and r.mode == "shadow" and r.quality == "standard"
    assert (r.epsilon, r.nu, r.mu) == (0.01, 0.25, 0.333)
    plain = req(scene, "--uv-map", "UVMap").objects
    assert "CliPlain" in plain and "CliFloor" not in plain
    coll = bpy.data.collections.new("CliColl")
    scene.collection.children.link(coll)
    coll.objects.link(bpy.data.objects["CliWall"])
    try:
        scene.penumbra.receivers_source = "COLLECTION"
        scene.penumbra.receivers_collection = coll
        assert req(scene).objects == ["CliWall"]
    finally:
        scene.penumbra.property_unset("receivers_source")
        scene.penumbra.property_unset("receivers_collection")
        bpy.data.collections.remove(coll)


@pytest.mark.parametrize("flags, needle", [
    (["--resolution", "0"], "resolution"),
    (["--resolution", "16385"], "resolution"),
    (["--resolution", "abc"], "resolution"),
    (["--epsilon", "0"], "epsilon"),
    (["--epsilon", "1.5"], "epsilon"),
    (["--nu", "1"], "nu"),
    (["--mu", "-0.1"], "mu"),
    (["--seed", "-1"], "seed"),
    (["--seed", str(2 ** 64)], "seed"),
    (["--light-threshold", "1"], "light-threshold"),
    (["--light-threshold", "-0.1"], "light-threshold"),
    (["--margin", "-2"], "margin"),
    (["--texel-density", "0"], "texel-density"),
    (["--mode", "bogus"], "mode"),
    (["--quality", "ultra"], "quality"),
    (["--backend", "optix"], "backend"),
    (["--format", "tiff"], "format"),
    (["--format", "png", "--half"], "--half"),
    (["--resolution", "8", "--texel-density", "2"], "texel-density"),
    (["--frobnicate"], "frobnicate"),
])
def test_bad_flags_exit_2_with_one_line(capsys, flags, needle):
    code = cli.main(["bake", "x.blend", "--output", "/tmp/o", *flags])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert needle in err and "error" in err


def test_missing_output_and_unknown_command_exit_2(capsys):
    assert cli.main(["bake", "x.blend"]) == 2
    assert "--output" in capsys.readouterr().err
    assert cli.main(["render", "x.blend"]) == 2
    assert "unknown command" in capsys.readouterr().err
    assert cli.main([]) == 2


def test_help_lists_every_flag(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for flag in ALL_FLAGS:
        assert flag in out, flag
    assert "examples:" in out and "Exit status" in out
    assert cli.main(["bake", "--help"]) == 0
    assert "--texel-density" in capsys.readouterr().out


def test_missing_blend_exit_1(capsys, tmp_path):
    code = cli.main(["bake", str(tmp_path / "nope.blend"), "--output", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 1 and err.strip().count("\n") == 0
    assert "nope.blend" in err and "no such file" in err


def test_not_a_blend_exit_1(capsys, tmp_path):
    bad = tmp_path / "bad.blend"
    bad.write_text("not a blend file")
    code = cli.main(["bake", str(bad), "--output", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 1 and err.strip().count("\n") == 0 and "cannot open" in err


@pytest.mark.skipif(not LAUNCH.exists(), reason="tools/launch.py not there")
def test_output_folder_checks(tmp_path):
    """A folder that cannot be made is refused in one line (exit 1) and nothing
    is created; a missing one is made, but only when the bake has finished."""
    blend = tmp_path / "s.blend"
    build = tmp_path / "build.py"
    build.write_text(BUILD)
    r = subprocess.run([sys.executable, str(build), str(blend)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    r = _launch(str(blend), "--output", str(blocker / "out"), "--resolution", "8", "--quiet")
    assert r.returncode == 1 and r.stderr.strip().count("\n") == 0 and "not a folder" in r.stderr, r.stderr
    assert blocker.read_text() == "x"
    deeper = tmp_path / "new" / "deeper"
    r = _launch(str(blend), "--output", str(deeper), "--resolution", "8", "--quiet")
    assert r.returncode == 0 and (deeper / "Floor_shadow.exr").exists(), r.stderr


def test_unexpected_error_is_one_line(monkeypatch, capsys):
    def boom(args):
        raise ZeroDivisionError("kaboom\nsecond line")

    monkeypatch.setattr(cli, "run_bake", boom)
    monkeypatch.delenv("PENUMBRA_DEBUG", raising=False)
    assert cli.main(["bake", "x.blend", "--output", "/tmp/o"]) == 1
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "kaboom" in err and "PENUMBRA_DEBUG=1" in err
    monkeypatch.setenv("PENUMBRA_DEBUG", "1")
    assert cli.main(["bake", "x.blend", "--output", "/tmp/o"]) == 1
    assert "Traceback" in capsys.readouterr().err


def _launch(*args):
    return subprocess.run([sys.executable, str(LAUNCH), "bake", *args], capture_output=True, text=True, timeout=120)


BUILD = r'''
import bpy, sys
for ob in list(bpy.data.objects): bpy.data.objects.remove(ob)
bpy.ops.mesh.primitive_plane_add(size=4)
bpy.context.active_object.name = "Floor"
bpy.context.active_object.data.uv_layers[0].name = "Lightmap"
bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0, 0, 0.6))
bpy.ops.object.light_add(type="AREA", location=(0, 0, 2))
bpy.context.active_object.name = "Key"
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[-1])
'''


@pytest.mark.skipif(not LAUNCH.exists(), reason="tools/launch.py not there")
def test_launcher_end_to_end(tmp_path):
    blend = tmp_path / "s.blend"
    subprocess.run([sys.executable, "-c", BUILD, str(blend)], check=True, capture_output=True, timeout=120)
    out = tmp_path / "out" / "maps"
    p = _launch(str(blend), "--output", str(out), "--resolution", "16", "--seed", "1")
    assert p.returncode == 0, p.stderr
    assert (out / "Floor_shadow.exr").is_file()
    assert "baked" in p.stdout and "texels" in p.stdout and f"wrote {out / 'Floor_shadow.exr'}" in p.stdout
    # A bake error: one line, exit 1, nothing created.
    out2 = tmp_path / "out2"
    p = _launch(str(blend), "--output", str(out2), "--lights", "NoSuchLight", "--resolution", "8")
    assert p.returncode == 1
    assert p.stderr.strip().splitlines()[-1].startswith("penumbra: error:") and "NoSuchLight" in p.stderr
    assert not out2.exists()
    # Existing file without --overwrite: refused before writing.
    p = _launch(str(blend), "--output", str(out), "--resolution", "16")
    assert p.returncode == 1 and "penumbra: error:" in p.stderr
    p = _launch("--resolution", "0", str(blend), "--output", str(out))
    assert p.returncode == 2 and "resolution" in p.stderr
