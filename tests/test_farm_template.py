"""The render-farm files under ``farm/``: the Open Job Description template
is valid (``openjd check``) and, run with ``openjd run`` on the demo scene
(tile tasks, then the merge), gives the files of a one-machine bake; the
Flamenco job type compiles to the same tasks.
"""
import json
import os
import pathlib
import shutil
import subprocess
import sys

import pytest
from bake_files import same_file, stats_without_timings

ROOT = pathlib.Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "farm" / "penumbra_bake.openjd.yaml"
FLAMENCO = ROOT / "farm" / "flamenco" / "penumbra_bake.js"


def _openjd(*args, timeout=120):
    pytest.importorskip("openjd.cli")
    # This process's environment as it is: the tasks start Python with it,
    # and bpy's module folder on PYTHONPATH would shadow the bpy package.
    return subprocess.run([sys.executable, "-m", "openjd", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def test_the_template_passes_openjd_check():
    p = _openjd("check", TEMPLATE)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "passes validation checks" in p.stdout


def test_the_template_has_a_task_per_tile_and_one_merge():
    p = _openjd("summary", TEMPLATE, "--output", "json", "-p", "BlendFile=/farm/level.blend",
                "-p", "OutputDir=/farm/out", "-p", "Tiles=5")
    assert p.returncode == 0, p.stdout + p.stderr
    summary = json.loads(p.stdout)
    steps = {s["name"]: s for s in summary["steps"]}
    assert steps["BakeTiles"]["total_tasks"] == 5 and steps["Merge"]["total_tasks"] == 1
    assert [d["step_name"] for d in steps["Merge"]["dependencies"]] == ["BakeTiles"]


FLAMENCO_HARNESS = r"""
const fs = require("fs");
const tasks = [];
globalThis.author = {
  Task: (name, type) => {
    const t = { name, type, commands: [], deps: [] };
    t.addCommand = (c) => t.commands.push(c);
    t.addDependency = (d) => t.deps.push(d.name);
    return t;
  },
  Command: (type, params) => ({ type, params }),
};
const job = { settings: JSON.parse(process.argv[3]), addTask: (t) => tasks.push(t) };
eval(fs.readFileSync(process.argv[2], "utf8") + "\ncompileJob(job);");
console.log(JSON.stringify(tasks.map(({ name, type, commands, deps }) => ({ name, type, commands, deps }))));
"""


def test_the_flamenco_job_type_compiles_to_tiles_and_a_merge(tmp_path):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (the Flamenco Manager runs job types in its own JavaScript engine)")
    harness = tmp_path / "harness.js"
    harness.write_text(FLAMENCO_HARNESS)
    settings = {"blendfile": "/farm/level.blend", "output_dir": "/farm/out", "tiles": 3, "scene": ""}
    p = subprocess.run([node, str(harness), str(FLAMENCO), json.dumps(settings)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    tasks = json.loads(p.stdout)
    assert [t["name"] for t in tasks] == ["penumbra-tile-1-of-3", "penumbra-tile-2-of-3", "penumbra-tile-3-of-3",
                                          "penumbra-merge"]
    head = ["--background", "--command", "penumbra"]
    for i, t in enumerate(tasks[:3], 1):
        (cmd,) = t["commands"]
        assert cmd == {"type": "exec", "params": {"exe": "{blender}", "args": head + [
            "bake", "/farm/level.blend", "--output", "/farm/out", "--tile", f"{i}/3", "--overwrite"]}}
    merge = tasks[3]
    assert merge["deps"] == [t["name"] for t in tasks[:3]]
    assert merge["commands"][0]["params"]["args"] == head + ["merge", "/farm/level.blend", "--output", "/farm/out",
                                                             "--tiles", "3"]
    bad = subprocess.run([node, str(harness), str(FLAMENCO), json.dumps({**settings, "tiles": 0})],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "Tiles must be a whole number from 1 to 4096" in bad.stderr


LAUNCH = ROOT / "tools" / "launch.py"


def test_openjd_run_of_the_template_gives_the_bytes_of_a_local_bake(tmp_path):
    """The demo scene, its bake settings saved in the .blend (as a studio
    would), baked by ``openjd run`` (2 tile tasks, then the merge) and by one
    ``penumbra bake``. The template's ``Blender`` is a stand-in that runs
    ``blender --background --command penumbra ARGS`` as the repo launcher
    (the same ``ui/cli.py`` main that Blender's command-line handler calls)."""
    pytest.importorskip("openjd.cli")
    bpy = pytest.importorskip("bpy")
    import penumbra
    from penumbra.dev import demo

    fresh = not hasattr(bpy.types.Scene, "penumbra")
    if fresh:
        penumbra.register()  # the scene's Penumbra settings, saved with the file
    try:
        demo.build_fig7_scene("triangle")
        settings = bpy.context.scene.penumbra
        settings.resolution, settings.seed = 96, 6
        blend = tmp_path / "level.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    finally:
        if fresh:
            penumbra.unregister()
    blender = tmp_path / "blender"
    blender.write_text(f"""#!/bin/sh
[ "$1" = --background ] && [ "$2" = --command ] && [ "$3" = penumbra ] ||
    {{ echo "not a penumbra command: $*" >&2; exit 64; }}
shift 3
exec "{sys.executable}" "{LAUNCH}" "$@"
""")
    blender.chmod(0o755)
    farm = tmp_path / "farm"
    p = _openjd("run", TEMPLATE, "--step", "Merge", "--run-dependencies", "-p", f"BlendFile={blend}",
                "-p", f"OutputDir={farm}", "-p", "Tiles=2", "-p", f"Blender={blender}", timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert sorted(os.listdir(farm)) == ["Floor_shadow.exr", "Scene_stats.json", "Scene_tile_1_of_2.npz",
                                        "Scene_tile_2_of_2.npz"]
    one = tmp_path / "one"
    local = subprocess.run([sys.executable, str(LAUNCH), "bake", str(blend), "--output", str(one), "--quiet"],
                           capture_output=True, text=True, timeout=600)
    assert local.returncode == 0, local.stderr
    assert same_file(farm / "Floor_shadow.exr", one / "Floor_shadow.exr")
    assert stats_without_timings(farm / "Scene_stats.json") == stats_without_timings(one / "Scene_stats.json")
    # the saved settings
    assert stats_without_timings(one / "Scene_stats.json")["receivers"][0]["resolution"] == [96, 96]
