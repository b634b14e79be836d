"""The lightmapping round trip on dev/lightmap_room.py's room (no lightmap
UVs, linked-duplicate chairs, a mesh without materials), by the command line:

    ./penumbra bake room.blend --output DIR --unwrap --atlas 1024 --apply --save-blend DIR/baked.blend

then Chair 1 moved 0.3 m and the same command with --changed-only; prints
the pages, the seconds of each bake and what the second re-baked, and
renders baked.blend in Cycles (the lamp off, a grey sky: the lamp's shadows
come from the lightmap alone; left half with the node group's switch off,
right half on) into docs/lightmap_room.png.

    .venv/bin/python bench/lightmap_room.py [--atlas 1024] [--quality draft] [--keep DIR]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import bpy  # noqa: E402

import numpy as np
from _common import ROOT, penumbra  # noqa: F401

from penumbra.dev import lightmap_room  # noqa: E402
from penumbra.pipeline import material_hookup, outputs  # noqa: E402


def bake(blend, out, extra, atlas, quality):
    cmd = [str(ROOT / "penumbra"), "bake", blend, "--output", out, "--unwrap", "--atlas", str(atlas),
           "--apply", "--save-blend", os.path.join(out, "baked.blend"), "--quality", quality, "--quiet", *extra]
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if run.returncode != 0:
        sys.exit(f"bake failed ({run.returncode}): {run.stderr.strip()}")
    with open(os.path.join(out, "Scene_stats.json"), encoding="utf-8") as f:
        return json.load(f), seconds, run.stdout


def render(blend, png, width=480, height=360, samples=32):
    bpy.ops.wm.open_mainfile(filepath=blend)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.samples = samples
    sc.cycles.device = "CPU"
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = width, height, 100
    bpy.data.objects["Lamp"].hide_render = True
    world = bpy.data.worlds.new("Sky")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    next(n for n in world.node_tree.nodes if n.type == "BACKGROUND").inputs["Color"].default_value = (0.6, 0.6, 0.6, 1)
    sc.world = world
    halves = []
    for enable in (0.0, 1.0):
        for mat in bpy.data.materials:
            if mat.node_tree and material_hookup.GROUP_NODE_NAME in mat.node_tree.nodes:
                mat.node_tree.nodes[material_hookup.GROUP_NODE_NAME].inputs["Enable"].default_value = enable
                mat.node_tree.update_tag()
        path = os.path.join(os.path.dirname(png) or ".", f"_render_{int(enable)}.png")
        sc.render.filepath = path
        sc.render.image_settings.file_format = "PNG"
        bpy.ops.render.render(write_still=True)
        pixels, names = outputs.read_image_file(path)
        os.remove(path)
        rgb = np.stack([pixels[..., list(names).index(c)] for c in "RGB"], axis=2)
        halves.append(rgb[:, : width // 2] if enable == 0.0 else rgb[:, width // 2:])
    picture = np.concatenate(halves, axis=1)
    picture[:, width // 2 - 1: width // 2 + 1] = 1.0  # a white divider
    outputs.write_image_file(png, picture.astype(np.float32), "png", bit_depth=8, overwrite=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--atlas", type=int, default=1024)
    ap.add_argument("--quality", default="draft")
    ap.add_argument("--keep", help="folder to bake in (default: a temporary one)")
    ap.add_argument("--png", default=str(ROOT / "docs" / "lightmap_room.png"))
    args = ap.parse_args()
    work = args.keep or tempfile.mkdtemp(prefix="penumbra_room_")
    os.makedirs(work, exist_ok=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lightmap_room.build_room()
    room = os.path.join(work, "room.blend")
    bpy.ops.wm.save_as_mainfile(filepath=room)
    out = os.path.join(work, "out")
    first, t_first, text = bake(room, out, [], args.atlas, args.quality)
    print(text.strip())
    print(f"first bake: {first['atlas']['pages']} page(s) of {args.atlas}², {first['texels']} texels, "
          f"{t_first:.1f} s wall (the command, Blender start included), {first['seconds_total']:.1f} s in the bake")
    bpy.ops.wm.open_mainfile(filepath=room)
    bpy.data.objects["Chair 1"].location.x += 0.3
    moved = os.path.join(work, "room_moved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=moved)
    second, t_second, text = bake(moved, out, ["--changed-only"], args.atlas, args.quality)
    print(text.strip())
    print(f"changed-only after moving Chair 1: re-baked {second['rebaked']}, {second['texels']} texels, "
          f"{t_second:.1f} s wall, {second['seconds_total']:.1f} s in the bake "
          f"({second['seconds_total'] / first['seconds_total']:.0%} of the first)")
    render(os.path.join(out, "baked.blend"), args.png)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
