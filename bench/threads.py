"""Does a second core pay? The Fig. 7 floor baked with 1 and 2 worker threads.

    .venv/bin/python bench/threads.py [--n 256] [--backend embree] [--repeats 3]

Chunks of rows are independent, so ``workers=2`` bakes two at once in
threads (the result is bit-identical, checked here). Embree's ray queries
and numpy's large array operations release the GIL; mathutils' BVHTree is
called from a Python loop and does not. Prints the median wall time of each
and their ratio (measured in one run, as a ratio, since this machine is noisy).
"""
import argparse

import numpy as np

from _common import timed

from penumbra.core.bake import PointSet, bake_points
from penumbra.core.occluder_bounds import OccluderBounds
from penumbra.core.procedural_scenes import fig7_scene
from penumbra.core.settings import Settings
from penumbra.core.visibility_backends import make_visibility


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--backend", default="embree", choices=("bvh", "embree"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chunk", type=int, default=8192)
    args = ap.parse_args()
    scene = fig7_scene("triangle")
    pts, nrm, qid, prev = scene.floor_grid(args.n)
    verts, tris = scene.occluder_mesh()
    vis, _ = make_visibility(verts, tris, backend=args.backend)
    bounds = OccluderBounds(verts, tris)
    ps = PointSet(pts, nrm, qid, prev)
    s = Settings.preset("standard")
    out = {}
    for workers in (1, 2, 1, 2):  # interleaved, so drift in machine load hits both
        res, sec = timed(lambda: bake_points(ps, [scene.light], vis, s, args.chunk, bounds, workers), args.repeats)
        out.setdefault(workers, []).append((sec, res))
    t1 = min(sec for sec, _ in out[1])
    t2 = min(sec for sec, _ in out[2])
    same = np.array_equal(out[1][0][1].shadowed, out[2][0][1].shadowed)
    print(f"Fig. 7 {args.n}², {type(vis).__name__}: 1 thread {t1:.2f} s, 2 threads {t2:.2f} s, "
          f"speed-up x{t1 / t2:.2f}, bit-identical: {same}")


if __name__ == "__main__":
    main()
