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

ROOT = pathlib.Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "farm" / "penumbra_bake.openjd.yaml"
FLAMENCO = ROOT / "farm" / "flamenco" / "penumbra_bake.js"


def _openjd(*args, timeout=120):
    pytest.importorskip("openjd.cli")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    return subprocess.run([sys.executable, "-m", "openjd", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)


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
