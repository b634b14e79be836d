"""UV seams before and after blending: the largest jump across seams
against the jumps between neighbouring texels away from seams.

On a UV sphere, a cube and a subdivided Suzanne, each unwrapped by
Penumbra's ``--unwrap`` (Smart UV Project: seams along its islands), lit
by a rectangular area light with a bar above casting a soft shadow across
them: the shadow factor baked with seam blending off, then blended. A jump
across a seam is |bilinear(side A) - bilinear(side B)| at matching points
along every seam edge (3 per texel); the yardstick is the difference
between adjacent covered texels more than 2 texels from any seam.

    .venv/bin/python bench/seams.py [--resolution 128] [--mode shadow|irradiance|both]
"""
import argparse
import time

import bpy  # noqa: E402

import numpy as np
from _common import penumbra  # noqa: F401  (loads the package)

from penumbra.core.points import seams  # noqa: E402
from penumbra.pipeline.lightmap_job import BakeJob  # noqa: E402
from penumbra.pipeline.request import BakeRequest  # noqa: E402
from penumbra.pipeline.scene_lightmaps import SMOOTH_SEAM_ANGLE  # noqa: E402


def build(kind: str):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if kind == "sphere":
        bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=1.0)
        bpy.ops.object.shade_smooth()
    elif kind == "cube":
        bpy.ops.mesh.primitive_cube_add(size=2.0)
    else:
        bpy.ops.mesh.primitive_monkey_add(size=2.0)
        obj = bpy.context.object
        mod = obj.modifiers.new("Subdivision", "SUBSURF")
        mod.levels = 2
        bpy.ops.object.modifier_apply(modifier=mod.name)
        bpy.ops.object.shade_smooth()
    obj = bpy.context.object
    obj.name = "Receiver"
    for layer in list(obj.data.uv_layers):
        obj.data.uv_layers.remove(layer)
    bpy.ops.object.light_add(type="AREA", location=(0.4, -0.3, 3.0))
    lamp = bpy.context.object
    lamp.data.size = 1.5
    lamp.data.energy = 300.0
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 1.9))
    bar = bpy.context.object
    bar.scale = (0.15, 2.5, 0.05)
    bar.name = "Bar"
    return obj


def measure(kind: str, resolution: int, mode: str):
    obj = build(kind)
    req = BakeRequest(objects=[obj.name], unwrap=True, resolution=resolution, mode=mode, fix_seams=False,
                      write_images=False, quality="draft", margin=4)
    job = BakeJob(bpy.context, req)
    outcome = job.run()
    img = next(iter(outcome.arrays.values()))
    if mode == "irradiance":
        img = img / max(float(img.max()), 1e-30)  # relative, so the meshes compare
    r = job.receivers[0]
    mesh = r.mesh
    angle = SMOOTH_SEAM_ANGLE if mode == "irradiance" else 180.0
    uva, uvb = seams.find_seams(mesh.positions, mesh.uv, mesh.normals, max_normal_angle=angle)
    samples = seams.sample_seams(uva, uvb, img.shape[:2])
    t0 = time.process_time()
    fixed = seams.blend_seams(img, samples)
    dt = time.process_time() - t0
    before, after = seams.seam_jumps(img, samples), seams.seam_jumps(fixed, samples)
    away = seams.texel_jumps(img, r.mask, samples.a, radius=2)
    away = np.concatenate([away, seams.texel_jumps(img, r.mask, samples.b, radius=2)])
    changed = np.abs(fixed - img).max()
    return {
        "kind": kind, "seam_edges": len(uva), "samples": len(samples),
        "before_max": before.max(initial=0.0), "before_p99": np.percentile(before, 99) if len(before) else 0.0,
        "after_max": after.max(initial=0.0), "after_p99": np.percentile(after, 99) if len(after) else 0.0,
        "away_max": away.max(initial=0.0), "away_p99": np.percentile(away, 99) if len(away) else 0.0,
        "away_p90": np.percentile(away, 90) if len(away) else 0.0,
        "largest_change": float(changed), "seconds": dt,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--mode", default="both", choices=("shadow", "irradiance", "both"))
    args = ap.parse_args()
    for mode in (("shadow", "irradiance") if args.mode == "both" else (args.mode,)):
        unit = "shadow factor" if mode == "shadow" else "irradiance relative to the map's max"
        print(f"\nseam jumps, {mode} mode, {args.resolution}² ({unit}); p99, p90: percentiles")
        print(f"{'mesh':8} {'seams':>6} {'samples':>8} | {'before max':>10} {'p99':>7} | {'after max':>10} {'p99':>7} "
              f"| {'texels max':>10} {'p99':>7} {'p90':>7} | {'blend s':>7}")
        for kind in ("sphere", "cube", "suzanne"):
            m = measure(kind, args.resolution, mode)
            print(f"{m['kind']:8} {m['seam_edges']:6d} {m['samples']:8d} | "
                  f"{m['before_max']:10.4f} {m['before_p99']:7.4f} | {m['after_max']:10.4f} {m['after_p99']:7.4f} | "
                  f"{m['away_max']:10.4f} {m['away_p99']:7.4f} "
                  f"{m['away_p90']:7.4f} | {m['seconds']:7.3f}")


if __name__ == "__main__":
    main()
