"""The cost of finding a lightmap's texels: ``core/points/raster.rasterize`` timed on two UV layouts.

    .venv/bin/python bench/raster.py [--repeats 5] [--compare REV]

Layouts: the Fig. 7 floor (two triangles, one UV square: every texel inside
a big triangle) and Suzanne subdivided twice and smart-UV-projected by
Blender (15 744 small triangles in many islands), each at 512² and 2048².
Prints the best process-time of ``--repeats`` runs. ``--compare REV``
loads ``core/points/raster.py`` as it was at git revision REV beside the
current one, times both, alternating, and checks they find the same texels
(every array of the TexelSet equal).
"""
import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import ROOT, commit_of_code, penumbra  # noqa: F401  (loads the package)

from penumbra.core.points import raster

FIELDS = ("xy", "points", "normals", "face", "prev", "island", "coverage_mask", "query_ids", "barycentric",
          "inside", "triangle_island")


def floor_layout():
    uv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    positions = np.concatenate([uv * 4.0, np.zeros((2, 3, 1))], axis=2)
    return uv, positions, np.tile([0.0, 0.0, 1.0], (2, 3, 1))


def suzanne_layout():
    import bpy

    from penumbra.pipeline import gather

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_monkey_add()
    ob = bpy.context.active_object
    ob.modifiers.new("Subdivision", "SUBSURF").levels = 2
    bpy.ops.object.modifier_apply(modifier="Subdivision")
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.uv.smart_project(island_margin=0.01)
    bpy.ops.object.mode_set(mode="OBJECT")
    rec = gather.gather_receiver(bpy.context.evaluated_depsgraph_get(), ob)
    return rec.uv, rec.positions, rec.normals


def module_at(rev):
    """core/points/raster.py as it was at ``rev``, loaded as a module of the package."""
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:core/points/raster.py"], capture_output=True,
                          text=True, check=True).stdout
    path = tempfile.NamedTemporaryFile("w", suffix=".py", delete=False)
    path.write(text)
    path.close()
    name = "penumbra.core.points._raster_at_rev"  # inside the package: its relative imports resolve
    spec = importlib.util.spec_from_file_location(name, path.name)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def best_seconds(fns, repeats):
    """Best process time of each of ``fns`` over ``repeats`` rounds, run in turn (drift hits all alike)."""
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.process_time()
            fn()
            best[i] = min(best[i], time.process_time() - t0)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--compare", metavar="REV", help="also time core/points/raster.py as at this git revision")
    args = ap.parse_args()
    other = module_at(args.compare) if args.compare else None
    layouts = {"Fig. 7 floor, 2 triangles": floor_layout()}
    uv, *_ = layouts["Suzanne, subdivided twice"] = suzanne_layout()
    print(f"core/points/raster.py at {commit_of_code()}" + (f" against {args.compare}" if other else "")
          + f", best process time of {args.repeats}:")
    names = list(layouts)
    names[1] = f"Suzanne subdivided twice, {len(uv)} triangles"
    for name, layout in zip(names, layouts.values()):
        for res in (512, 2048):
            print(measure(name, layout, res, other, args), flush=True)


def measure(name, layout, res, other, args) -> str:
    uv, pos, nrm = layout
    mods = [raster] + ([other] if other is not None else [])
    now, *then = best_seconds([lambda mod=mod: mod.rasterize(uv, pos, nrm, (res, res)) for mod in mods], args.repeats)
    line = f"  {name} at {res}²: {now:.3f} s"
    if then:
        a, b = (mod.rasterize(uv, pos, nrm, (res, res)) for mod in mods)
        same = all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS)
        line += f" ({args.compare}: {then[0]:.3f} s, x{then[0] / now:.2f}; the same texels: {same})"
    return line


if __name__ == "__main__":
    main()
